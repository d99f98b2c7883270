//! # memmo-control
//!
//! The closed loop of thesis chapters 4 and 7: a receding-horizon MPC over memmo's OCPs that
//! publishes a policy `{t_0, x_0, u_0, K_0, r_0, K_r}` every cycle, a low level that turns it into
//! torques at the plant rate (Riccati interpolation (4.20), zero-order hold, or joint PD), the
//! latency of the solve felt by the robot, the memory of motion proposing warm starts (Alg. 3),
//! a MuJoCo plant compiled from the same robot description as the MPC model, and the walking
//! MPC of chapter 5 (Alg. 2) on that plant.

// `!(x > 0.0)` is how input checks reject NaN along with the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
pub mod closed_loop;
pub mod error;
pub mod experiment;
pub mod latency;
pub mod log;
pub mod memory;
pub mod mpc;
pub mod plant;
pub mod policy;
pub mod scenario;
pub mod walking;

pub use closed_loop::{write_run, ClosedLoop, LoopOptions, Push, Record, Summary};
pub use error::{ControlError, Result};
pub use experiment::{run_experiment, Outcome};
pub use latency::Latency;
pub use memory::{MemoryInLoop, MemoryLoopOptions, MemorySource};
pub use mpc::RecedingHorizonMpc;
pub use plant::{ContactSummary, MujocoPlant, PlantConfig, Pole, SoleContact, TerrainBox};
pub use policy::{Feedback, LowLevel, Policy};
pub use scenario::{Scenario, ScenarioKind, ScenarioOptions, TargetMotion, WalkOptions, Walking};
pub use walking::{summarize_walk, WalkRecord, WalkSummary};
