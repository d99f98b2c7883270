//! File-level metadata of a trajectory library ([`LibraryMeta`]) and what a caller may expect
//! of a library it opens ([`Expectation`]).
//!
//! Every value is stored in the Parquet key-value metadata as JSON text (as
//! `json.dumps(value)` in Python): `"talos-arm6"` is stored with its quotes, `0.01` as `0.01`.

use std::collections::BTreeMap;
use std::time::{SystemTime, UNIX_EPOCH};

use serde_json::{json, Map, Value};

use crate::error::{DatasetError, Result};

/// The format version this crate writes and reads (`memmo_format`).
pub const FORMAT_VERSION: &str = "1";

/// Metadata keys of the format, in the order they are written.
pub mod keys {
    /// Format version (JSON string, `"1"`).
    pub const FORMAT: &str = "memmo_format";
    /// Model preset name (JSON string).
    pub const MODEL: &str = "model";
    /// Model fingerprint (JSON string).
    pub const MODEL_HASH: &str = "model_hash";
    /// OCP name (JSON string).
    pub const OCP: &str = "ocp";
    /// OCP parameters (JSON object).
    pub const OCP_PARAMS: &str = "ocp_params";
    /// Time step in seconds (JSON number).
    pub const DT: &str = "dt";
    /// Number of intervals T (JSON integer); trajectories have T+1 states.
    pub const T: &str = "T";
    /// State dimension (JSON integer).
    pub const NX: &str = "nx";
    /// Control dimension (JSON integer).
    pub const NU: &str = "nu";
    /// Task-key dimension (JSON integer).
    pub const THETA_DIM: &str = "theta_dim";
    /// Obstacle description (JSON value, normally an object).
    pub const OBSTACLE: &str = "obstacle";
    /// Generator name and version (JSON object `{"name": .., "version": ..}`).
    pub const GENERATOR: &str = "generator";
    /// Seed of the task set (JSON integer).
    pub const SEED: &str = "seed";
    /// Creation time, ISO 8601 UTC (JSON string).
    pub const CREATED_UTC: &str = "created_utc";
    /// Optional content checksum written by [`crate::LibraryWriter::finish`] (JSON string).
    pub const CHECKSUM: &str = "memmo_checksum";
    /// Every required key.
    pub const REQUIRED: [&str; 14] = [FORMAT, MODEL, MODEL_HASH, OCP, OCP_PARAMS, DT, T, NX, NU, THETA_DIM, OBSTACLE, GENERATOR, SEED, CREATED_UTC];
    /// Keys that describe the physical file and are never carried over as extras.
    pub const DROPPED: [&str; 3] = ["ARROW:schema", "pandas", CHECKSUM];
}

/// The program that generated a library.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Generator {
    /// Program name, e.g. `"memmo-library-builder"`.
    pub name: String,
    /// Program version, e.g. `"0.1.0"`.
    pub version: String,
}

impl Default for Generator {
    fn default() -> Self {
        Generator { name: "memmo-datasets".into(), version: env!("CARGO_PKG_VERSION").into() }
    }
}

/// File-level metadata of a trajectory library.
#[derive(Clone, Debug, PartialEq)]
pub struct LibraryMeta {
    /// Model preset name, e.g. `"talos-arm6"`.
    pub model: String,
    /// A fingerprint of the model (free-form string, compared verbatim).
    pub model_hash: String,
    /// Name of the OCP whose cost fills the `cost` column, e.g. `"avoid"`.
    pub ocp: String,
    /// Parameters of that OCP (must be a JSON object).
    pub ocp_params: Value,
    /// Time step in seconds (> 0).
    pub dt: f64,
    /// Number of intervals T; `xs` has T+1 states and `us` T controls.
    pub horizon: usize,
    /// State dimension.
    pub nx: usize,
    /// Control dimension.
    pub nu: usize,
    /// Dimension of the task key `theta`.
    pub theta_dim: usize,
    /// Obstacle description (JSON, opaque to this crate: `memmo_scenario::Obstacle` reads it).
    pub obstacle: Value,
    /// The generating program.
    pub generator: Generator,
    /// Seed of the task set.
    pub seed: u64,
    /// Creation time, ISO 8601 UTC (`YYYY-MM-DDTHH:MM:SSZ`).
    pub created_utc: String,
    /// Free-form extra keys, stored verbatim (by convention JSON text) and preserved on round
    /// trip. Must not collide with the required keys.
    pub extra: BTreeMap<String, String>,
}

