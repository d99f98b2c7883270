//! # memmo-library-builder
//!
//! Batch generation of trajectory libraries (`memmo build-library`): N reaching tasks planned
//! in parallel worker processes, each with its own Python interpreter running the OMPL-driven
//! planner of `memmo-planner`; results journalled as they arrive, shards (datasets crate) that
//! make a killed run resumable without redoing finished tasks, the final Parquet library and a
//! summary.

pub mod build;
pub mod codec;
pub mod error;
pub mod tasks;
pub mod worker;

pub use build::{build, AvoidCostHook, BuildOptions, BuildSummary, RunSpec};
pub use codec::TaskResult;
pub use error::{BuildError, Result};
pub use tasks::{Targets, DEFAULT_BOX};
pub use worker::{worker_loop, TaskRunner, WorkerConfig};
