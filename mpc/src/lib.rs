//! # memmo-mpc
//!
//! Optimal control in Crocoddyl's architecture: residual -> activation -> cost -> differential
//! action model (free or contact forward dynamics) -> Euler-integrated action model -> shooting
//! problem -> FDDP solver, plus Riccati and target sensitivities and the thesis' OCP builders.

// `!(x > 0.0)` is how input checks reject NaN along with the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
pub mod activation;
pub mod actuation;
mod backward;
pub mod contact;
pub mod cost;
pub mod dam;
pub mod error;
pub mod fddp;
pub mod integrator;
pub mod linalg;
pub mod ocp;
mod pool;
pub mod problem;
pub mod residual;
pub mod sensitivity;
pub mod state;

pub use activation::{Activation, ActivationData};
pub use actuation::Actuation;
pub use contact::{ContactModelMultiple, ContactsView};
pub use cost::{CostModelResidual, CostModelSum};
pub use dam::{DamData, DifferentialActionModel, Dynamics};
pub use error::{MpcError, Result};
pub use fddp::{Callback, CallbackLogger, CallbackVerbose, SolverFDDP};
pub use integrator::{ActionData, IntegratedActionModelEuler};
pub use problem::ShootingProblem;
pub use state::StateMultibody;