impl LibraryMeta {
    /// Metadata with the thesis defaults: format 1, OCP `avoid` with empty parameters,
    /// dt = 0.01 s, T = 100, no obstacle (`null`; the scenario crate defines obstacles), this crate as generator, seed 0,
    /// empty model hash, created now.
    pub fn new(model: impl Into<String>, nx: usize, nu: usize, theta_dim: usize) -> Self {
        LibraryMeta {
            model: model.into(),
            model_hash: String::new(),
            ocp: "avoid".into(),
            ocp_params: Value::Object(Map::new()),
            dt: 0.01,
            horizon: 100,
            nx,
            nu,
            theta_dim,
            obstacle: Value::Null,
            generator: Generator::default(),
            seed: 0,
            created_utc: now_utc(),
            extra: BTreeMap::new(),
        }
    }

    /// Checks the values: dt finite and > 0, T >= 1, nx >= 1, theta_dim >= 1, ocp_params an
    /// object, no extra key colliding with a format key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, value: String, reason: &str| DatasetError::BadMetadata { key: key.into(), value, reason: reason.into() };
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(bad(keys::DT, self.dt.to_string(), "must be finite and > 0"));
        }
        if self.horizon == 0 {
            return Err(bad(keys::T, "0".into(), "must be >= 1"));
        }
        if self.nx == 0 {
            return Err(bad(keys::NX, "0".into(), "must be >= 1"));
        }
        if self.theta_dim == 0 {
            return Err(bad(keys::THETA_DIM, "0".into(), "must be >= 1"));
        }
        if !self.ocp_params.is_object() {
            return Err(bad(keys::OCP_PARAMS, self.ocp_params.to_string(), "must be a JSON object"));
        }
        for k in self.extra.keys() {
            if keys::REQUIRED.contains(&k.as_str()) || keys::DROPPED.contains(&k.as_str()) {
                return Err(DatasetError::InvalidArgument(format!("extra metadata key `{k}` collides with a format key")));
            }
        }
        Ok(())
    }

    /// The key-value pairs stored in the file: the required keys in [`keys::REQUIRED`] order,
    /// then the extras (sorted by key).
    pub fn to_key_values(&self) -> Vec<(String, String)> {
        let s = |v: &str| Value::String(v.to_owned()).to_string();
        let mut kv = vec![
            (keys::FORMAT, s(FORMAT_VERSION)),
            (keys::MODEL, s(&self.model)),
            (keys::MODEL_HASH, s(&self.model_hash)),
            (keys::OCP, s(&self.ocp)),
            (keys::OCP_PARAMS, self.ocp_params.to_string()),
            (keys::DT, json!(self.dt).to_string()),
            (keys::T, self.horizon.to_string()),
            (keys::NX, self.nx.to_string()),
            (keys::NU, self.nu.to_string()),
            (keys::THETA_DIM, self.theta_dim.to_string()),
            (keys::OBSTACLE, self.obstacle.to_string()),
            (keys::GENERATOR, json!({"name": self.generator.name, "version": self.generator.version}).to_string()),
            (keys::SEED, self.seed.to_string()),
            (keys::CREATED_UTC, s(&self.created_utc)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect::<Vec<_>>();
        kv.extend(self.extra.iter().map(|(k, v)| (k.clone(), v.clone())));
        kv
    }

    /// Parses the key-value metadata of a file. Keys in [`keys::DROPPED`] are ignored, unknown
    /// keys go to [`LibraryMeta::extra`]. Values that are not valid JSON are accepted verbatim
    /// for the string-valued keys (`model`, `model_hash`, `ocp`, `created_utc`) only.
    pub fn from_key_values<'a, I>(kv: I) -> Result<Self>
    where
        I: IntoIterator<Item = (&'a str, Option<&'a str>)>,
    {
        let mut map: BTreeMap<&str, &str> = BTreeMap::new();
        let mut extra = BTreeMap::new();
        for (k, v) in kv {
            let v = v.unwrap_or("");
            if keys::REQUIRED.contains(&k) {
                map.insert(k, v);
            } else if !keys::DROPPED.contains(&k) {
                extra.insert(k.to_owned(), v.to_owned());
            }
        }
        let raw = |key: &'static str| map.get(key).copied().ok_or(DatasetError::MissingMetadata { key });
        let bad = |key: &str, value: &str, reason: String| DatasetError::BadMetadata { key: key.into(), value: value.into(), reason };
        let json = |key: &'static str| -> Result<Value> {
            let v = raw(key)?;
            serde_json::from_str(v).map_err(|e| bad(key, v, format!("not JSON: {e}")))
        };
        let string = |key: &'static str| -> Result<String> {
            let v = raw(key)?;
            match serde_json::from_str::<Value>(v) {
                Ok(Value::String(s)) => Ok(s),
                Ok(_) => Err(bad(key, v, "expected a JSON string".into())),
                Err(_) => Ok(v.to_owned()),
            }
        };
        let uint = |key: &'static str| -> Result<u64> {
            let v = raw(key)?;
            match serde_json::from_str::<Value>(v) {
                Ok(Value::Number(n)) => n.as_u64().ok_or_else(|| bad(key, v, "expected a non-negative integer".into())),
                _ => Err(bad(key, v, "expected a non-negative integer".into())),
            }
        };
        let usize_ = |key: &'static str| -> Result<usize> {
            let n = uint(key)?;
            usize::try_from(n).map_err(|_| bad(key, &n.to_string(), "too large".into()))
        };

        let version = match json(keys::FORMAT)? {
            Value::String(s) => s,
            Value::Number(n) => n.to_string(),
            other => other.to_string(),
        };
        if version != FORMAT_VERSION {
            return Err(DatasetError::UnsupportedVersion { found: version, supported: FORMAT_VERSION });
        }
        let dt = match json(keys::DT)? {
            Value::Number(n) => n.as_f64().unwrap_or(f64::NAN),
            _ => f64::NAN,
        };
        let generator = match json(keys::GENERATOR)? {
            Value::Object(o) => {
                let field = |f: &str| o.get(f).and_then(Value::as_str).map(str::to_owned);
                match (field("name"), field("version")) {
                    (Some(name), Some(version)) => Generator { name, version },
                    _ => return Err(bad(keys::GENERATOR, raw(keys::GENERATOR)?, "expected {\"name\": string, \"version\": string}".into())),
                }
            }
            _ => return Err(bad(keys::GENERATOR, raw(keys::GENERATOR)?, "expected {\"name\": string, \"version\": string}".into())),
        };
        let meta = LibraryMeta {
            model: string(keys::MODEL)?,
            model_hash: string(keys::MODEL_HASH)?,
            ocp: string(keys::OCP)?,
            ocp_params: json(keys::OCP_PARAMS)?,
            dt,
            horizon: usize_(keys::T)?,
            nx: usize_(keys::NX)?,
            nu: usize_(keys::NU)?,
            theta_dim: usize_(keys::THETA_DIM)?,
            obstacle: json(keys::OBSTACLE)?,
            generator,
            seed: uint(keys::SEED)?,
            created_utc: string(keys::CREATED_UTC)?,
            extra,
        };
        if !(meta.dt.is_finite() && meta.dt > 0.0) {
            return Err(bad(keys::DT, raw(keys::DT)?, "must be a finite number > 0".into()));
        }
        meta.validate()?;
        Ok(meta)
    }

    /// The value of an extra key parsed as JSON (`None` when absent or not JSON).
    pub fn extra_json(&self, key: &str) -> Option<Value> {
        self.extra.get(key).and_then(|v| serde_json::from_str(v).ok())
    }

    /// Checks this metadata against an expectation.
    pub fn check(&self, expected: &Expectation) -> Result<()> {
        fn cmp<T: PartialEq + ToString>(field: &'static str, want: &Option<T>, have: &T) -> Result<()> {
            match want {
                Some(w) if w != have => Err(DatasetError::Mismatch { field, expected: w.to_string(), found: have.to_string() }),
                _ => Ok(()),
            }
        }
        cmp(keys::MODEL, &expected.model, &self.model)?;
        cmp(keys::MODEL_HASH, &expected.model_hash, &self.model_hash)?;
        cmp(keys::OCP, &expected.ocp, &self.ocp)?;
        cmp(keys::NX, &expected.nx, &self.nx)?;
        cmp(keys::NU, &expected.nu, &self.nu)?;
        cmp(keys::T, &expected.horizon, &self.horizon)?;
        cmp(keys::THETA_DIM, &expected.theta_dim, &self.theta_dim)?;
        if let Some(dt) = expected.dt {
            if (dt - self.dt).abs() > 1e-12 * dt.abs().max(1.0) {
                return Err(DatasetError::Mismatch { field: keys::DT, expected: dt.to_string(), found: self.dt.to_string() });
            }
        }
        Ok(())
    }
}

