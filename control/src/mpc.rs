//! The receding-horizon MPC (thesis Alg. 1 and 3): one FDDP iteration per cycle from the
//! previous solution shifted by one knot, with the measured state as `x_0`.
//!
//! A cycle is
//! 1. [`RecedingHorizonMpc::set_target`]: the time-varying reference of the cycle (the hand
//!    target `r*`, shared by every knot);
//! 2. [`RecedingHorizonMpc::prepare`]: `x[0..T-1] <- x[1..T]`, `u[0..T-2] <- u[1..T-1]` (the last
//!    knot repeated, as Crocoddyl users shift), `x[0] <- x^`, and the problem's `x_0 <- x^`;
//! 3. optionally [`RecedingHorizonMpc::offer`]: a memory proposal replaces that warm start when
//!    its cost under the current OCP is lower (Alg. 3 line 16);
//! 4. [`RecedingHorizonMpc::solve_into`]: `iters` FDDP iterations, then the policy
//!    `{t_0, x_0, u_0, K_0, r_0, K_r}` with `K_0 = -K[0]` of the backward pass at the warm
//!    start (Crocoddyl's sign convention is `u = u* - K dx`) and `K_r` from the modified
//!    backward pass of the same iteration.
//!
//! At the end of a task, [`RecedingHorizonMpc::release_step`] switches the hand cost off one
//! knot per cycle from the terminal knot backwards (Alg. 1 lines 21-22), so the robot returns
//! smoothly to its regularisation posture.

use crate::error::{ControlError, Result};
use crate::policy::Policy;
use memmo_memory::accept::{Decision, MemoryAcceptance};
use memmo_mpc::ocp::{CostHandles, KnotInfo, LocomotionHorizon};
use memmo_mpc::residual::{ResidualFrameTranslation, ResidualModel};
use memmo_mpc::{ShootingProblem, SolverFDDP};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// Name of the hand-translation cost in memmo's manipulation OCPs.
pub const HAND_COST: &str = "hand";

/// What one cycle's solve reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveStats {
    /// Cost of the new iterate.
    pub cost: f64,
    /// FDDP iterations (Crocoddyl's count).
    pub iterations: usize,
    /// Stopping criterion.
    pub stop: f64,
    /// Largest gap of the new iterate.
    pub ffeas: f64,
    /// Step length of the last iteration.
    pub step: f64,
    /// Whether the solver reported convergence.
    pub converged: bool,
}

/// The receding-horizon MPC over a shooting problem.
pub struct RecedingHorizonMpc {
    solver: SolverFDDP,
    costs: CostHandles,
    hand: Option<Arc<ResidualFrameTranslation>>,
    ws_xs: Vec<DVector<f64>>,
    ws_us: Vec<DVector<f64>>,
    acceptance: MemoryAcceptance,
    iters: usize,
    released: usize,
    target: Option<[f64; 3]>,
    moving_target: bool,
    locomotion: Option<Locomotion>,
}

/// A walking MPC's timeline (Alg. 2): the problem's knot 0 is timeline knot `first`.
struct Locomotion {
    horizon: LocomotionHorizon,
    first: usize,
    dt: f64,
}

impl std::fmt::Debug for RecedingHorizonMpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecedingHorizonMpc").field("horizon", &self.horizon()).field("iters", &self.iters).finish()
    }
}

