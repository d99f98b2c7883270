//! The MPC's policy and the low level that turns it into torques at the plant rate.
//!
//! An MPC cycle solved at the measured state `x_0` and target `r_0` publishes
//! `{t_0, x_0, u_0, K_0, r_0, K_r}` with `K_0 = du_0/dx_0` (the Riccati gain, in the tangent
//! space of `x_0`) and `K_r = du_0/dr*` (thesis Sec. 4.2). Between two cycles the low level
//! evaluates, at every plant step with the measured state `x^` and the current target `r*`:
//!
//! * `riccati`: `u = u_0 + K_0 (x^ (-) x_0) + K_r (r* - r_0)` (thesis (4.20)): the first-order
//!   Taylor expansion of the MPC around the point it was solved at;
//! * `zoh`: `u = u_0`, held until the next policy (no gains);
//! * `pd`: `u = u_0 - K_p (q^ - q_0) - K_d (v^ - v_0)` on the actuated joints, constant diagonal
//!   gains in place of `K_0` (the "fixed gain matrix" of Sec. 4.4.1).
//!
//! Torques are then clipped to the effort limits; the low level counts the clipped samples.

use crate::error::{ControlError, Result};
use memmo_mpc::StateMultibody;
use nalgebra::{DMatrix, DVector};

/// What the MPC publishes each cycle.
#[derive(Clone, Debug)]
pub struct Policy {
    /// Index of the MPC cycle that produced it.
    pub cycle: usize,
    /// Simulated time of the measurement it was solved at.
    pub t0: f64,
    /// The measured state it was solved at.
    pub x0: DVector<f64>,
    /// The optimal first control.
    pub u0: DVector<f64>,
    /// `K_0 = du_0/dx_0` (nu x ndx).
    pub k0: DMatrix<f64>,
    /// The target it was solved for (`None`: the OCP has no target).
    pub r0: Option<[f64; 3]>,
    /// `K_r = du_0/dr*` (nu x 3), when the target moves.
    pub kr: Option<DMatrix<f64>>,
}

/// The low-level feedback.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Feedback {
    /// Riccati interpolation (4.20).
    Riccati,
    /// Zero-order hold of `u_0`.
    Zoh,
    /// `u_0` plus constant joint PD gains (N m / rad, N m s / rad).
    Pd {
        /// Position gain.
        kp: f64,
        /// Velocity gain.
        kd: f64,
    },
}

impl std::str::FromStr for Feedback {
    type Err = ControlError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "riccati" => Ok(Feedback::Riccati),
            "zoh" => Ok(Feedback::Zoh),
            "pd" => Ok(Feedback::Pd { kp: Feedback::DEFAULT_KP, kd: Feedback::DEFAULT_KD }),
            _ => Err(ControlError::InvalidArgument(format!("unknown feedback '{s}' (riccati, zoh or pd)"))),
        }
    }
}

impl Feedback {
    /// Default PD position gain.
    pub const DEFAULT_KP: f64 = 200.0;
    /// Default PD velocity gain.
    pub const DEFAULT_KD: f64 = 10.0;

    /// The name used on the command line and in logs.
    pub fn name(&self) -> &'static str {
        match self {
            Feedback::Riccati => "riccati",
            Feedback::Zoh => "zoh",
            Feedback::Pd { .. } => "pd",
        }
    }
}

/// The low level: evaluates the policy at the plant rate (allocation-free after construction).
pub struct LowLevel {
    state: StateMultibody,
    feedback: Feedback,
    effort: Vec<f64>,
    dx: DVector<f64>,
    u: DVector<f64>,
    /// Index in the tangent space of the first actuated joint (6 with a free flyer).
    first_joint: usize,
    /// Plant steps evaluated.
    pub samples: usize,
    /// Samples with at least one torque clipped.
    pub clipped_samples: usize,
    /// Torque entries clipped.
    pub clipped_entries: usize,
}

impl std::fmt::Debug for LowLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LowLevel").field("feedback", &self.feedback).field("samples", &self.samples).finish()
    }
}

impl LowLevel {
    /// A low level for `state`'s model with these effort limits (one per actuated joint).
    pub fn new(state: StateMultibody, feedback: Feedback, effort: &[f64]) -> Result<Self> {
        let nv = state.nv;
        let first_joint = if state.model().has_free_flyer() { 6 } else { 0 };
        if effort.len() + first_joint != nv {
            return Err(ControlError::InvalidArgument(format!("{} effort limits for {} actuated joints", effort.len(), nv - first_joint)));
        }
        if let Feedback::Pd { kp, kd } = feedback {
            if !(kp.is_finite() && kd.is_finite() && kp >= 0.0 && kd >= 0.0) {
                return Err(ControlError::InvalidArgument(format!("PD gains must be finite and >= 0, got {kp}, {kd}")));
            }
        }
        Ok(Self {
            dx: DVector::zeros(2 * nv),
            u: DVector::zeros(effort.len()),
            effort: effort.to_vec(),
            state,
            feedback,
            first_joint,
            samples: 0,
            clipped_samples: 0,
            clipped_entries: 0,
        })
    }

    /// The feedback mode.
    pub fn feedback(&self) -> Feedback {
        self.feedback
    }

    /// The torque for the measured state `x_hat` and current target `r` under `policy`, before
    /// clipping (written into `out`).
    pub fn command_unclipped(&mut self, policy: &Policy, x_hat: &[f64], r: Option<[f64; 3]>, out: &mut [f64]) {
        out.copy_from_slice(policy.u0.as_slice());
        match self.feedback {
            Feedback::Zoh => {}
            Feedback::Riccati => {
                self.state.diff(policy.x0.as_slice(), x_hat, self.dx.as_mut_slice());
                self.u.gemv(1.0, &policy.k0, &self.dx, 0.0);
                if let (Some(kr), Some(r0), Some(r)) = (&policy.kr, policy.r0, r) {
                    let dr = nalgebra::Vector3::new(r[0] - r0[0], r[1] - r0[1], r[2] - r0[2]);
                    self.u.gemv(1.0, kr, &dr, 1.0);
                }
                for (o, du) in out.iter_mut().zip(self.u.iter()) {
                    *o += du;
                }
            }
            Feedback::Pd { kp, kd } => {
                self.state.diff(policy.x0.as_slice(), x_hat, self.dx.as_mut_slice());
                let nv = self.state.nv;
                for (i, o) in out.iter_mut().enumerate() {
                    let j = self.first_joint + i;
                    *o -= kp * self.dx[j] + kd * self.dx[nv + j];
                }
            }
        }
    }

    /// [`Self::command_unclipped`] clipped to the effort limits; returns whether any entry was
    /// clipped (and counts it).
    pub fn command(&mut self, policy: &Policy, x_hat: &[f64], r: Option<[f64; 3]>, out: &mut [f64]) -> bool {
        self.command_unclipped(policy, x_hat, r, out);
        let mut n = 0;
        for (o, &e) in out.iter_mut().zip(&self.effort) {
            if *o > e {
                *o = e;
                n += 1;
            } else if *o < -e {
                *o = -e;
                n += 1;
            } else if !o.is_finite() {
                // a non-finite command holds no torque (the diverged policy is reported upstream)
                *o = 0.0;
                n += 1;
            }
        }
        self.samples += 1;
        if n > 0 {
            self.clipped_samples += 1;
            self.clipped_entries += n;
        }
        n > 0
    }
}