/// What a caller expects of a library it opens; `None` fields are not checked.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Expectation {
    /// Model preset name.
    pub model: Option<String>,
    /// Model fingerprint.
    pub model_hash: Option<String>,
    /// OCP name.
    pub ocp: Option<String>,
    /// State dimension.
    pub nx: Option<usize>,
    /// Control dimension.
    pub nu: Option<usize>,
    /// Number of intervals T.
    pub horizon: Option<usize>,
    /// Time step (compared to 1e-12 relative).
    pub dt: Option<f64>,
    /// Task-key dimension.
    pub theta_dim: Option<usize>,
}

impl Expectation {
    /// An expectation of every structural field of `meta` (model, hash, OCP, dimensions, dt).
    pub fn matching(meta: &LibraryMeta) -> Self {
        Expectation {
            model: Some(meta.model.clone()),
            model_hash: Some(meta.model_hash.clone()),
            ocp: Some(meta.ocp.clone()),
            nx: Some(meta.nx),
            nu: Some(meta.nu),
            horizon: Some(meta.horizon),
            dt: Some(meta.dt),
            theta_dim: Some(meta.theta_dim),
        }
    }
}

/// The current time as ISO 8601 UTC, `YYYY-MM-DDTHH:MM:SSZ`.
pub fn now_utc() -> String {
    let secs = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    format_utc(secs)
}

