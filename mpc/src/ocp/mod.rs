//! The thesis' optimal control problems as builders: [`reach`] (Sec. 4.3), [`avoid`] (Sec. 7.3),
//! [`walk`] (Sec. 5.2), [`push`] (Sec. 6.2.1) and [`stairs`] (Sec. 6.2.2).
//!
//! Each builder takes a parameter struct whose `Default` holds the thesis' values (SPEC
//! section 7; every weight and parameter can be overridden) and returns the
//! [`crate::ShootingProblem`] with its initial state, the default warm start (`x0` repeated and
//! the gravity / quasi-static torque), named cost handles over every knot ([`CostHandles`]) and
//! the frames it uses. The walking builders also return a [`LocomotionHorizon`] that builds the
//! running model of any future knot for a receding-horizon MPC (Alg. 2).
//!
//! Conventions: costs are `weight * activation(residual)` with Crocoddyl's 1/2 factor on
//! quadratic activations (the thesis writes `r^T B r`, we keep its numbers); a weight of 0 leaves
//! a term out of the problem.

pub mod common;
pub mod gait;
pub mod manipulation;
pub mod push;
pub mod stairs;
pub mod walk;

pub use common::{state_limits, BodyWeights, CostHandles, Ocp, StateWeights};
pub use gait::{bezier_swing, swing_placement, Foot, Footstep, Gait, KnotInfo, LocomotionHorizon, Phase, Schedule, Steps};
pub use manipulation::{
    avoid, reach, trajectory_clearances, AvoidParams, CollisionThreshold, ControlRegularization, ManipulationOcp, Pole, ReachParams, ReachWeights,
};
pub use push::{push, PushParams, PushWeights};
pub use stairs::{stairs, stairs_footsteps, Staircase, StairsParams, StairsWeights};
pub use walk::{check_walk_task, walk, walk_task, ContactCostParams, CopCost, LocomotionOcp, WalkParams, WalkWeights};
