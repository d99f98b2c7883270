//! Typed errors of the optimal-control crate.

use memmo_dynamics::DynamicsError;
use thiserror::Error;

/// Everything that can go wrong when building or solving an optimal control problem.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MpcError {
    /// An error of the dynamics layer (model, frame, dimension...).
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
    /// A vector or matrix has the wrong size.
    #[error("{what} has size {got}, expected {expected}")]
    Dimension {
        /// Which argument.
        what: String,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
    /// NaN or infinity in user input.
    #[error("{what} has a non-finite entry at index {index}")]
    NonFinite {
        /// Which argument.
        what: String,
        /// First offending index.
        index: usize,
    },
    /// A named cost or contact does not exist.
    #[error("unknown {kind} '{name}'")]
    UnknownName {
        /// "cost" or "contact".
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// Invalid parameter.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// The solver could not proceed (regularisation saturated, NaN in the rollout...).
    #[error("solver diverged: {0}")]
    Diverged(String),
}

/// Result alias of the optimal-control crate.
pub type Result<T> = std::result::Result<T, MpcError>;

/// Checks a vector's size and finiteness, naming it only on failure (no allocation on success).
pub fn check_vec_with(what: impl FnOnce() -> String, x: &[f64], expected: usize) -> Result<()> {
    if x.len() != expected {
        return Err(MpcError::Dimension { what: what(), expected, got: x.len() });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(MpcError::NonFinite { what: what(), index: i });
    }
    Ok(())
}

/// Checks a vector's size and finiteness.
pub fn check_vec(what: &str, x: &[f64], expected: usize) -> Result<()> {
    if x.len() != expected {
        return Err(MpcError::Dimension { what: what.to_string(), expected, got: x.len() });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(MpcError::NonFinite { what: what.to_string(), index: i });
    }
    Ok(())
}