impl RecedingHorizonMpc {
    /// An MPC over `problem` (its cost handles and, for a reaching task, the shared hand
    /// residual), warm-started from `(xs, us)`, running `iters` FDDP iterations per cycle on
    /// `threads` threads.
    pub fn new(
        problem: ShootingProblem,
        costs: CostHandles,
        hand: Option<Arc<ResidualFrameTranslation>>,
        xs: Vec<DVector<f64>>,
        us: Vec<DVector<f64>>,
        iters: usize,
        threads: usize,
    ) -> Result<Self> {
        if iters == 0 {
            return Err(ControlError::InvalidArgument("the MPC needs at least one FDDP iteration per cycle".into()));
        }
        let mut problem = problem;
        problem.set_nthreads(threads.max(1))?;
        let t = problem.horizon();
        if xs.len() != t + 1 || us.len() != t {
            return Err(ControlError::InvalidArgument(format!("warm start of {} states and {} controls for a horizon of {t}", xs.len(), us.len())));
        }
        let hand = hand.filter(|_| costs.names().iter().any(|n| n == HAND_COST));
        let target = hand.as_ref().and_then(|h| h.reference()).map(|r| [r[0], r[1], r[2]]);
        let solver = SolverFDDP::new(problem);
        Ok(Self {
            solver,
            costs,
            hand,
            ws_xs: xs,
            ws_us: us,
            acceptance: MemoryAcceptance::new(),
            iters,
            released: 0,
            target,
            moving_target: false,
            locomotion: None,
        })
    }

    /// Number of running knots.
    pub fn horizon(&self) -> usize {
        self.solver.horizon()
    }

    /// The solver (its last iterate and settings).
    pub fn solver(&self) -> &SolverFDDP {
        &self.solver
    }

    /// The solver, mutable (for its settings).
    pub fn solver_mut(&mut self) -> &mut SolverFDDP {
        &mut self.solver
    }

    /// The cost handles of every knot.
    pub fn costs(&self) -> &CostHandles {
        &self.costs
    }

    /// The current hand target (None when the OCP has no hand cost).
    pub fn target(&self) -> Option<[f64; 3]> {
        self.target
    }

    /// Whether the target may change between cycles: then every cycle also computes `K_r`.
    pub fn set_moving_target(&mut self, moving: bool) {
        self.moving_target = moving;
        self.solver.sensitivity = (moving && self.hand.is_some()).then(|| HAND_COST.to_string());
    }

