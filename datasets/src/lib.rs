//! Trajectory libraries (in progress).
