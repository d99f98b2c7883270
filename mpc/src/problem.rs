//! Shooting problems: an initial state, running models and a terminal model, with their data,
//! evaluated knot by knot in parallel (an OpenMP-like fork-join pool, [`crate::pool`]) with
//! results that do not depend on the number of threads.

use crate::error::{check_vec, check_vec_with, MpcError, Result};
use crate::integrator::{ActionData, IntegratedActionModelEuler};
use crate::pool::KnotPool;
use nalgebra::DVector;
use std::sync::atomic::{AtomicIsize, AtomicU8, Ordering};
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
    /// Per-knot progress of [`Self::calc_diff_descending`] (`PENDING`, `DONE`, `FAILED`).
    knot_flags: Vec<AtomicU8>,
}

const PENDING: u8 = 0;
const DONE: u8 = 1;
const FAILED: u8 = 2;

/// What [`ShootingProblem::calc_diff_descending`] hands to its consumer for knot `j`: the knot's
/// model (`None` for the terminal knot `j = T`) and data, and knot `j - 1`'s model and data.
pub(crate) struct KnotPair<'a> {
    pub(crate) j: usize,
    pub(crate) model: Option<&'a IntegratedActionModelEuler>,
    pub(crate) data: &'a ActionData,
    pub(crate) prev: Option<(&'a IntegratedActionModelEuler, &'a ActionData)>,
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
        Ok(Self { x0: DVector::from_column_slice(x0), running, terminal, running_datas, terminal_data, nthreads: 1, pool: None, knot_flags: Vec::new() })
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
            knot_flags: Vec::new(),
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

    /// Whether [`Self::calc_diff_descending`] has threads to overlap with its consumer (and
    /// `MEMMO_PIPELINE` is not `0`, which keeps the two phases apart, for comparisons).
    pub(crate) fn pipelines(&self) -> bool {
        static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *ON.get_or_init(|| std::env::var("MEMMO_PIPELINE").map_or(true, |v| v.trim() != "0"))
            && self.pool.as_ref().is_some_and(|p| p.threads() > 1)
            && self.running.len() > 1
    }

    /// [`Self::calc_diff`] (after [`Self::calc`] at each knot when `with_calc`, as
    /// [`Self::calc_and_diff`]) with every running knot claimed by the pool's threads in
    /// descending order, while the calling thread hands knot `j = T, T - 1, .., 0` to `consume`
    /// as soon as knots `j` and `j - 1` are done (the backward pass overlapped with the
    /// derivatives; the calling thread computes knots itself while it waits). The per-knot
    /// arithmetic is [`Self::calc_diff`]'s, so the results do not depend on the thread count.
    ///
    /// Returns the total cost, or the first failing knot's error by knot order (then the
    /// terminal's); `consume`'s first error ends its calls (every knot is still computed) and is
    /// returned inside.
    pub(crate) fn calc_diff_descending<F>(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>], with_calc: bool, consume: F) -> Result<(f64, Result<()>)>
    where
        F: FnMut(KnotPair<'_>) -> Result<()> + Send,
    {
        let n = self.running.len();
        let Some(pool) = self.pool.as_ref().filter(|_| n > 1) else {
            return Err(MpcError::InvalidArgument("calc_diff_descending needs a thread pool and two knots".into()));
        };
        if self.knot_flags.len() != n {
            self.knot_flags = (0..n).map(|_| AtomicU8::new(PENDING)).collect();
        }
        self.knot_flags.iter().for_each(|f| f.store(PENDING, Ordering::Relaxed));
        // The terminal knot first, on this thread: the workers never touch it.
        let terminal = if with_calc { self.terminal.calc_terminal(&mut self.terminal_data, xs[n].as_slice()) } else { Ok(()) }
            .and_then(|_| self.terminal.calc_diff_terminal(&mut self.terminal_data, xs[n].as_slice()));
        let running = &self.running;
        let flags = &self.knot_flags[..];
        let base = KnotSlice(self.running_datas.as_mut_ptr());
        let term = KnotSlice(&mut self.terminal_data);
        let next = AtomicIsize::new(n as isize - 1);
        let first_err: Mutex<Option<(usize, MpcError)>> = Mutex::new(None);
        let panicked: Mutex<Option<Box<dyn std::any::Any + Send>>> = Mutex::new(None);
        let inner: Mutex<Result<()>> = Mutex::new(Ok(()));
        let consume = Mutex::new(consume);
        let terminal_ok = terminal.is_ok();
        // Claims the next knot down and computes it; false when none is left.
        let claim = || -> bool {
            let t = next.fetch_sub(1, Ordering::AcqRel);
            if t < 0 {
                return false;
            }
            let t = t as usize;
            // SAFETY: each knot is claimed once, and nothing else refers to its data before its
            // flag is set (the consumer waits for the flag).
            let d = unsafe { &mut *base.at(t) };
            let (x, u) = (xs[t].as_slice(), us[t].as_slice());
            // A panic must still mark the knot, or the consumer would wait for it forever; it is
            // resumed on the caller once the region is over.
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                if with_calc {
                    running[t].calc_and_diff(d, x, u)
                } else {
                    running[t].calc_diff(d, x, u)
                }
            }));
            let r = r.unwrap_or_else(|payload| {
                if let Ok(mut g) = panicked.lock() {
                    g.get_or_insert(payload);
                }
                Err(MpcError::Diverged(format!("knot {t} panicked")))
            });
            let state = match r {
                Ok(()) => DONE,
                Err(e) => {
                    if let Ok(mut g) = first_err.lock() {
                        if g.as_ref().is_none_or(|(t0, _)| t < *t0) {
                            *g = Some((t, e));
                        }
                    }
                    FAILED
                }
            };
            flags[t].store(state, Ordering::Release);
            true
        };
        pool.run(&|k| {
            if k > 0 {
                while claim() {}
                return;
            }
            let wait = |t: usize| loop {
                let s = flags[t].load(Ordering::Acquire);
                if s != PENDING {
                    return s;
                }
                if !claim() {
                    std::hint::spin_loop();
                }
            };
            let mut consume = consume.lock().unwrap_or_else(|p| p.into_inner());
            if terminal_ok {
                for j in (0..=n).rev() {
                    let sj = if j < n { wait(j) } else { DONE };
                    let sp = if j > 0 { wait(j - 1) } else { DONE };
                    if sj == FAILED || sp == FAILED {
                        break;
                    }
                    // SAFETY: knots j and j - 1 are done: no thread writes their data any more
                    // in this region (the terminal data is this thread's alone).
                    let pair = unsafe {
                        KnotPair {
                            j,
                            model: (j < n).then(|| &*running[j]),
                            data: if j < n { &*base.at(j) } else { &*term.at(0) },
                            prev: (j > 0).then(|| (&*running[j - 1], &*base.at(j - 1))),
                        }
                    };
                    if let Err(e) = (*consume)(pair) {
                        *inner.lock().unwrap_or_else(|p| p.into_inner()) = Err(e);
                        break;
                    }
                }
            }
            while claim() {}
        });
        if let Some(payload) = panicked.into_inner().unwrap_or_else(|p| p.into_inner()) {
            std::panic::resume_unwind(payload);
        }
        if let Ok(Some((_, e))) = first_err.into_inner() {
            return Err(e);
        }
        terminal?;
        Ok((self.total_cost(), inner.into_inner().unwrap_or_else(|p| p.into_inner())))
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
