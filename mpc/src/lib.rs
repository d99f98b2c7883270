//! Optimal control for memmo (in progress).
