//! Typed errors of the planner.

use memmo_dynamics::DynamicsError;

/// Errors of the planner crate.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// An error of the dynamics crate (model loading, dimensions, ...).
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
    /// A file could not be read.
    #[error("i/o error: {0}")]
    Io(String),
    /// Bad or unsupported collision geometry.
    #[error("collision geometry: {0}")]
    Geometry(String),
    /// Bad user input (target, options, dimensions).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// The model is not one the planner supports.
    #[error("unsupported model: {0}")]
    UnsupportedModel(String),
    /// A numerical failure (singular system, non-finite values).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// Coal (the mesh collision model) could not be loaded or failed on a query.
    #[error("coal: {0}")]
    Coal(String),
    /// An error raised by OMPL or the Python side.
    #[error("ompl: {0}")]
    Ompl(String),
}

/// Result alias of the planner crate.
pub type Result<T> = std::result::Result<T, PlannerError>;
