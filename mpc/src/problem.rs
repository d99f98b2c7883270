//! Shooting problems: an initial state, running models and a terminal model, with their data,
//! evaluated knot by knot in parallel (an OpenMP-like fork-join pool, [`crate::pool`]) with
//! results that do not depend on the number of threads.

use crate::error::{check_vec, check_vec_with, MpcError, Result};
use crate::integrator::{ActionData, IntegratedActionModelEuler};
use crate::pool::KnotPool;
use nalgebra::DVector;
use std::sync::{Arc, Mutex};

/// The data of a running knot. The backward pass reads the dense `Fx`, `Fu` only up to
/// `DENSE_Q_MAX_NDX` (above, the structured Riccati step uses the continuous derivatives and the
/// integrator blocks), so larger models skip forming them in calcDiff.
fn knot_data(m: &IntegratedActionModelEuler) -> ActionData {
    let mut d = m.create_data();
    d.dense_jacobians = m.ndx() <= crate::fddp::DENSE_Q_MAX_NDX;
    d
}

/// A discrete optimal control problem.
pub struct ShootingProblem {
    x0: DVector<f64>,
    pub(crate) running: Vec<Arc<IntegratedActionModelEuler>>,
    pub(crate) terminal: Arc<IntegratedActionModelEuler>,
    /// Data of the running knots.
    pub running_datas: Vec<ActionData>,
    /// Data of the terminal knot.
    pub terminal_data: ActionData,
    nthreads: usize,
    pool: Option<KnotPool>,
}

/// The knot data of a region, shared with the pool's threads (each takes a disjoint range).
#[derive(Clone, Copy)]
struct KnotSlice(*mut ActionData);

// SAFETY: only used by `for_each_knot`, whose threads touch disjoint ranges.
unsafe impl Sync for KnotSlice {}
unsafe impl Send for KnotSlice {}

impl KnotSlice {
    /// Pointer to knot `t`. A method (not the field) so closures capture the whole `Sync` value.
    fn at(self, t: usize) -> *mut ActionData {
        // SAFETY: `t <= len` of the slice the pointer came from.
        unsafe { self.0.add(t) }
    }
}

impl std::fmt::Debug for ShootingProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShootingProblem").field("T", &self.running.len()).field("nthreads", &self.nthreads).finish()
    }
}

impl ShootingProblem {
    /// A problem from `x0`, the running models and the terminal model.
    pub fn new(x0: &[f64], running: Vec<Arc<IntegratedActionModelEuler>>, terminal: Arc<IntegratedActionModelEuler>) -> Result<Self> {
        let nx = terminal.nx();
        check_vec("x0", x0, nx)?;
        for (t, m) in running.iter().enumerate() {
            if m.nx() != nx {
                return Err(MpcError::Dimension { what: format!("state of running model {t}"), expected: nx, got: m.nx() });
            }
        }
        let running_datas = running.iter().map(|m| knot_data(m)).collect();
        let terminal_data = terminal.create_data();
        Ok(Self { x0: DVector::from_column_slice(x0), running, terminal, running_datas, terminal_data, nthreads: 1, pool: None })
    }

    /// A problem of horizon 0 on this one's terminal model and `x0` (a solver's stand-in while
    /// the problem it solves is lent to it; allocates one terminal data).
    pub fn terminal_only(&self) -> Self {
        Self {
            x0: self.x0.clone(),
            running: Vec::new(),
            terminal: self.terminal.clone(),
            running_datas: Vec::new(),
            terminal_data: self.terminal.create_data(),
            nthreads: 1,
            pool: None,
        }
    }

    /// Horizon length (number of running knots).
    pub fn horizon(&self) -> usize {
        self.running.len()
    }

    /// Initial state.
    pub fn x0(&self) -> &DVector<f64> {
        &self.x0
    }

    /// Replaces the initial state.
    pub fn set_x0(&mut self, x0: &[f64]) -> Result<()> {
        check_vec("x0", x0, self.x0.len())?;
        self.x0.copy_from_slice(x0);
        Ok(())
    }

    /// State dimension.
    pub fn nx(&self) -> usize {
        self.terminal.nx()
    }

    /// Tangent dimension.
    pub fn ndx(&self) -> usize {
        self.terminal.ndx()
    }

    /// Running models.
    pub fn running_models(&self) -> &[Arc<IntegratedActionModelEuler>] {
        &self.running
    }

    /// Terminal model.
    pub fn terminal_model(&self) -> &Arc<IntegratedActionModelEuler> {
        &self.terminal
    }

