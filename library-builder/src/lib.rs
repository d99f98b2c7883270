//! # memmo-library-builder
//!
//! Batch generation of trajectory libraries (`memmo build-library`): N reaching tasks planned
//! in parallel worker processes, each with its own Python interpreter running the OMPL-driven
//! planner of `memmo-planner`; results journalled as they arrive, shards (datasets crate) that
//! make a killed run resumable without redoing finished tasks, the final Parquet library and a
//! summary; and the convergence-grid experiment of thesis Fig. 7.3 (`memmo grid`).

pub mod build;
pub mod codec;
pub mod error;
pub mod grid;
pub mod optimize;
pub mod ray;
pub mod region;
pub mod tasks;
pub mod walk;
pub mod worker;

pub use build::{build, AvoidCostHook, BuildOptions, BuildSummary, RunSpec};
pub use codec::TaskResult;
pub use error::{BuildError, Result};
pub use grid::{run_grid, summary_table, Axis, GridOptions, GridReport, GridRow, MethodSummary};
pub use tasks::{Targets, Task, DEFAULT_BOX};
pub use walk::{
    build_walk_library, is_walk_library, solve_walk_task, WalkLibraryOptions, WalkLibrarySummary,
    WALK_BOX,
};
pub use worker::{worker_loop, TaskRunner, WorkerConfig};
