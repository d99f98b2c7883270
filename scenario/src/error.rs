//! Errors of the scenario types.

use thiserror::Error;

/// Result with a [`ScenarioError`].
pub type Result<T> = std::result::Result<T, ScenarioError>;

/// A scenario description that cannot be used.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The JSON form does not match the type (unknown or missing field, wrong type); the
    /// message names the field.
    #[error("{what}: {source}")]
    Json {
        /// Which description (`ocp_params`, `obstacle`).
        what: &'static str,
        /// serde's message, which names the field.
        source: serde_json::Error,
    },
    /// A value is out of its range (the message names it).
    #[error("{0}")]
    Invalid(String),
}
