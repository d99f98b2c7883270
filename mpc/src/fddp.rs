//! The feasibility-prone DDP solver (Mastalli et al. 2020), with Crocoddyl 3's defaults and
//! control flow so that the same problem gives the same iterates.

use crate::backward::RiccatiWork;
use crate::error::{check_vec_with, MpcError, Result};
use crate::integrator::ActionData;
use crate::linalg::{copy_into, gemm, inf_norm, llt_in_place, llt_solve, solve_right_lower, symmetrize_pair, transpose_into};
use crate::problem::{KnotPair, ShootingProblem};
use memmo_dynamics::Model;
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// Up to this tangent dimension the backward pass forms the Q function with dense products of
/// `Fx`, `Fu` (cheaper than the structured step's O(ndx^2) passes at the arm's ndx = 12).
pub(crate) const DENSE_Q_MAX_NDX: usize = 16;

/// Called after every iteration.
pub trait Callback: Send + Sync {
    /// Inspects the solver.
    fn call(&mut self, solver: &SolverFDDP);
}

/// Prints a table row per iteration (iter, cost, stop, grad, reg, step, feasibility gap).
#[derive(Debug, Default)]
pub struct CallbackVerbose {
    header_done: bool,
}

impl Callback for CallbackVerbose {
    fn call(&mut self, s: &SolverFDDP) {
        if !self.header_done {
            println!("{:>5} {:>14} {:>11} {:>11} {:>10} {:>8} {:>11}", "iter", "cost", "stop", "grad", "preg", "step", "||ffeas||");
            self.header_done = true;
        }
        println!("{:>5} {:>14.6e} {:>11.4e} {:>11.4e} {:>10.2e} {:>8.5} {:>11.4e}", s.iter, s.cost, s.stop, s.d[0].abs(), s.preg, s.steplength, s.ffeas);
    }
}

/// Records the per-iteration log in memory.
#[derive(Debug, Default, Clone)]
pub struct CallbackLogger {
    /// (iteration, cost, stop, step length, feasibility gap, regularisation) per iteration.
    pub rows: Vec<(usize, f64, f64, f64, f64, f64)>,
}

impl Callback for CallbackLogger {
    fn call(&mut self, s: &SolverFDDP) {
        self.rows.push((s.iter, s.cost, s.stop, s.steplength, s.ffeas, s.preg));
    }
}

/// The FDDP solver and its iterate.
pub struct SolverFDDP {
    /// The problem being solved.
    pub problem: ShootingProblem,
    /// States (T + 1).
    pub xs: Vec<DVector<f64>>,
    /// Controls (T).
    pub us: Vec<DVector<f64>>,
    /// Gaps `f_t = f(x_{t-1}, u_{t-1}) (-) x_t` (f_0 = x0 (-) xs_0).
    pub fs: Vec<DVector<f64>>,
    /// Feedforward terms.
    pub k: Vec<DVector<f64>>,
    /// Feedback gains (nu x ndx); `u = u* - k - K (x (-) x*)`.
    pub kk: Vec<DMatrix<f64>>,
    /// Value gradients.
    pub vx: Vec<DVector<f64>>,
    /// Value Hessians.
    pub vxx: Vec<DMatrix<f64>>,
    /// Q gradients w.r.t. x.
    pub qx: Vec<DVector<f64>>,
    /// Q gradients w.r.t. u.
    pub qu: Vec<DVector<f64>>,
    /// Q Hessians xx.
    pub qxx: Vec<DMatrix<f64>>,
    /// Q Hessians xu.
    pub qxu: Vec<DMatrix<f64>>,
    /// Q Hessians uu (regularised).
    pub quu: Vec<DMatrix<f64>>,
    /// Cholesky factors of `quu` (`memmo_mpc::linalg::llt_in_place`: `L` below the diagonal,
    /// `1 / L_ii` on it).
    pub quu_llt: Vec<DMatrix<f64>>,
    quuk: Vec<DVector<f64>>,
    xs_try: Vec<DVector<f64>>,
    us_try: Vec<DVector<f64>>,
    dx: Vec<DVector<f64>>,
    riccati: RiccatiWork,
    /// The robot model the Riccati buffers were made for.
    shape_model: Arc<Model>,
    ht: DMatrix<f64>,
    kt: DMatrix<f64>,
    tmp_ndx: DVector<f64>,
    xnext: DVector<f64>,
    /// Cost of the current iterate.
    pub cost: f64,
    cost_try: f64,
    /// Stopping criterion `|d0 + d1 / 2|`.
    pub stop: f64,
    /// Expected improvement terms.
    pub d: [f64; 2],
    dg: f64,
    dq: f64,
    dv: f64,
    /// Actual cost reduction of the last accepted/tried step.
    pub dv_actual: f64,
    /// Expected reduction of the last tried step.
    pub dv_expected: f64,
    /// Dynamic feasibility (infinity norm of the gaps).
    pub ffeas: f64,
    /// Current step length.
    pub steplength: f64,
    /// Iterations performed by the last solve.
    pub iter: usize,
    /// True when the iterate has no gaps.
    pub is_feasible: bool,
    was_feasible: bool,
    /// Primal regularisation.
    pub preg: f64,
    /// Regularisation increase factor.
    pub reg_incfactor: f64,
    /// Regularisation decrease factor.
    pub reg_decfactor: f64,
    /// Minimal regularisation.
    pub reg_min: f64,
    /// Maximal regularisation.
    pub reg_max: f64,
    /// Line-search step lengths.
    pub alphas: Vec<f64>,
    /// Gradient tolerance for accepting steps.
    pub th_grad: f64,
    /// Step length above which the regularisation decreases.
    pub th_stepdec: f64,
    /// Step length at or below which the regularisation increases.
    pub th_stepinc: f64,
    /// Armijo acceptance ratio.
    pub th_acceptstep: f64,
    /// Acceptance ratio of cost-increasing steps that close gaps.
    pub th_acceptnegstep: f64,
    /// Stopping tolerance.
    pub th_stop: f64,
    /// Stop a trial rollout of a feasible iterate as soon as its partial cost proves the step
    /// rejected (same iterates either way; on by default).
    pub early_rejection: bool,
    /// Trial rollouts the last solve stopped early.
    pub early_rejections: usize,
    /// A frame-translation cost whose target sensitivity `K_r` every solve computes at its first
    /// backward pass, where the derivatives are those of the warm start (the MPC's policy:
    /// `K_0` and `K_r` then come from the same backward pass). `None`: not computed.
    pub sensitivity: Option<String>,
    /// `K_r = du_0/dr*` (nu_0 x 3) of the last solve, when [`Self::sensitivity`] names a cost.
    pub kr0: Option<DMatrix<f64>>,
    callbacks: Vec<Box<dyn Callback>>,
    /// The error that ended the last solve early, if any.
    pub last_error: Option<MpcError>,
}