    /// Sets the hand target of every knot.
    pub fn set_target(&mut self, r: [f64; 3]) -> Result<()> {
        let Some(hand) = &self.hand else { return Ok(()) };
        if r.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::InvalidArgument(format!("target {r:?} is not finite")));
        }
        if self.target != Some(r) {
            hand.set_reference(&r)?;
            self.target = Some(r);
        }
        Ok(())
    }

    /// Solves the first problem at `x` from the warm start given at construction until
    /// convergence (or `maxiter`), as before the motion starts (Alg. 1 line 9).
    pub fn initial_solve(&mut self, x: &[f64], maxiter: usize) -> Result<SolveStats> {
        self.solver.problem.set_x0(x)?;
        self.ws_xs[0].copy_from_slice(x);
        let converged = self.solver.solve(Some(&self.ws_xs), Some(&self.ws_us), maxiter, false, None)?;
        Ok(self.stats(converged))
    }

    /// Makes this a walking MPC (Alg. 2): the problem is the window of `horizon`'s timeline that
    /// ends before [`LocomotionHorizon::next_knot`], and [`Self::prepare_at`] recedes it to the
    /// knot of the cycle's time (`dt` per knot).
    pub fn set_locomotion(&mut self, horizon: LocomotionHorizon, dt: f64) -> Result<()> {
        let t = self.horizon();
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::InvalidArgument(format!("the knot duration must be positive, got {dt}")));
        }
        let first = horizon.next_knot().checked_sub(t).ok_or_else(|| ControlError::InvalidArgument("the locomotion horizon is behind the problem".into()))?;
        self.locomotion = Some(Locomotion { horizon, first, dt });
        Ok(())
    }

    /// The timeline knot of the problem's knot 0 (walking MPC).
    pub fn first_knot(&self) -> Option<usize> {
        self.locomotion.as_ref().map(|l| l.first)
    }

    /// Timeline knot `k` of the walking MPC's contact schedule.
    pub fn knot_info(&self, k: usize) -> Option<KnotInfo> {
        self.locomotion.as_ref().map(|l| l.horizon.knot(k))
    }

    /// Shifts the last solution by one knot into the warm start, with `x_meas` as its first
    /// state and as the problem's initial state.
    pub fn prepare(&mut self, x_meas: &[f64]) -> Result<()> {
        self.shift(x_meas, 1)
    }

    /// The cycle's warm start at time `t`: a walking MPC first recedes its problem to the
    /// timeline knot `floor(t / dt)` (zero, one or several knots: the cycle time is not the knot
    /// duration) and shifts the last solution by as many knots; any other MPC shifts by one knot
    /// ([`Self::prepare`]). Returns the number of knots shifted.
    pub fn prepare_at(&mut self, x_meas: &[f64], t: f64) -> Result<usize> {
        let Some(l) = self.locomotion.as_mut() else {
            self.shift(x_meas, 1)?;
            return Ok(1);
        };
        let want = (t / l.dt + 1e-9).floor().max(0.0) as usize;
        let n = want.saturating_sub(l.first);
        for _ in 0..n {
            l.horizon.recede(&mut self.solver.problem)?;
        }
        l.first += n;
        self.shift(x_meas, n)?;
        Ok(n)
    }

    fn shift(&mut self, x_meas: &[f64], n: usize) -> Result<()> {
        self.solver.problem.set_x0(x_meas)?;
        let t = self.horizon();
        for k in 0..=t {
            self.ws_xs[k].copy_from(&self.solver.xs[(k + n).min(t)]);
        }
        for k in 0..t {
            self.ws_us[k].copy_from(&self.solver.us[(k + n).min(t - 1)]);
        }
        self.ws_xs[0].copy_from_slice(x_meas);
        Ok(())
    }

    /// The contact wrenches (LOCAL, 6-D) the last iterate predicts at knot 0 for the contacts
    /// `names`, `None` for an inactive one.
    pub fn predicted_forces(&self, names: &[String], out: &mut [Option<[f64; 6]>]) {
        for o in out.iter_mut() {
            *o = None;
        }
        let Some(c) = self.solver.problem.running_data(0).and_then(|d| d.dam.contacts.as_ref()) else { return };
        let l = c.data.lambda.as_slice();
        for (i, name) in c.names.iter().enumerate() {
            if let Some(j) = names.iter().position(|n| n == name) {
                if j < out.len() && l.len() >= 6 * (i + 1) {
                    let mut w = [0.0; 6];
                    w.copy_from_slice(&l[6 * i..6 * i + 6]);
                    out[j] = Some(w);
                }
            }
        }
    }

    /// Alg. 3's rule before the first solve: the proposal (its first state replaced by `x`)
    /// becomes the warm start of [`Self::initial_solve`] when its cost under the OCP is lower
    /// than that of the warm start given at construction (both with `x` as their first state).
    pub fn offer_initial(&mut self, x: &[f64], xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<Decision> {
        let t = self.horizon();
        if xs.len() != t + 1
            || us.len() != t
            || xs.iter().zip(&self.ws_xs).any(|(a, b)| a.len() != b.len())
            || us.iter().zip(&self.ws_us).any(|(a, b)| a.len() != b.len())
        {
            return Err(ControlError::InvalidArgument(format!(
                "a proposal of {} states and {} controls for a horizon of {t} (or of other sizes)",
                xs.len(),
                us.len()
            )));
        }
        if xs.iter().chain(us).any(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(ControlError::InvalidArgument("the proposal has a non-finite entry".into()));
        }
        self.solver.problem.set_x0(x)?;
        self.ws_xs[0].copy_from_slice(x);
        let current_cost = self.solver.problem.calc(&self.ws_xs, &self.ws_us)?;
        let mut pxs = xs.to_vec();
        pxs[0].copy_from_slice(x);
        let memory_cost = self.solver.problem.calc(&pxs, us)?;
        let accepted = memory_cost.is_finite() && (!current_cost.is_finite() || memory_cost < current_cost);
        if accepted {
            for (d, s) in self.ws_xs.iter_mut().zip(&pxs) {
                d.copy_from(s);
            }
            for (d, s) in self.ws_us.iter_mut().zip(us) {
                d.copy_from(s);
            }
        }
        Ok(Decision { accepted, memory_cost, current_cost })
    }

    /// Alg. 3's acceptance rule (after [`Self::prepare`]): the proposal, with its first state
    /// replaced by the measured one, becomes the warm start when its cost under the current OCP
    /// is lower than the shifted last solution's.
    pub fn offer(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<Decision> {
        let s = &mut self.solver;
        let d = self.acceptance.decide(&mut s.problem, &s.xs, &s.us, xs, us)?;
        if d.accepted {
            let (pxs, pus) = self.acceptance.warm_start();
            for (dst, src) in self.ws_xs.iter_mut().zip(pxs) {
                dst.copy_from(src);
            }
            for (dst, src) in self.ws_us.iter_mut().zip(pus) {
                dst.copy_from(src);
            }
        }
        Ok(d)
    }

    /// Runs the cycle's FDDP iterations from the warm start and writes the policy into
    /// `policy` (whose buffers are reused).
    pub fn solve_into(&mut self, cycle: usize, t0: f64, policy: &mut Policy) -> Result<SolveStats> {
        let converged = self.solver.solve(Some(&self.ws_xs), Some(&self.ws_us), self.iters, false, None)?;
        let stats = self.stats(converged);
        if !stats.cost.is_finite() || self.solver.us.first().is_some_and(|u| u.iter().any(|v| !v.is_finite())) {
            return Err(ControlError::Mpc(memmo_mpc::MpcError::Diverged(format!("the MPC diverged at cycle {cycle} (cost {})", stats.cost))));
        }
        self.write_policy(cycle, t0, policy);
        Ok(stats)
    }

    /// The policy of the solver's current iterate (after a solve).
    pub fn write_policy(&self, cycle: usize, t0: f64, policy: &mut Policy) {
        let s = &self.solver;
        policy.cycle = cycle;
        policy.t0 = t0;
        policy.x0.copy_from(s.problem.x0());
        policy.u0.copy_from(&s.us[0]);
        // K_0 = du_0/dx_0 = -K[0]
        for (dst, src) in policy.k0.iter_mut().zip(s.kk[0].iter()) {
            *dst = -src;
        }
        policy.r0 = self.target;
        policy.kr = match (&s.kr0, self.moving_target) {
            (Some(kr), true) => match policy.kr.take() {
                Some(mut m) if m.shape() == kr.shape() => {
                    m.copy_from(kr);
                    Some(m)
                }
                _ => Some(kr.clone()),
            },
            _ => None,
        };
    }

    /// An empty policy of the right sizes (to be filled by [`Self::solve_into`]).
    pub fn empty_policy(&self) -> Policy {
        let s = &self.solver;
        let (nx, ndx, nu) = (s.problem.nx(), s.problem.ndx(), s.us[0].len());
        Policy { cycle: 0, t0: 0.0, x0: DVector::zeros(nx), u0: DVector::zeros(nu), k0: DMatrix::zeros(nu, ndx), r0: None, kr: None }
    }

    fn stats(&self, converged: bool) -> SolveStats {
        let s = &self.solver;
        SolveStats { cost: s.cost, iterations: s.iter, stop: s.stop, ffeas: s.ffeas, step: s.steplength, converged }
    }

    /// Switches the hand cost off at the next knot from the end (terminal knot first); returns
    /// false once every knot is released (or the OCP has no hand cost).
    pub fn release_step(&mut self) -> Result<bool> {
        let t = self.horizon();
        if self.hand.is_none() || self.released > t {
            return Ok(false);
        }
        let knot = t - self.released;
        if self.costs.names_at(knot)?.iter().any(|n| n == HAND_COST) {
            self.costs.set_active_at(knot, HAND_COST, false)?;
        }
        self.released += 1;
        Ok(true)
    }

    /// Knots whose hand cost has been switched off.
    pub fn released(&self) -> usize {
        self.released
    }
}
