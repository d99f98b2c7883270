//! The control crate's errors.

use thiserror::Error;

/// Everything that can go wrong building or running a closed loop.
#[derive(Debug, Error)]
pub enum ControlError {
    /// Bad user input (an option, a size, a name).
    #[error("{0}")]
    InvalidArgument(String),
    /// The MuJoCo plant could not be built or stepped.
    #[error("MuJoCo plant: {0}")]
    Plant(String),
    /// The simulated robot's state became non-finite or MuJoCo flagged it (a diverged simulation).
    #[error("the simulation diverged at t = {t:.4} s: {why}")]
    Diverged {
        /// Simulated time of the failure.
        t: f64,
        /// What was seen.
        why: String,
    },
    /// Robot model.
    #[error(transparent)]
    Dynamics(#[from] memmo_dynamics::DynamicsError),
    /// Optimal control.
    #[error(transparent)]
    Mpc(#[from] memmo_mpc::MpcError),
    /// The memory of motion (in process).
    #[error(transparent)]
    Memory(#[from] memmo_memory::MemoryError),
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

/// `Result` with [`ControlError`].
pub type Result<T> = std::result::Result<T, ControlError>;