/// The buffers of the Riccati steps (the solver's, borrowed apart from its problem).
struct Riccati<'a> {
    vx: &'a mut [DVector<f64>],
    vxx: &'a mut [DMatrix<f64>],
    qx: &'a mut [DVector<f64>],
    qxx: &'a mut [DMatrix<f64>],
    qu: &'a mut [DVector<f64>],
    qxu: &'a mut [DMatrix<f64>],
    quu: &'a mut [DMatrix<f64>],
    quu_llt: &'a mut [DMatrix<f64>],
    k: &'a mut [DVector<f64>],
    kk: &'a mut [DMatrix<f64>],
    quuk: &'a mut [DVector<f64>],
    fs: &'a mut [DVector<f64>],
    riccati: &'a mut RiccatiWork,
    ht: &'a mut DMatrix<f64>,
    kt: &'a mut DMatrix<f64>,
    preg: f64,
    is_feasible: bool,
}

impl Riccati<'_> {
    /// The terminal value function: `Vxx = Lxx + preg I`, `Vx = Lx (+ Vxx f_T)`.
    #[inline(always)]
    fn terminal(&mut self, td: &ActionData) {
        let t = self.vxx.len() - 1;
        self.vxx[t].copy_from(&td.lxx);
        self.vx[t].copy_from(&td.lx);
        let n = self.vxx[t].nrows();
        for i in 0..n {
            self.vxx[t][(i, i)] += self.preg;
        }
        if !self.is_feasible {
            self.vx[t].gemv(1.0, &self.vxx[t], &self.fs[t], 1.0);
        }
    }

    /// [`Self::knot`] compiled for AVX2 + FMA.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn knot_avx(&mut self, k: usize, d: &ActionData, dt: f64) -> Result<()> {
        self.knot(k, d, dt)
    }

    /// The Riccati step of running knot `k` from `V_{k+1}`: Q function, gains, `V_k`.
    #[inline(always)]
    fn knot(&mut self, k: usize, d: &ActionData, dt: f64) -> Result<()> {
        let n = self.vxx[k].nrows();
        let nu = d.lu.len();
        let (done, todo) = self.vxx.split_at_mut(k + 1);
        let (vxx, vxx_next) = (&mut done[k], &todo[0]);
        if n <= DENSE_Q_MAX_NDX {
            self.riccati.q_function_dense(d, &self.vx[k + 1], vxx_next, &mut self.qx[k], &mut self.qxx[k], &mut self.qu[k], &mut self.qxu[k], &mut self.quu[k]);
        } else {
            self.riccati.q_function(d, dt, &self.vx[k + 1], vxx_next, &mut self.qx[k], &mut self.qxx[k], &mut self.qu[k], &mut self.qxu[k], &mut self.quu[k]);
        }
        copy_into(vxx, &self.qxx[k]);
        copy_into(&mut self.vx[k], &self.qx[k]);
        if nu > 0 {
            for i in 0..nu {
                self.quu[k][(i, i)] += self.preg;
            }
            // Gains through the Cholesky factor Quu = L L^T: H^T = Qxu L^-T, K^T = H^T L^-1
            // (column operations on ndx-long columns), and Qxu K = H^T H.
            copy_into(&mut self.quu_llt[k], &self.quu[k]);
            if !llt_in_place(&mut self.quu_llt[k]) {
                return Err(MpcError::Diverged(format!("backward pass: Quu is not positive definite at knot {k}")));
            }
            let l = &self.quu_llt[k];
            let ht = &mut self.ht;
            // the first nu columns of the column-major buffers are contiguous
            ht.as_mut_slice()[..n * nu].copy_from_slice(self.qxu[k].as_slice());
            solve_right_lower(l, ht, true);
            let kt = &mut self.kt;
            kt.as_mut_slice()[..n * nu].copy_from_slice(&ht.as_slice()[..n * nu]);
            solve_right_lower(l, kt, false);
            transpose_into(&kt.columns(0, nu), &mut self.kk[k]);
            copy_into(&mut self.k[k], &self.qu[k]);
            llt_solve(l, self.k[k].as_mut_slice());
            // value function: Vx = Qx - K^T Qu, Vxx = Qxx - Qxu K
            self.quuk[k].gemv(1.0, &self.quu[k], &self.k[k], 0.0);
            self.vx[k].gemv(-1.0, &kt.columns(0, nu), &self.qu[k], 1.0);
            gemm(-1.0, &ht.columns(0, nu), false, &ht.columns(0, nu), true, 1.0, vxx);
        }
        // Qxx (from the Q function: right symmetric part) and Vxx, symmetric; + preg on
        // the diagonal of Vxx (Crocoddyl's symmetrisation and regularisation).
        let finite = symmetrize_pair(&mut self.qxx[k], vxx, self.preg);
        if !self.is_feasible {
            self.vx[k].gemv(1.0, &*vxx, &self.fs[k], 1.0);
        }
        if !finite || !self.vx[k].as_slice().iter().all(|x| x.is_finite()) {
            return Err(MpcError::Diverged(format!("backward pass: NaN in the value function at knot {k}")));
        }
        Ok(())
    }
}