    /// The data of running knot `t` (after a calc: its cost, next state, contact forces).
    pub fn running_data(&self, t: usize) -> Option<&ActionData> {
        self.running_datas.get(t)
    }

    /// Number of threads for calc/calcDiff (1 = sequential).
    pub fn nthreads(&self) -> usize {
        self.nthreads
    }

    /// Sets the number of threads for calc/calcDiff.
    pub fn set_nthreads(&mut self, n: usize) -> Result<()> {
        if n == 0 {
            return Err(MpcError::InvalidArgument("nthreads must be at least 1".into()));
        }
        if n != self.nthreads {
            self.pool = if n == 1 { None } else { Some(KnotPool::new(n).map_err(|e| MpcError::InvalidArgument(format!("thread pool: {e}")))?) };
            self.nthreads = n;
        }
        Ok(())
    }

    /// Replaces the running model of knot `t` (its data are rebuilt).
    pub fn update_model(&mut self, t: usize, model: Arc<IntegratedActionModelEuler>) -> Result<()> {
        if t >= self.running.len() {
            return Err(MpcError::InvalidArgument(format!("knot {t} out of range (T = {})", self.running.len())));
        }
        if model.nx() != self.nx() {
            return Err(MpcError::Dimension { what: "state of the new model".into(), expected: self.nx(), got: model.nx() });
        }
        self.running_datas[t] = knot_data(&model);
        self.running[t] = model;
        Ok(())
    }

    /// Receding horizon: drops the first running knot and appends `model` at the end (data are
    /// recycled, Crocoddyl's `circularAppend`).
    pub fn circular_append(&mut self, model: Arc<IntegratedActionModelEuler>) -> Result<()> {
        if model.nx() != self.nx() {
            return Err(MpcError::Dimension { what: "state of the new model".into(), expected: self.nx(), got: model.nx() });
        }
        if self.running.is_empty() {
            return Err(MpcError::InvalidArgument("the problem has no running knot".into()));
        }
        let same = Arc::ptr_eq(&self.running[0], &model);
        self.running.remove(0);
        let d = self.running_datas.remove(0);
        self.running_datas.push(if same { d } else { knot_data(&model) });
        self.running.push(model);
        Ok(())
    }

    /// Replaces the terminal model.
    pub fn set_terminal_model(&mut self, model: Arc<IntegratedActionModelEuler>) -> Result<()> {
        if model.nx() != self.nx() {
            return Err(MpcError::Dimension { what: "state of the new model".into(), expected: self.nx(), got: model.nx() });
        }
        self.terminal_data = model.create_data();
        self.terminal = model;
        Ok(())
    }

