//! The optional shared-secret token (`--token-file`): when set, `Query`, `Info` and `Reload`
//! need the metadata `authorization: Bearer TOKEN`. `Health`, `grpc.health.v1`, reflection and
//! the metrics endpoint stay open, for probes and scrapers. The token is a bearer secret in
//! clear text: it protects nothing on a network that is not trusted unless TLS is added in
//! front (a proxy or the service mesh).

use std::path::Path;
use thiserror::Error;
use tonic::metadata::MetadataMap;
use tonic::Status;

/// The metadata key that carries the token.
pub const AUTHORIZATION: &str = "authorization";

/// Why a token file cannot be used.
#[derive(Debug, Error)]
pub enum TokenError {
    /// The file is unreadable.
    #[error("token file {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file holds no token, or one that cannot travel in gRPC metadata.
    #[error("token file {path}: {why}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        why: &'static str,
    },
}

/// The shared secret of a server (or of a client).
#[derive(Clone)]
pub struct Token {
    /// `Bearer TOKEN`, as the header value compares.
    header: String,
}

impl std::fmt::Debug for Token {
    // Never print the secret.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(..)")
    }
}

impl Token {
    /// A token from its text (surrounding whitespace, such as the file's newline, dropped).
    pub fn new(text: &str) -> Result<Self, &'static str> {
        let t = text.trim();
        if t.is_empty() {
            return Err("the token is empty");
        }
        // Visible ASCII only: it must fit an HTTP/2 header value as it is.
        if !t.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("the token must be visible ASCII characters without spaces");
        }
        Ok(Self { header: format!("Bearer {t}") })
    }

    /// Reads a token file.
    pub fn from_file(path: &Path) -> Result<Self, TokenError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TokenError::Read { path: shown.clone(), source })?;
        Self::new(&text).map_err(|why| TokenError::Invalid { path: shown, why })
    }

    /// The `authorization` value a client sends.
    pub fn header_value(&self) -> tonic::metadata::MetadataValue<tonic::metadata::Ascii> {
        // Checked visible ASCII in `new`.
        tonic::metadata::MetadataValue::try_from(self.header.as_str()).unwrap_or_else(|_| tonic::metadata::MetadataValue::from_static(""))
    }

    /// Whether `presented` is this token, in time independent of where they differ.
    fn matches(&self, presented: &[u8]) -> bool {
        if presented.len() != self.header.len() {
            return false;
        }
        presented.iter().zip(self.header.as_bytes()).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
    }
}

/// Checks a request's metadata against the server's token (None: no token, everything passes).
/// Allocates nothing on success.
pub fn check(token: Option<&Token>, metadata: &MetadataMap) -> Result<(), Status> {
    let Some(token) = token else { return Ok(()) };
    match metadata.get(AUTHORIZATION) {
        None => Err(Status::unauthenticated("this server needs a token: send `authorization: Bearer TOKEN` metadata")),
        Some(v) if token.matches(v.as_bytes()) => Ok(()),
        Some(_) => Err(Status::unauthenticated("wrong token")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::Code;

    fn metadata(value: Option<&'static str>) -> MetadataMap {
        let mut m = MetadataMap::new();
        if let Some(v) = value {
            m.insert(AUTHORIZATION, tonic::metadata::MetadataValue::from_static(v));
        }
        m
    }

    #[test]
    fn token_required_and_compared() {
        let t = Token::new("s3cret-token\n").unwrap();
        assert!(check(Some(&t), &metadata(Some("Bearer s3cret-token"))).is_ok());
        assert_eq!(check(Some(&t), &metadata(None)).unwrap_err().code(), Code::Unauthenticated);
        for wrong in ["Bearer s3cret-tokem", "Bearer s3cret-token2", "s3cret-token", "Bearer "] {
            let e = check(Some(&t), &metadata(Some(wrong))).unwrap_err();
            assert_eq!((e.code(), e.message()), (Code::Unauthenticated, "wrong token"), "{wrong}");
        }
        // no token configured: anything passes
        assert!(check(None, &metadata(None)).is_ok());
        assert_eq!(t.header_value().to_str().unwrap(), "Bearer s3cret-token");
        assert_eq!(format!("{t:?}"), "Token(..)");
    }

    #[test]
    fn bad_token_files_are_refused() {
        assert!(Token::new("  \n").is_err());
        assert!(Token::new("two words").is_err());
        assert!(Token::new("caf\u{e9}").is_err());
        let e = Token::from_file(Path::new("/nonexistent/token")).unwrap_err();
        assert!(e.to_string().starts_with("token file /nonexistent/token: "), "{e}");
    }
}
