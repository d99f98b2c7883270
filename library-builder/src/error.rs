//! Typed errors of the library builder.

/// Errors of the library builder.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// Bad options.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// The model could not be loaded.
    #[error(transparent)]
    Dynamics(#[from] memmo_dynamics::DynamicsError),
    /// Reading or writing library files.
    #[error(transparent)]
    Dataset(#[from] memmo_datasets::DatasetError),
    /// A file-system error.
    #[error("{0}")]
    Io(String),
    /// A shard folder of another run is in the way.
    #[error("{0}")]
    RunMismatch(String),
    /// The run folder is held by another builder (the message names its pid).
    #[error("{0}")]
    Locked(String),
    /// Interrupted (Ctrl-C): what is done is kept, the same command resumes.
    #[error("interrupted; run the same command again to resume")]
    Interrupted,
    /// The merged library failed its check; the output is left as it was.
    #[error("{0}")]
    MergeCheck(String),
    /// The attempts ran out before N trajectories succeeded (the library holds those that did).
    #[error("{0}")]
    Exhausted(String),
    /// Ray (`--ray`): the cluster cannot be reached.
    #[error("ray: {0}")]
    Ray(String),
    /// The workers failed.
    #[error("worker: {0}")]
    Worker(String),
    /// The planning problem cannot be built from the options (bad pole, start or model files).
    #[error(transparent)]
    Planner(#[from] memmo_planner::PlannerError),
    /// A library cannot be used as a memory (grid), or its refinement failed.
    #[error("{}: {source}", path.display())]
    Memory {
        /// The library.
        path: std::path::PathBuf,
        /// Why.
        source: memmo_memory::MemoryError,
    },
    /// An OCP option is out of range (walk tasks).
    #[error(transparent)]
    Mpc(#[from] memmo_mpc::MpcError),
}

impl BuildError {
    /// True when the error comes from what the caller asked for (bad options, a library that does
    /// not fit), not from the machine or the workers: Python raises `ValueError` for these.
    pub fn is_user_input(&self) -> bool {
        matches!(
            self,
            BuildError::InvalidArgument(_)
                | BuildError::Planner(_)
                | BuildError::Memory { .. }
                | BuildError::Mpc(_)
        )
    }
}

/// Result alias.
pub type Result<T> = std::result::Result<T, BuildError>;

pub(crate) fn io<E: std::fmt::Display>(what: impl std::fmt::Display, e: E) -> BuildError {
    BuildError::Io(format!("{what}: {e}"))
}