    fn check_trajectory(&self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<()> {
        let t = self.running.len();
        if xs.len() != t + 1 {
            return Err(MpcError::Dimension { what: "xs (number of states)".into(), expected: t + 1, got: xs.len() });
        }
        if us.len() != t {
            return Err(MpcError::Dimension { what: "us (number of controls)".into(), expected: t, got: us.len() });
        }
        for (k, x) in xs.iter().enumerate() {
            check_vec_with(|| format!("xs[{k}]"), x.as_slice(), self.nx())?;
        }
        for (k, (u, m)) in us.iter().zip(&self.running).enumerate() {
            check_vec_with(|| format!("us[{k}]"), u.as_slice(), m.nu())?;
        }
        Ok(())
    }

    fn for_each_knot(&mut self, f: impl Fn(&IntegratedActionModelEuler, &mut ActionData, usize) -> Result<()> + Sync) -> Result<()> {
        let running = &self.running;
        let datas = &mut self.running_datas;
        let pool = match &self.pool {
            Some(p) if datas.len() > 1 => p,
            _ => return running.iter().zip(datas.iter_mut()).enumerate().try_for_each(|(t, (m, d))| f(m, d, t)),
        };
        // One contiguous chunk of knots per thread (OpenMP's static schedule in Crocoddyl): each
        // thread's knot data stay in its cache, and the first error by knot order is reported.
        let nthreads = pool.threads();
        let chunk = datas.len().div_ceil(nthreads);
        let n = datas.len();
        let base = KnotSlice(datas.as_mut_ptr());
        let first_err: Mutex<Option<(usize, MpcError)>> = Mutex::new(None);
        pool.run(&|k| {
            let (lo, hi) = ((k * chunk).min(n), ((k + 1) * chunk).min(n));
            // SAFETY: the ranges [lo, hi) of the threads are disjoint and inside `datas`, which
            // is borrowed mutably for the whole region (`run` returns when every thread is done).
            let ds = unsafe { std::slice::from_raw_parts_mut(base.at(lo), hi - lo) };
            for (j, d) in ds.iter_mut().enumerate() {
                let t = lo + j;
                if let Err(e) = f(&running[t], d, t) {
                    if let Ok(mut g) = first_err.lock() {
                        if g.as_ref().is_none_or(|(t0, _)| t < *t0) {
                            *g = Some((t, e));
                        }
                    }
                    return;
                }
            }
        });
        match first_err.into_inner() {
            Ok(Some((_, e))) => Err(e),
            _ => Ok(()),
        }
    }

    /// Rolls every knot's dynamics and cost at `(xs, us)`; returns the total cost.
    pub fn calc(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        self.check_trajectory(xs, us)?;
        self.calc_unchecked(xs, us)
    }

    pub(crate) fn calc_unchecked(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        self.for_each_knot(|m, d, t| m.calc(d, xs[t].as_slice(), us[t].as_slice()))?;
        let t = self.running.len();
        self.terminal.calc_terminal(&mut self.terminal_data, xs[t].as_slice())?;
        Ok(self.total_cost())
    }

    /// Derivatives at every knot (after [`Self::calc`] at the same point); returns the total cost.
    pub fn calc_diff(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        self.check_trajectory(xs, us)?;
        self.calc_diff_unchecked(xs, us)
    }

    pub(crate) fn calc_diff_unchecked(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        self.for_each_knot(|m, d, t| m.calc_diff(d, xs[t].as_slice(), us[t].as_slice()))?;
        let t = self.running.len();
        self.terminal.calc_diff_terminal(&mut self.terminal_data, xs[t].as_slice())?;
        Ok(self.total_cost())
    }

    /// [`Self::calc`] then [`Self::calc_diff`] at the same point, knot by knot in one parallel
    /// sweep (one dynamics pass per knot: the same results as the two calls to rounding,
    /// whatever the thread count); returns the total cost.
    pub fn calc_and_diff(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        self.check_trajectory(xs, us)?;
        self.calc_and_diff_unchecked(xs, us)
    }

    pub(crate) fn calc_and_diff_unchecked(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        self.for_each_knot(|m, d, t| m.calc_and_diff(d, xs[t].as_slice(), us[t].as_slice()))?;
        let t = self.running.len();
        self.terminal.calc_terminal(&mut self.terminal_data, xs[t].as_slice())?;
        self.terminal.calc_diff_terminal(&mut self.terminal_data, xs[t].as_slice())?;
        Ok(self.total_cost())
    }

    /// Sum of the knot costs of the last calc, in knot order (thread-count independent).
    pub fn total_cost(&self) -> f64 {
        self.running_datas.iter().map(|d| d.cost).sum::<f64>() + self.terminal_data.cost
    }

    /// The quasi-static control of every running knot at the state `xs[t]` (Crocoddyl's
    /// `ShootingProblem::quasiStatic`): with each knot's own contact set, so that a static warm
    /// start of a locomotion problem has small gaps in single support too.
    pub fn quasi_static(&mut self, xs: &[DVector<f64>]) -> Result<Vec<DVector<f64>>> {
        if xs.len() != self.running.len() {
            return Err(MpcError::Dimension { what: "xs (number of states)".into(), expected: self.running.len(), got: xs.len() });
        }
        let nx = self.terminal.nx();
        let mut us = Vec::with_capacity(xs.len());
        for (t, (m, d)) in self.running.iter().zip(self.running_datas.iter_mut()).enumerate() {
            check_vec_with(|| format!("xs[{t}]"), xs[t].as_slice(), nx)?;
            us.push(m.quasi_static(d, xs[t].as_slice(), 100, 1e-9)?);
        }
        Ok(us)
    }

    /// Rolls the dynamics out from `x0` with the controls `us`; returns the states.
    pub fn rollout(&mut self, us: &[DVector<f64>]) -> Result<Vec<DVector<f64>>> {
        if us.len() != self.running.len() {
            return Err(MpcError::Dimension { what: "us (number of controls)".into(), expected: self.running.len(), got: us.len() });
        }
        let mut xs = vec![self.x0.clone()];
        for t in 0..self.running.len() {
            check_vec_with(|| format!("us[{t}]"), us[t].as_slice(), self.running[t].nu())?;
            let x = xs[t].clone();
            self.running[t].calc(&mut self.running_datas[t], x.as_slice(), us[t].as_slice())?;
            xs.push(self.running_datas[t].xnext.clone());
        }
        Ok(xs)
    }
}