impl std::fmt::Debug for SolverFDDP {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverFDDP").field("iter", &self.iter).field("cost", &self.cost).field("stop", &self.stop).finish()
    }
}

impl SolverFDDP {
    /// A solver for `problem` with Crocoddyl's defaults.
    pub fn new(problem: ShootingProblem) -> Self {
        let alphas = (0..10).map(|n| 1.0 / 2f64.powi(n)).collect();
        let model = problem.terminal_model().dam.state.model().clone();
        let mut s = Self {
            xs: Vec::new(),
            us: Vec::new(),
            fs: Vec::new(),
            k: Vec::new(),
            kk: Vec::new(),
            vx: Vec::new(),
            vxx: Vec::new(),
            qx: Vec::new(),
            qu: Vec::new(),
            qxx: Vec::new(),
            qxu: Vec::new(),
            quu: Vec::new(),
            quu_llt: Vec::new(),
            quuk: Vec::new(),
            xs_try: Vec::new(),
            us_try: Vec::new(),
            dx: Vec::new(),
            riccati: RiccatiWork::new(&model, 0),
            shape_model: model,
            ht: DMatrix::zeros(0, 0),
            kt: DMatrix::zeros(0, 0),
            tmp_ndx: DVector::zeros(0),
            xnext: DVector::zeros(0),
            problem,
            cost: 0.0,
            cost_try: 0.0,
            stop: 0.0,
            d: [0.0; 2],
            dg: 0.0,
            dq: 0.0,
            dv: 0.0,
            dv_actual: 0.0,
            dv_expected: 0.0,
            ffeas: 0.0,
            steplength: 1.0,
            iter: 0,
            is_feasible: false,
            was_feasible: false,
            preg: 1e-9,
            reg_incfactor: 10.0,
            reg_decfactor: 10.0,
            reg_min: 1e-9,
            reg_max: 1e9,
            alphas,
            th_grad: 1e-12,
            th_stepdec: 0.5,
            th_stepinc: 0.01,
            th_acceptstep: 0.1,
            th_acceptnegstep: 2.0,
            th_stop: 1e-9,
            early_rejection: true,
            early_rejections: 0,
            sensitivity: None,
            kr0: None,
            callbacks: Vec::new(),
            last_error: None,
        };
        s.allocate();
        s
    }

