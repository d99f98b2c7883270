//! Errors of the memory.

use thiserror::Error;

/// Result with a [`MemoryError`].
pub type Result<T> = std::result::Result<T, MemoryError>;

/// What can go wrong when opening or querying a memory.
#[derive(Debug, Error)]
pub enum MemoryError {
    /// The library file is unreadable, corrupt or inconsistent.
    #[error("library: {0}")]
    Dataset(#[from] memmo_datasets::DatasetError),
    /// Building or solving the refinement OCP failed.
    #[error("refinement OCP: {0}")]
    Ocp(#[from] memmo_mpc::MpcError),
    /// The model of the library could not be loaded.
    #[error("model: {0}")]
    Model(#[from] memmo_dynamics::DynamicsError),
    /// The library cannot be used as a memory (no successful trajectory, unsupported model or
    /// OCP, bad metadata).
    #[error("unusable library: {0}")]
    Unusable(String),
    /// A request argument is wrong (dimension, non-finite value, k = 0, ...).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}
