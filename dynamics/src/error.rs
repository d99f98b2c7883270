//! Typed errors of the dynamics crate.

use thiserror::Error;

/// Everything that can go wrong when loading models or calling algorithms with user input.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DynamicsError {
    /// A file could not be read.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// The URDF text is not a valid robot description.
    #[error("invalid URDF: {0}")]
    Urdf(String),
    /// The SRDF text is not valid.
    #[error("invalid SRDF: {0}")]
    Srdf(String),
    /// A model would be inconsistent.
    #[error("invalid model: {0}")]
    InvalidModel(String),
    /// No joint of that name.
    #[error("unknown joint '{0}'")]
    UnknownJoint(String),
    /// No frame of that name.
    #[error("unknown frame '{0}'")]
    UnknownFrame(String),
    /// A frame index past the end.
    #[error("frame index {index} out of range (model has {nframes} frames)")]
    FrameIndex {
        /// Offending index.
        index: usize,
        /// Number of frames.
        nframes: usize,
    },
    /// No reference configuration of that name.
    #[error("unknown reference configuration '{0}'")]
    UnknownConfiguration(String),
    /// No preset of that name.
    #[error("unknown model preset '{0}' (known: talos-arm6, talos-wb22, talos-legs14, talos-full)")]
    UnknownPreset(String),
    /// Robot description files not found.
    #[error("robot description not found: {0}")]
    MissingRobotData(String),
    /// A vector or matrix has the wrong size.
    #[error("{what} has length {got}, expected {expected}")]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A vector holds NaN or infinity.
    #[error("{what} has a non-finite entry at index {index}")]
    NonFinite {
        /// Which argument.
        what: &'static str,
        /// First offending index.
        index: usize,
    },
    /// Bad argument value.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// A linear system could not be solved.
    #[error("numerical failure: {0}")]
    Numerical(String),
}

/// Result alias of the dynamics crate.
pub type Result<T> = std::result::Result<T, DynamicsError>;
