//! # memmo-planner
//!
//! A CBiRRT-style constrained bidirectional planner (Berenson et al. 2009) for the memory of
//! motion: OMPL 2.0.1's `RRTConnect` (with `ProjectedStateSpace` for the free-flyer model whose
//! soles stay fixed) driven through its Python bindings, with every callback OMPL makes (state
//! validity, constraint projection, function and Jacobian) implemented here in Rust.
//!
//! * [`geometry`] (memmo_scenario's): capsules and exact segment-segment distances (the validity hot path);
//! * [`mesh`]: STL loading and conservative capsule fitting;
//! * [`coal`]: Coal 3's mesh and shape queries through a C++ shim;
//! * [`collision`]: the collision model of Talos and the pole (meshes, hulls or capsules);
//! * [`problem`]: validity, the sole constraint and its projection, goal sampling (IK),
//!   time parametrisation onto the OCP grid, quasi-static torques, clearance;
//! * [`seeds`]: per-task seeds;
//! * `ompl` (feature `python`): the OMPL driver.

// `!(x > 0.0)` is how input checks reject NaN along with the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
pub mod coal;
pub mod collision;
pub mod error;
/// Capsules and the one segment-segment distance, from the scenario crate (shared with the OCP).
pub use memmo_scenario::geometry;
pub mod mesh;
#[cfg(feature = "python")]
pub mod ompl;
pub mod problem;
pub mod seeds;

pub use collision::{CollisionGeometry, CollisionModel, CollisionOptions, Hit, Pole};
pub use error::{PlannerError, Result};
pub use problem::{DenseCheck, DenseInvalid, Kind, PlanStatus, Problem, ProblemOptions, Reject, Simplify, Trajectory, DT, T_STEPS};
pub use seeds::task_seed;