/// Formats seconds since the Unix epoch as ISO 8601 UTC (proleptic Gregorian calendar).
pub(crate) fn format_utc(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, (rem / 60) % 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_formatting() {
        assert_eq!(format_utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(format_utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(format_utc(1_797_127_322), "2026-12-13T02:02:02Z");
    }

    #[test]
    fn round_trip_and_extras() {
        let mut m = LibraryMeta::new("talos-arm6", 12, 6, 3);
        m.extra.insert("n".into(), "200".into());
        m.extra.insert("note".into(), "not json".into());
        let kv = m.to_key_values();
        let back = LibraryMeta::from_key_values(kv.iter().map(|(k, v)| (k.as_str(), Some(v.as_str())))).unwrap();
        assert_eq!(back, m);
        assert_eq!(back.extra_json("n"), Some(json!(200)));
    }

    #[test]
    fn lenient_strings_and_version_forms() {
        let m = LibraryMeta::new("talos-arm6", 12, 6, 3);
        let mut kv = m.to_key_values();
        kv[0].1 = "1".into(); // integer form of the version
        kv[1].1 = "talos-arm6".into(); // not JSON: accepted verbatim
        let back = LibraryMeta::from_key_values(kv.iter().map(|(k, v)| (k.as_str(), Some(v.as_str())))).unwrap();
        assert_eq!(back.model, "talos-arm6");
        kv[0].1 = "\"2\"".into();
        let err = LibraryMeta::from_key_values(kv.iter().map(|(k, v)| (k.as_str(), Some(v.as_str()))));
        assert!(matches!(err, Err(DatasetError::UnsupportedVersion { .. })));
    }
}