    /// (Re)allocates every buffer for the problem's shape; the iterate becomes `x0` and zero
    /// controls. Settings (step lengths, thresholds, callbacks) are kept.
    fn allocate(&mut self) {
        // The problem is moved out for the call (a terminal-only stand-in holds its place): this
        // runs only when the shape changed, not in a solve's steady state.
        let stand_in = self.problem.terminal_only();
        let problem = std::mem::replace(&mut self.problem, stand_in);
        self.allocate_for(&problem);
        self.problem = problem;
    }

    /// Buffers for the shape of `problem`.
    fn allocate_for(&mut self, problem: &ShootingProblem) {
        let t = problem.horizon();
        let ndx = problem.ndx();
        let nus: Vec<usize> = problem.running_models().iter().map(|m| m.nu()).collect();
        let numax = nus.iter().copied().max().unwrap_or(0);
        let x0 = problem.x0().clone();
        let vec_x = |n: usize| vec![DVector::zeros(ndx); n];
        let vec_u = || nus.iter().map(|&nu| DVector::zeros(nu)).collect::<Vec<_>>();
        self.xs = vec![x0.clone(); t + 1];
        self.us = vec_u();
        self.fs = vec_x(t + 1);
        self.k = vec_u();
        self.kk = nus.iter().map(|&nu| DMatrix::zeros(nu, ndx)).collect();
        self.vx = vec_x(t + 1);
        self.vxx = vec![DMatrix::zeros(ndx, ndx); t + 1];
        self.qx = vec_x(t);
        self.qu = vec_u();
        self.qxx = vec![DMatrix::zeros(ndx, ndx); t];
        self.qxu = nus.iter().map(|&nu| DMatrix::zeros(ndx, nu)).collect();
        self.quu = nus.iter().map(|&nu| DMatrix::zeros(nu, nu)).collect();
        self.quu_llt = nus.iter().map(|&nu| DMatrix::zeros(nu, nu)).collect();
        self.quuk = vec_u();
        self.xs_try = vec![x0.clone(); t + 1];
        self.us_try = vec_u();
        self.dx = vec_x(t + 1);
        self.shape_model = problem.terminal_model().dam.state.model().clone();
        self.riccati = RiccatiWork::new(&self.shape_model, numax);
        self.ht = DMatrix::zeros(ndx, numax);
        self.kt = DMatrix::zeros(ndx, numax);
        self.tmp_ndx = DVector::zeros(ndx);
        self.xnext = x0;
        self.kr0 = None;
    }

    /// True when the buffers fit the problem (same robot model, horizon and per-knot control
    /// dimensions). Allocation-free: it runs at the start of every solve.
    fn shape_matches(&self) -> bool {
        let p = &self.problem;
        Arc::ptr_eq(&self.shape_model, p.terminal_model().dam.state.model())
            && self.xs.len() == p.horizon() + 1
            && self.xs[0].len() == p.nx()
            && self.us.len() == p.horizon()
            && self.us.iter().zip(p.running_models()).all(|(u, m)| u.len() == m.nu())
    }

    /// Crocoddyl's `resizeData`: reallocates the buffers when the problem's shape changed since
    /// they were made (a model of another control dimension put in by `update_model` or
    /// `circular_append`, or another problem swapped in). Returns whether it reallocated.
    pub fn resize_data(&mut self) -> bool {
        if self.shape_matches() {
            return false;
        }
        self.allocate();
        true
    }

    /// Exchanges the solver's problem with `other` (both are whole problems with their data; the
    /// swap moves pointers) and fits the buffers to the new one. With it several solvers solve
    /// one problem, as in Crocoddyl where solvers share a `ShootingProblem`: see
    /// [`Self::solve_on`].
    pub fn swap_problem(&mut self, other: &mut ShootingProblem) {
        std::mem::swap(&mut self.problem, other);
        self.resize_data();
    }

    /// A solver for a problem the caller keeps and lends to each call of [`Self::solve_on`]
    /// (Crocoddyl's shared `ShootingProblem`). Between calls the solver's own `problem` is a
    /// terminal-only stand-in; its buffers are those of `problem`.
    pub fn new_shared(problem: &ShootingProblem) -> Self {
        let mut s = Self::new(problem.terminal_only());
        s.allocate_for(problem);
        s
    }

    /// Solves `problem`, which the caller keeps: it is lent to this solver for the call (its
    /// `x0`, references and knot data are the ones used and updated) and given back even when
    /// the solve fails. The solver keeps its own iterate, gains and settings, so one problem can
    /// be solved by several solvers in turn, each seeing every change the caller made to it.
    pub fn solve_on(
        &mut self,
        problem: &mut ShootingProblem,
        init_xs: Option<&[DVector<f64>]>,
        init_us: Option<&[DVector<f64>]>,
        maxiter: usize,
        is_feasible: bool,
        init_reg: Option<f64>,
    ) -> Result<bool> {
        self.swap_problem(problem);
        let r = self.solve(init_xs, init_us, maxiter, is_feasible, init_reg);
        std::mem::swap(&mut self.problem, problem);
        r
    }

