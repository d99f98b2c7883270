//! # memmo-dynamics
//!
//! Rigid-body dynamics in Pinocchio's conventions: models from URDF/SRDF (with reduced models),
//! configuration-space operations, kinematics, Jacobians, centre of mass, RNEA, CRBA, ABA, the
//! inverse inertia matrix, analytical derivatives and contact-constrained dynamics.
//!
//! Algorithms are functions over an immutable [`Model`] and a preallocated [`Data`]; once a
//! `Data` exists they do not allocate.

// `!(x > 0.0)` is how input checks reject NaN along with the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
/// The body of a function that runs `$body` compiled for AVX2 + FMA when the CPU has them
/// (checked at run time: the default x86-64 target is SSE2 only), else the generic build of the
/// same code. `$body` is `#[inline(always)]`, so the wider registers reach its inlined spatial
/// algebra and loops; the same path is taken on every thread.
macro_rules! fma_dispatch {
    ($body:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty) => {{
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        #[allow(clippy::too_many_arguments)]
        unsafe fn avx($($arg: $ty),*) -> $ret {
            $body($($arg),*)
        }
        #[cfg(target_arch = "x86_64")]
        {
            if crate::linalg::has_fma() {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                return unsafe { avx($($arg),*) };
            }
        }
        $body($($arg),*)
    }};
}

pub mod aba;
pub mod com;
pub mod config;
pub mod contact;
pub mod crba;
pub mod data;
pub mod derivatives;
pub mod error;
pub mod jacobian;
pub mod joint;
pub mod kinematics;
/// Small dense kernels; public for the Cholesky factorisation that `memmo_mpc` shares (one
/// convention for the crate family) and for the linear-algebra benchmark against faer.
pub mod linalg;
pub mod model;
pub mod presets;
pub mod reduce;
pub mod rnea;
pub mod spatial;
pub mod srdf;
pub mod urdf;
mod world;

pub use aba::{aba, aba_fext};
pub use com::{center_of_mass, center_of_mass_v, center_of_mass_va, jacobian_center_of_mass};
pub use config::{d_difference, d_integrate, difference, integrate, is_normalized, neutral, normalize, random_configuration, Arg};
pub use contact::{contact_dynamics, contact_dynamics_derivatives, Contact, ContactData, ContactType};
pub use crba::{cholesky_decompose, compute_minverse, crba};
pub use data::Data;
pub use derivatives::{
    compute_aba_derivatives, compute_aba_derivatives_fext, compute_forward_kinematics_derivatives, compute_rnea_derivatives, compute_rnea_derivatives_fext,
    frame_acceleration_derivatives, FrameAccelerationDerivatives,
};
pub use error::{DynamicsError, Result};
pub use jacobian::{compute_frame_jacobian, compute_joint_jacobians, frame_jacobian, joint_jacobian};
pub use joint::{Axis, JointType};
pub use kinematics::{
    forward_kinematics, forward_kinematics_v, forward_kinematics_va, frame_acceleration, frame_classical_acceleration, frame_velocity,
    frames_forward_kinematics, update_frame_placement, update_frame_placements, ReferenceFrame,
};
pub use model::{Frame, FrameIndex, FrameType, Joint, JointIndex, Model};
pub use presets::{load_preset, Preset, RobotFiles};
pub use reduce::build_reduced_model;
pub use rnea::{compute_generalized_gravity, nonlinear_effects, rnea, rnea_fext};
pub use spatial::{Force, Inertia, Motion, SE3};