    /// Replaces the callbacks.
    pub fn set_callbacks(&mut self, callbacks: Vec<Box<dyn Callback>>) {
        self.callbacks = callbacks;
    }

    /// Horizon length.
    pub fn horizon(&self) -> usize {
        self.problem.horizon()
    }

    /// Sets the candidate iterate, checking sizes and finiteness.
    pub fn set_candidate(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>], is_feasible: bool) -> Result<()> {
        self.resize_data();
        let t = self.horizon();
        if xs.len() != t + 1 {
            return Err(MpcError::Dimension { what: "init_xs (number of states)".into(), expected: t + 1, got: xs.len() });
        }
        if us.len() != t {
            return Err(MpcError::Dimension { what: "init_us (number of controls)".into(), expected: t, got: us.len() });
        }
        let nx = self.problem.nx();
        for (i, x) in xs.iter().enumerate() {
            check_vec_with(|| format!("init_xs[{i}]"), x.as_slice(), nx)?;
        }
        for (i, u) in us.iter().enumerate() {
            check_vec_with(|| format!("init_us[{i}]"), u.as_slice(), self.us[i].len())?;
        }
        for (a, b) in self.xs.iter_mut().zip(xs) {
            a.copy_from(b);
        }
        for (a, b) in self.us.iter_mut().zip(us) {
            a.copy_from(b);
        }
        self.is_feasible = is_feasible;
        Ok(())
    }

    fn accept_try(&mut self, is_feasible: bool) {
        std::mem::swap(&mut self.xs, &mut self.xs_try);
        std::mem::swap(&mut self.us, &mut self.us_try);
        // keep xs_try a valid buffer of the same shapes (its content is overwritten by the next try)
        self.is_feasible = is_feasible;
    }

    /// Solves from the warm start (`None`: Crocoddyl's defaults, neutral states and zero
    /// controls). Returns whether it converged (feasible and `stop < th_stop`).
    pub fn solve(
        &mut self,
        init_xs: Option<&[DVector<f64>]>,
        init_us: Option<&[DVector<f64>]>,
        maxiter: usize,
        is_feasible: bool,
        init_reg: Option<f64>,
    ) -> Result<bool> {
        self.last_error = None;
        self.resize_data();
        let t = self.horizon();
        let x0 = self.problem.x0().clone();
        self.xs_try[0].copy_from(&x0);
        let default_xs;
        let xs = match init_xs {
            Some(x) => x,
            None => {
                let z = self.problem.terminal_model().dam.state.zero();
                default_xs = vec![z; t + 1];
                &default_xs
            }
        };
        let default_us;
        let us = match init_us {
            Some(u) => u,
            None => {
                default_us = self.us.iter().map(|u| DVector::zeros(u.len())).collect::<Vec<_>>();
                &default_us
            }
        };
        self.set_candidate(xs, us, is_feasible)?;
        if let Some(r) = init_reg {
            if !(r >= 0.0 && r.is_finite()) {
                return Err(MpcError::InvalidArgument(format!("init_reg must be finite and >= 0, got {r}")));
            }
        }
        self.preg = init_reg.unwrap_or(self.reg_min);
        self.was_feasible = false;
        let mut recalc = true;
        self.iter = 0;
        self.early_rejections = 0;
        self.kr0 = None;
        while self.iter < maxiter {
            loop {
                match self.compute_direction(recalc) {
                    Ok(()) => break,
                    Err(e) => {
                        recalc = false;
                        self.last_error = Some(e);
                        self.increase_regularization();
                        if self.preg == self.reg_max {
                            return Ok(false);
                        }
                    }
                }
            }
            if self.iter == 0 {
                if let Some(name) = self.sensitivity.take() {
                    let kr = self.sensitivity_pass(&name);
                    self.sensitivity = Some(name);
                    self.kr0 = Some(kr?);
                }
            }
            self.update_expected_improvement();
            recalc = false;
            for ai in 0..self.alphas.len() {
                self.steplength = self.alphas[ai];
                let reject_at = self.rejection_bound(self.steplength);
                match self.forward_pass_bounded(self.steplength, reject_at) {
                    // A trial stopped early fails the test below by construction; it goes
                    // through it anyway, so every field (d, dv_expected) is as after a full one.
                    Ok(full) => self.early_rejections += usize::from(!full),
                    Err(_) => continue,
                }
                self.dv_actual = self.cost - self.cost_try;
                self.expected_improvement();
                let a = self.steplength;
                self.dv_expected = a * (self.d[0] + 0.5 * a * self.d[1]);
                let accept = if self.dv_expected >= 0.0 {
                    self.d[0].abs() < self.th_grad || self.dv_actual > self.th_acceptstep * self.dv_expected
                } else {
                    self.d[0].abs() < self.th_grad || self.dv_actual > self.th_acceptnegstep * self.dv_expected
                };
                if accept {
                    self.was_feasible = self.is_feasible;
                    let feas = self.was_feasible || a == 1.0;
                    self.accept_try(feas);
                    self.cost = self.cost_try;
                    recalc = true;
                    break;
                }
            }
            if self.steplength > self.th_stepdec {
                self.decrease_regularization();
            }
            if self.steplength <= self.th_stepinc {
                self.increase_regularization();
                if self.preg == self.reg_max {
                    return Ok(false);
                }
            }
            self.stop = (self.d[0] + 0.5 * self.d[1]).abs();
            let mut cbs = std::mem::take(&mut self.callbacks);
            for cb in cbs.iter_mut() {
                cb.call(self);
            }
            self.callbacks = cbs;
            // As Crocoddyl: on convergence `iter` is the index of the last iteration; when
            // `maxiter` is exhausted it equals `maxiter`.
            if self.was_feasible && self.stop < self.th_stop {
                return Ok(true);
            }
            self.iter += 1;
        }
        Ok(false)
    }

    /// One FDDP iteration from a (shifted) warm start: the MPC mode.
    pub fn solve_one_iteration(&mut self, init_xs: &[DVector<f64>], init_us: &[DVector<f64>]) -> Result<bool> {
        self.solve(Some(init_xs), Some(init_us), 1, false, None)
    }

    fn increase_regularization(&mut self) {
        self.preg = (self.preg * self.reg_incfactor).min(self.reg_max);
    }

    fn decrease_regularization(&mut self) {
        self.preg = (self.preg / self.reg_decfactor).max(self.reg_min);
    }

    /// Derivatives (and gaps) at the current iterate, then the backward pass.
    pub fn compute_direction(&mut self, recalc: bool) -> Result<()> {
        if recalc && self.problem.pipelines() {
            return self.compute_direction_pipelined();
        }
        if recalc {
            self.calc_diff()?;
        }
        self.backward_pass()
    }

    /// problem.calc (first iteration), problem.calcDiff and the gaps.
    pub fn calc_diff(&mut self) -> Result<f64> {
        // At the first iteration Crocoddyl runs problem.calc then problem.calcDiff; both run
        // here in one sweep over the knots (same per-knot arithmetic, one parallel region).
        self.cost =
            if self.iter == 0 { self.problem.calc_and_diff_unchecked(&self.xs, &self.us)? } else { self.problem.calc_diff_unchecked(&self.xs, &self.us)? };
        self.ffeas = self.compute_dynamic_feasibility();
        Ok(self.cost)
    }

    fn compute_dynamic_feasibility(&mut self) -> f64 {
        let t = self.horizon();
        let x0 = self.problem.x0().clone();
        let state = &self.problem.terminal_model().dam.state;
        state.diff(self.xs[0].as_slice(), x0.as_slice(), self.fs[0].as_mut_slice());
        for k in 0..t {
            let xn = &self.problem.running_datas[k].xnext;
            self.problem.running_models()[k].dam.state.diff(self.xs[k + 1].as_slice(), xn.as_slice(), self.fs[k + 1].as_mut_slice());
        }
        self.fs.iter().map(inf_norm).fold(0.0, f64::max)
    }

    /// The Riccati backward pass (Crocoddyl's `SolverDDP::backwardPass`).
    pub fn backward_pass(&mut self) -> Result<()> {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::linalg::has_fma() {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                return unsafe { self.backward_pass_avx() };
            }
        }
        self.backward_pass_body()
    }

    /// [`Self::backward_pass_body`] compiled for AVX2 + FMA (its inlined loops get the wider
    /// registers; the same path for every thread count).
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn backward_pass_avx(&mut self) -> Result<()> {
        self.backward_pass_body()
    }

    #[inline(always)]
    fn backward_pass_body(&mut self) -> Result<()> {
        let (mut b, problem, ..) = self.riccati_parts();
        let t = problem.horizon();
        b.terminal(&problem.terminal_data);
        for k in (0..t).rev() {
            b.knot(k, &problem.running_datas[k], problem.running_models()[k].dt)?;
        }
        Ok(())
    }

    /// The backward pass's buffers, apart from the problem, the iterate and the `xnext` buffer.
    #[allow(clippy::type_complexity)]
    fn riccati_parts(&mut self) -> (Riccati<'_>, &mut ShootingProblem, &[DVector<f64>], &[DVector<f64>], &DVector<f64>) {
        (
            Riccati {
                vx: &mut self.vx,
                vxx: &mut self.vxx,
                qx: &mut self.qx,
                qxx: &mut self.qxx,
                qu: &mut self.qu,
                qxu: &mut self.qxu,
                quu: &mut self.quu,
                quu_llt: &mut self.quu_llt,
                k: &mut self.k,
                kk: &mut self.kk,
                quuk: &mut self.quuk,
                fs: &mut self.fs,
                riccati: &mut self.riccati,
                ht: &mut self.ht,
                kt: &mut self.kt,
                preg: self.preg,
                is_feasible: self.is_feasible,
            },
            &mut self.problem,
            &self.xs,
            &self.us,
            &self.xnext,
        )
    }

    /// [`Self::calc_diff`] and [`Self::backward_pass`] overlapped (when the problem has a
    /// thread pool): the pool's threads compute the knots' derivatives from the last knot down
    /// while this thread runs the Riccati step of each knot as soon as it and the knot before
    /// it (whose next state closes the gap) are done. Same arithmetic, same results.
    fn compute_direction_pipelined(&mut self) -> Result<()> {
        #[cfg(target_arch = "x86_64")]
        let fma = crate::linalg::has_fma();
        #[cfg(not(target_arch = "x86_64"))]
        let fma = false;
        let with_calc = self.iter == 0;
        self.xnext.copy_from(self.problem.x0());
        let terminal = self.problem.terminal_model().clone();
        let (mut b, problem, xs, us, x0) = self.riccati_parts();
        let mut failed: Option<MpcError> = None;
        let (cost, _) = problem.calc_diff_descending(xs, us, with_calc, |p: KnotPair<'_>| {
            // the gap this knot's value function sees: fs[j] = xs[j] (-) f(x_{j-1}, u_{j-1}),
            // fs[0] = xs[0] (-) x0 (every gap is formed, also after a failed step)
            match p.prev {
                Some((m, d)) => m.dam.state.diff(xs[p.j].as_slice(), d.xnext.as_slice(), b.fs[p.j].as_mut_slice()),
                None => terminal.dam.state.diff(xs[0].as_slice(), x0.as_slice(), b.fs[0].as_mut_slice()),
            }
            if failed.is_none() {
                let r = match p.model {
                    None => {
                        b.terminal(p.data);
                        Ok(())
                    }
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: the CPU supports AVX2 and FMA.
                    Some(m) if fma => unsafe { b.knot_avx(p.j, p.data, m.dt) },
                    Some(m) => b.knot(p.j, p.data, m.dt),
                };
                failed = r.err();
            }
            Ok(())
        })?;
        let _ = fma;
        self.cost = cost;
        self.ffeas = self.fs.iter().map(inf_norm).fold(0.0, f64::max);
        failed.map_or(Ok(()), Err)
    }

    fn update_expected_improvement(&mut self) {
        let t = self.horizon();
        self.dg = 0.0;
        self.dq = 0.0;
        if !self.is_feasible {
            self.dg -= self.vx[t].dot(&self.fs[t]);
            self.tmp_ndx.gemv(1.0, &self.vxx[t], &self.fs[t], 0.0);
            self.dq += self.fs[t].dot(&self.tmp_ndx);
        }
        for k in 0..t {
            if !self.qu[k].is_empty() {
                self.dg += self.qu[k].dot(&self.k[k]);
                self.dq -= self.k[k].dot(&self.quuk[k]);
            }
            if !self.is_feasible {
                self.dg -= self.vx[k].dot(&self.fs[k]);
                self.tmp_ndx.gemv(1.0, &self.vxx[k], &self.fs[k], 0.0);
                self.dq += self.fs[k].dot(&self.tmp_ndx);
            }
        }
    }

    fn expected_improvement(&mut self) {
        self.dv = 0.0;
        let t = self.horizon();
        if !self.is_feasible {
            let state = &self.problem.terminal_model().dam.state;
            state.diff(self.xs_try[t].as_slice(), self.xs[t].as_slice(), self.dx[t].as_mut_slice());
            self.tmp_ndx.gemv(1.0, &self.vxx[t], &self.dx[t], 0.0);
            self.dv -= self.fs[t].dot(&self.tmp_ndx);
            for k in 0..t {
                let state = &self.problem.running_models()[k].dam.state;
                state.diff(self.xs_try[k].as_slice(), self.xs[k].as_slice(), self.dx[k].as_mut_slice());
                self.tmp_ndx.gemv(1.0, &self.vxx[k], &self.dx[k], 0.0);
                self.dv -= self.fs[k].dot(&self.tmp_ndx);
            }
        }
        self.d[0] = self.dg + self.dv;
        self.d[1] = self.dq - 2.0 * self.dv;
    }

    /// For a feasible iterate the acceptance test is known before the rollout: the step is
    /// rejected when `cost - cost_try <= bound` (the same floating-point test as the line
    /// search's, negated). `None` when the test needs the whole rollout (gaps) or accepts any
    /// step (vanishing gradient).
    fn rejection_bound(&self, a: f64) -> Option<f64> {
        if !self.early_rejection || !self.is_feasible || self.dg.abs() < self.th_grad {
            return None;
        }
        // d = (dg + dv, dq - 2 dv) with dv = 0 for a feasible iterate (expected_improvement)
        let dv_expected = a * (self.dg + 0.5 * a * self.dq);
        Some(if dv_expected >= 0.0 { self.th_acceptstep * dv_expected } else { self.th_acceptnegstep * dv_expected })
    }

    /// The nonlinear rollout with gap contraction for a step length (Crocoddyl's
    /// `SolverFDDP::forwardPass`); fills the trial iterate and its cost.
    pub fn forward_pass(&mut self, steplength: f64) -> Result<()> {
        self.forward_pass_bounded(steplength, None).map(|_| ())
    }

    /// [`Self::forward_pass`] that stops as soon as the partial cost proves the step rejected
    /// (`cost - partial <= reject_at` while every remaining term is non-negative: a sum of
    /// non-negative floats never decreases, so the full rollout would fail the same test).
    /// Returns false when it stopped early (`cost_try` then holds the partial sum).
    fn forward_pass_bounded(&mut self, steplength: f64, mut reject_at: Option<f64>) -> Result<bool> {
        if !(0.0..=1.0).contains(&steplength) {
            return Err(MpcError::InvalidArgument(format!("step length must be in [0, 1], got {steplength}")));
        }
        self.cost_try = 0.0;
        self.xnext.copy_from(self.problem.x0());
        let t = self.horizon();
        let full = self.is_feasible || steplength == 1.0;
        let problem = &mut self.problem;
        for k in 0..t {
            let m = &problem.running[k];
            let state = &m.dam.state;
            if full {
                self.xs_try[k].copy_from(&self.xnext);
            } else {
                self.tmp_ndx.copy_from(&self.fs[k]);
                self.tmp_ndx *= steplength - 1.0;
                state.integrate(self.xnext.as_slice(), self.tmp_ndx.as_slice(), self.xs_try[k].as_mut_slice());
            }
            state.diff(self.xs[k].as_slice(), self.xs_try[k].as_slice(), self.dx[k].as_mut_slice());
            let nu = self.us[k].len();
            if nu > 0 {
                self.us_try[k].copy_from(&self.us[k]);
                self.us_try[k].axpy(-steplength, &self.k[k], 1.0);
                self.us_try[k].gemv(-1.0, &self.kk[k], &self.dx[k], 1.0);
            }
            let d = &mut problem.running_datas[k];
            m.calc(d, self.xs_try[k].as_slice(), self.us_try[k].as_slice())?;
            self.xnext.copy_from(&d.xnext);
            self.cost_try += d.cost;
            if !self.cost_try.is_finite() || !self.xnext.iter().all(|x| x.is_finite()) {
                return Err(MpcError::Diverged("forward pass: NaN".into()));
            }
            if let Some(b) = reject_at {
                if self.cost - self.cost_try <= b {
                    // the remaining knots (and the terminal one) can only add non-negative costs
                    let tail_ok = {
                        let models = problem.running_models();
                        models[k + 1..].iter().all(|m| m.dam.costs.is_nonnegative()) && problem.terminal_model().dam.costs.is_nonnegative()
                    };
                    if tail_ok {
                        return Ok(false);
                    }
                    reject_at = None;
                }
            }
        }
        let m = &problem.terminal;
        if full {
            self.xs_try[t].copy_from(&self.xnext);
        } else {
            self.tmp_ndx.copy_from(&self.fs[t]);
            self.tmp_ndx *= steplength - 1.0;
            m.dam.state.integrate(self.xnext.as_slice(), self.tmp_ndx.as_slice(), self.xs_try[t].as_mut_slice());
        }
        m.calc_terminal(&mut problem.terminal_data, self.xs_try[t].as_slice())?;
        self.cost_try += problem.terminal_data.cost;
        if !self.cost_try.is_finite() {
            return Err(MpcError::Diverged("forward pass: NaN in the terminal cost".into()));
        }
        Ok(true)
    }

    /// Riccati gain `du_0/dx_0 = -K_0` (in the tangent space of x_0).
    pub fn riccati_gain(&self) -> DMatrix<f64> {
        -self.kk.first().cloned().unwrap_or_else(|| DMatrix::zeros(0, 0))
    }
}
