//! The OMPL driver: OMPL 2.0.1's Python bindings called from Rust inside the running Python
//! interpreter (a `Python<'py>` token, never an interpreter of our own), with every callback
//! OMPL makes implemented in Rust:
//!
//! * state validity: a `#[pyclass]` with `__call__`, handed to `setStateValidityChecker`
//!   (C++ -> pyo3 directly, no Python frame);
//! * the sole constraint (wb22): a thin Python `ob.Constraint` subclass whose `function`,
//!   `jacobian`, `project`, `isSatisfied` and `distance` forward to a `#[pyclass]`. Overriding
//!   `project` turns OMPL's Newton loop (one C++ -> Python call per f and per J) into one call.
//!
//! Determinism: OMPL seeds every new `RNG` from one process-wide generator that can be seeded
//! only once (`ou.RNG.setSeed`, before the first draw). [`OmplRng`] gives every task a fixed
//! slot of that generator's sequence: before task `i` it draws dummy RNGs up to position
//! `SLOT * i`, so a task's OMPL streams depend on the run seed and the task id only, whatever
//! the worker, the order or a resume (positions are tracked exactly with a table of the
//! sequence computed once by a forked child). Each plan made for a task (the first, and one more
//! after a refused dense re-check) starts at its own part of the slot, `ATTEMPT_SLOT` seeds.

use crate::error::{PlannerError, Result};
use crate::problem::{Kind, PlanStatus, Problem, Simplify, Workspace};
use crate::seeds::{ompl_seed, task_seed};
use numpy::{PyReadonlyArray1, PyReadwriteArray1, PyReadwriteArray2};
use pyo3::prelude::*;
use pyo3::types::PyList;
use rand::SeedableRng;
use std::sync::Arc;
use std::time::Instant;

/// Number of OMPL RNG seeds reserved per task: one part of [`ATTEMPT_SLOT`] seeds per plan
/// made for it (the first, and each one again after a refused dense re-check).
pub const SLOT: u64 = ATTEMPT_SLOT * MAX_ATTEMPTS;
/// Seeds reserved per plan of a task.
pub const ATTEMPT_SLOT: u64 = 16;
/// Most plans made for one task (`ProblemOptions::dense_retries` + 1 at most).
pub const MAX_ATTEMPTS: u64 = 2;

const GLUE: &std::ffi::CStr = c"
from ompl import base as ob

class RustConstraint(ob.Constraint):
    '''ob.Constraint whose every method is a Rust call (memmo-planner).'''
    def __init__(self, core, n, k, tol):
        ob.Constraint.__init__(self, n, k, tol)
        self._core = core
        self._f, self._j, self._p, self._s, self._d = core.function, core.jacobian, core.project, core.is_satisfied, core.distance
    def function(self, x, out):
        self._f(x, out)
    def jacobian(self, x, out):
        self._j(x, out)
    def project(self, x):
        return self._p(x)
    def isSatisfied(self, x):
        return self._s(x)
    def distance(self, x):
        return self._d(x)

def table(seed, n):
    '''Seeds of the first n OMPL RNGs after setSeed(seed), computed in a forked child so that
    this process's generator stays untouched.'''
    import os
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.close(r)
            from ompl import util as ou
            ou.setLogLevel(ou.LOG_NONE)
            ou.RNG.setSeed(seed)
            data = ','.join(str(ou.RNG().getLocalSeed()) for _ in range(n)).encode()
            with os.fdopen(w, 'wb') as f:
                f.write(data)
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r, 'rb') as f:
        data = f.read()
    os.waitpid(pid, 0)
    return [int(v) for v in data.split(b',')] if data else []
";

fn perr(e: PyErr) -> PlannerError {
    PlannerError::Ompl(e.to_string())
}

trait Py2<T> {
    fn ompl(self) -> Result<T>;
}
impl<T> Py2<T> for PyResult<T> {
    fn ompl(self) -> Result<T> {
        self.map_err(perr)
    }
}

/// Reads the values of an OMPL state (RealVector or constrained).
fn read_state(state: &Bound<'_, PyAny>, out: &mut [f64]) -> PyResult<()> {
    for (i, o) in out.iter_mut().enumerate() {
        *o = state.get_item(i)?.extract::<f64>()?;
    }
    Ok(())
}

/// World capsules as an (n, 7) numpy array `[a, b, radius]`.
pub fn capsules_array<'py>(py: Python<'py>, cd: &crate::collision::CollisionData) -> Bound<'py, numpy::PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = cd.world.iter().map(|c| vec![c.a.x, c.a.y, c.a.z, c.b.x, c.b.y, c.b.z, c.radius]).collect();
    numpy::PyArray2::from_vec2(py, &rows).unwrap_or_else(|_| numpy::PyArray2::zeros(py, [0, 7], false))
}

/// Runs an external collision backend (see `memmo.collision_backends`) on the world capsules;
/// a failing backend counts as a collision.
pub fn backend_collides(py: Python<'_>, backend: &Py<PyAny>, cd: &crate::collision::CollisionData) -> bool {
    backend.bind(py).call1((capsules_array(py, cd),)).and_then(|r| r.extract::<bool>()).unwrap_or(true)
}

/// The state validity callback.
#[pyclass(module = "memmo", unsendable)]
pub struct ValidityChecker {
    problem: Arc<Problem>,
    ws: Workspace,
    buf: Vec<f64>,
    backend: Option<Py<PyAny>>,
    /// Number of calls.
    #[pyo3(get)]
    pub calls: u64,
}

#[pymethods]
impl ValidityChecker {
    fn __call__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<bool> {
        self.calls += 1;
        read_state(state, &mut self.buf)?;
        match &self.backend {
            None => Ok(self.problem.is_valid(&mut self.ws, &self.buf)),
            Some(b) => {
                let py = state.py();
                Ok(self.problem.reject_x_with(&mut self.ws, &self.buf, &mut |cd| backend_collides(py, b, cd)).is_none())
            }
        }
    }
}

/// The sole constraint's callbacks (wb22).
#[pyclass(module = "memmo", unsendable)]
pub struct ConstraintCore {
    problem: Arc<Problem>,
    ws: Workspace,
    jac: nalgebra::DMatrix<f64>,
    tol: f64,
    iters: usize,
    /// Calls of `project`.
    #[pyo3(get)]
    pub projections: u64,
}

#[pymethods]
impl ConstraintCore {
    fn function(&mut self, x: PyReadonlyArray1<'_, f64>, mut out: PyReadwriteArray1<'_, f64>) -> PyResult<()> {
        let xs = x.as_slice()?;
        let o = out.as_slice_mut()?;
        self.problem.constraint_f(&mut self.ws, xs, o).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
    }

    fn jacobian(&mut self, x: PyReadonlyArray1<'_, f64>, mut out: PyReadwriteArray2<'_, f64>) -> PyResult<()> {
        let xs = x.as_slice()?;
        self.problem.constraint_jacobian(&mut self.ws, xs, &mut self.jac).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
        let mut a = out.as_array_mut();
        for r in 0..self.jac.nrows() {
            for c in 0..self.jac.ncols() {
                a[[r, c]] = self.jac[(r, c)];
            }
        }
        Ok(())
    }

    fn project(&mut self, mut x: PyReadwriteArray1<'_, f64>) -> PyResult<bool> {
        self.projections += 1;
        let xs = x.as_slice_mut()?;
        self.problem.project(&mut self.ws, xs, self.tol, self.iters).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
    }

    fn is_satisfied(&mut self, x: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        let d = self.distance(x)?;
        Ok(d <= self.tol)
    }

    fn distance(&mut self, x: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
        let xs = x.as_slice()?;
        self.problem.constraint_distance(&mut self.ws, xs).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
    }
}

/// Exact tracking of the process-wide OMPL seed generator (see the module docs).
pub struct OmplRng {
    /// The OMPL seed (nonzero).
    pub seed: u32,
    table: Vec<u32>,
    pos: u64,
    /// False when OMPL's generator was used before we could seed it, or a slot was missed.
    pub exact: bool,
}

static TRACKER: std::sync::Mutex<Option<OmplRng>> = std::sync::Mutex::new(None);

impl OmplRng {
    fn table(py: Python<'_>, seed: u32, n: usize) -> Result<Vec<u32>> {
        let glue = glue(py)?;
        glue.getattr("table").ompl()?.call1((seed, n)).ompl()?.extract().ompl()
    }

    /// Seeds OMPL's generator (which must not have been used yet in this process) and
    /// computes the table of its sequence for tasks up to `max_task` (in a forked child).
    fn init(py: Python<'_>, run_seed: u64, max_task: u64) -> Result<Self> {
        let seed = ompl_seed(run_seed);
        let n = (SLOT * (max_task + 2)) as usize;
        let table = Self::table(py, seed, n)?;
        let ou = py.import("ompl.util").ompl()?;
        let rng = ou.getattr("RNG").ompl()?;
        rng.call_method1("setSeed", (seed,)).ompl()?;
        // check that the seed took (no RNG was drawn before in this process)
        let probe: u32 = rng.call0().ompl()?.call_method0("getLocalSeed").ompl()?.extract().ompl()?;
        let exact = table.first() == Some(&probe) && table.len() == n;
        Ok(OmplRng { seed, table, pos: 1, exact })
    }

    /// Moves the generator to the start of task `task`'s slot (or, when that slot is already
    /// past, to the next free one; the result then depends on the history of the process).
    fn enter(&mut self, py: Python<'_>, task: u64, attempt: u64) -> Result<bool> {
        let rng = py.import("ompl.util").ompl()?.getattr("RNG").ompl()?;
        let mut target = SLOT * (task + 1) + ATTEMPT_SLOT * attempt.min(MAX_ATTEMPTS - 1);
        let mut exact = self.exact;
        if self.pos > target {
            exact = false;
            target = self.pos.div_ceil(ATTEMPT_SLOT) * ATTEMPT_SLOT;
        }
        if exact && (target + SLOT) as usize > self.table.len() {
            // extend the table (the child starts from the seed again)
            let n = ((target + SLOT) as usize).max(2 * self.table.len());
            self.table = Self::table(py, self.seed, n)?;
        }
        while self.pos < target {
            rng.call0().ompl()?;
            self.pos += 1;
        }
        Ok(exact)
    }

    /// After a task: finds the generator's position with one probe draw.
    fn leave(&mut self, py: Python<'_>) -> Result<()> {
        let rng = py.import("ompl.util").ompl()?.getattr("RNG").ompl()?;
        let probe: u32 = rng.call0().ompl()?.call_method0("getLocalSeed").ompl()?.extract().ompl()?;
        let start = self.pos as usize;
        match self.table.iter().skip(start).position(|&s| s == probe) {
            Some(k) => self.pos = (start + k + 1) as u64,
            None => {
                // lost track: count on the slot size (still deterministic for a fixed history)
                self.exact = false;
                self.pos = (self.pos / SLOT + 1) * SLOT;
            }
        }
        Ok(())
    }
}

/// Seeds OMPL's process-wide generator from `run_seed` (once per process; later calls keep the
/// first seed) and prepares the slots of tasks `0..=max_task`. Returns whether per-task slots
/// are exact (false when OMPL's generator had been used before in this process).
pub fn init_ompl_rng(py: Python<'_>, run_seed: u64, max_task: u64) -> Result<bool> {
    let mut g = TRACKER.lock().map_err(|_| PlannerError::Ompl("rng tracker poisoned".into()))?;
    if g.is_none() {
        *g = Some(OmplRng::init(py, run_seed, max_task)?);
    }
    Ok(g.as_ref().is_some_and(|r| r.exact))
}

fn with_tracker<T>(py: Python<'_>, run_seed: u64, task: u64, f: impl FnOnce(&mut OmplRng) -> Result<T>) -> Result<T> {
    init_ompl_rng(py, run_seed, task + 64)?;
    let mut g = TRACKER.lock().map_err(|_| PlannerError::Ompl("rng tracker poisoned".into()))?;
    match g.as_mut() {
        Some(r) => f(r),
        None => Err(PlannerError::Ompl("rng tracker missing".into())),
    }
}

fn glue(py: Python<'_>) -> Result<Bound<'_, PyModule>> {
    // cache the module in sys.modules
    let sys = py.import("sys").ompl()?;
    let modules = sys.getattr("modules").ompl()?;
    if let Ok(m) = modules.get_item("memmo_planner_glue") {
        return m.cast_into::<PyModule>().map_err(|e| PlannerError::Ompl(e.to_string()));
    }
    let m = PyModule::from_code(py, GLUE, c"memmo_planner_glue.py", c"memmo_planner_glue").ompl()?;
    modules.set_item("memmo_planner_glue", &m).ompl()?;
    Ok(m)
}

/// Statistics of one task.
#[derive(Clone, Debug, Default)]
pub struct PlanStats {
    /// Goal sampling time (s).
    pub t_goals: f64,
    /// `solve()` wall time (s).
    pub planner_time: f64,
    /// Simplification time (s).
    pub t_simplify: f64,
    /// Post-processing time (s).
    pub t_post: f64,
    /// Whole task (s).
    pub t_task: f64,
    /// Number of goal configurations.
    pub n_goals: usize,
    /// Vertices of the planner's trees.
    pub tree_nodes: Option<u64>,
    /// Length of the simplified path (planning-space metric, OMPL's `length()`).
    pub path_length: Option<f64>,
    /// Validity callbacks.
    pub validity_calls: u64,
    /// Projection callbacks.
    pub projections: u64,
    /// Whether the OMPL RNG slot of the task was exact (per-task determinism).
    pub rng_exact: bool,
    /// Max base residual of the quasi-static torques.
    pub base_residual: f64,
    /// Max sole residual of the stored states.
    pub foot_residual: f64,
    /// Plans made for the task: 1, plus one per path refused by the dense re-check and planned
    /// again (`ProblemOptions::dense_retries`).
    pub attempts: usize,
}

/// Result of one task.
#[derive(Clone, Debug)]
pub struct PlanOutcome {
    /// How the task ended (its string form is the library's status).
    pub status: PlanStatus,
    /// The trajectory when `ok`.
    pub trajectory: Option<crate::problem::Trajectory>,
    /// Planner path vertices (planning coordinates), when a path was found.
    pub path: Option<Vec<Vec<f64>>>,
    /// Statistics.
    pub stats: PlanStats,
}

/// The planner: a problem plus the OMPL modules, reused across tasks.
pub struct OmplPlanner {
    /// The problem.
    pub problem: Arc<Problem>,
    /// The run seed.
    pub run_seed: u64,
    /// External collision backend of the validity callback (`None`: Rust capsules).
    pub backend: Option<Py<PyAny>>,
}

impl OmplPlanner {
    /// A planner for `problem` with the run seed `run_seed`.
    pub fn new(problem: Arc<Problem>, run_seed: u64) -> Self {
        OmplPlanner { problem, run_seed, backend: None }
    }

    /// Plans task `task` (target `theta` in the half-sitting base frame). Failures are
    /// outcomes with a reason; `Err` only for broken bindings.
    pub fn plan(&mut self, py: Python<'_>, task: u64, theta: [f64; 3]) -> Result<PlanOutcome> {
        self.plan_with_pole(py, task, theta, None)
    }

    /// [`OmplPlanner::plan`] with the pole's axis at `pole` (task frame) for this task only (a
    /// library whose tasks draw their pole). A start configuration that collides with that
    /// pole ends the task as `start_in_collision`.
    pub fn plan_with_pole(&mut self, py: Python<'_>, task: u64, theta: [f64; 3], pole: Option<[f64; 2]>) -> Result<PlanOutcome> {
        let t_task = Instant::now();
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(PlannerError::InvalidArgument("target has non-finite entries".into()));
        }
        let p = match pole {
            None => self.problem.clone(),
            Some(_) if self.backend.is_some() => {
                return Err(PlannerError::InvalidArgument("a task's own pole needs the Rust capsule checker (the external backend holds its pole)".into()))
            }
            Some([x, y]) => match self.problem.with_pole_axis(x, y)? {
                Some(p) => Arc::new(p),
                None => {
                    let stats = PlanStats { t_task: t_task.elapsed().as_secs_f64(), ..PlanStats::default() };
                    return Ok(PlanOutcome { status: PlanStatus::NoGoal("start_in_collision"), trajectory: None, path: None, stats });
                }
            },
        };
        let mut ws = p.workspace();
        let mut stats = PlanStats::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(task_seed(self.run_seed, task));
        let target = p.target_world(&theta);
        let t0 = Instant::now();
        let (goals, why) = p.goals(&mut ws, &target, &mut rng)?;
        stats.t_goals = t0.elapsed().as_secs_f64();
        stats.n_goals = goals.len();
        if let Some(why) = why {
            stats.t_task = t_task.elapsed().as_secs_f64();
            return Ok(PlanOutcome { status: PlanStatus::NoGoal(why), trajectory: None, path: None, stats });
        }
        stats.rng_exact = with_tracker(py, self.run_seed, task, |r| r.enter(py, task, 0))?;
        stats.attempts = 1;
        let mut res = self.plan_ompl(py, &p, &goals, &mut stats);
        // a path refused between its stored states is a draw of RRT-Connect's, not a verdict on
        // the task: draw again, from the next part of the task's RNG slot (deterministic)
        while stats.attempts <= p.opts.dense_retries && matches!(res, Ok((PlanStatus::DenseInvalid(_), _, _))) {
            with_tracker(py, self.run_seed, task, |r| r.leave(py))?;
            let exact = with_tracker(py, self.run_seed, task, |r| r.enter(py, task, stats.attempts as u64))?;
            stats.rng_exact &= exact;
            stats.attempts += 1;
            res = self.plan_ompl(py, &p, &goals, &mut stats);
        }
        with_tracker(py, self.run_seed, task, |r| r.leave(py))?;
        let (status, traj, path) = match res {
            Ok(r) => r,
            Err(PlannerError::Ompl(e)) => (PlanStatus::Ompl(e.lines().next().unwrap_or("").to_string()), None, None),
            Err(e) => return Err(e),
        };
        stats.t_task = t_task.elapsed().as_secs_f64();
        Ok(PlanOutcome { status, trajectory: traj, path, stats })
    }

    /// OMPL's part of a task: the space and its validity checker, the start and goal states,
    /// RRT-Connect for the time budget, the simplification, then post-processing.
    fn plan_ompl(&self, py: Python<'_>, p: &Arc<Problem>, goals: &[Vec<f64>], stats: &mut PlanStats) -> Result<PlanResult> {
        let ob = py.import("ompl.base").ompl()?;
        let og = py.import("ompl.geometric").ompl()?;
        let setup = OmplSetup::new(py, &ob, &og, p, self.backend.as_ref())?;
        let _endpoints = setup.set_endpoints(py, &ob, p, goals)?;
        let t0 = Instant::now();
        setup.ss.call_method1("solve", (p.opts.time_limit,)).ompl()?;
        stats.planner_time = t0.elapsed().as_secs_f64();
        let exact: bool = setup.ss.call_method0("haveExactSolutionPath").ompl()?.extract().ompl()?;
        stats.tree_nodes = setup.tree_nodes(&ob);
        if !exact {
            setup.finish(stats);
            return Ok((PlanStatus::PlanTimeout, None, None));
        }
        let path = setup.ss.call_method0("getSolutionPath").ompl()?;
        let t0 = Instant::now();
        setup.simplify(&path, p.simplify)?;
        stats.t_simplify = t0.elapsed().as_secs_f64();
        stats.path_length = path.call_method0("length").ok().and_then(|v| v.extract::<f64>().ok());
        let verts = path_vertices(&path, p.dim())?;
        setup.finish(stats);
        let t0 = Instant::now();
        let mut ws = p.workspace();
        let out = p.postprocess(&mut ws, &verts)?;
        stats.t_post = t0.elapsed().as_secs_f64();
        match out {
            Ok(tr) => {
                stats.base_residual = tr.base_residual;
                stats.foot_residual = tr.foot_residual;
                Ok((PlanStatus::Ok, Some(tr), Some(verts)))
            }
            Err(why) => Ok((PlanStatus::DenseInvalid(why), None, Some(verts))),
        }
    }
}

/// A task's status, its trajectory when `ok`, and the planner path when one was found.
type PlanResult = (PlanStatus, Option<crate::problem::Trajectory>, Option<Vec<Vec<f64>>>);

/// The OMPL objects of one task.
struct OmplSetup<'py> {
    /// The state space the planner samples (the ambient box, or its projection on the soles'
    /// constraint for wb22).
    space: Bound<'py, PyAny>,
    si: Bound<'py, PyAny>,
    ss: Bound<'py, PyAny>,
    planner: Bound<'py, PyAny>,
    simplifier: Bound<'py, PyAny>,
    checker: Bound<'py, ValidityChecker>,
    core: Option<Bound<'py, ConstraintCore>>,
    /// The Python constraint the projected space holds: kept alive as long as the space.
    _constraint: Option<Bound<'py, PyAny>>,
    kind: Kind,
}

impl<'py> OmplSetup<'py> {
    /// The planning box as a real vector space, the validity checker, the constrained space
    /// for wb22, and RRT-Connect.
    fn new(py: Python<'py>, ob: &Bound<'py, PyModule>, og: &Bound<'py, PyModule>, p: &Arc<Problem>, backend: Option<&Py<PyAny>>) -> Result<Self> {
        let n = p.dim();
        let amb = ob.getattr("RealVectorStateSpace").ompl()?.call1((n,)).ompl()?;
        let bounds = ob.getattr("RealVectorBounds").ompl()?.call1((n,)).ompl()?;
        for i in 0..n {
            bounds.call_method1("setLow", (i, p.lo[i])).ompl()?;
            bounds.call_method1("setHigh", (i, p.hi[i])).ompl()?;
        }
        amb.call_method1("setBounds", (&bounds,)).ompl()?;
        let checker =
            Bound::new(py, ValidityChecker { problem: p.clone(), ws: p.workspace(), buf: vec![0.0; n], backend: backend.map(|b| b.clone_ref(py)), calls: 0 })
                .ompl()?;
        let (space, si, ss, core, constraint) = match p.kind {
            Kind::Arm6 => {
                let ss = og.getattr("SimpleSetup").ompl()?.call1((&amb,)).ompl()?;
                let si = ss.call_method0("getSpaceInformation").ompl()?;
                ss.call_method1("setStateValidityChecker", (&checker,)).ompl()?;
                si.call_method1("setStateValidityCheckingResolution", (p.opts.resolution,)).ompl()?;
                (amb, si, ss, None, None)
            }
            Kind::Wb22 => {
                let core = Bound::new(
                    py,
                    ConstraintCore {
                        problem: p.clone(),
                        ws: p.workspace(),
                        jac: nalgebra::DMatrix::zeros(12, n),
                        tol: p.opts.constraint_tolerance,
                        iters: 50,
                        projections: 0,
                    },
                )
                .ompl()?;
                let c = glue(py)?.getattr("RustConstraint").ompl()?.call1((&core, n, p.codim(), p.opts.constraint_tolerance)).ompl()?;
                let css = ob.getattr("ProjectedStateSpace").ompl()?.call1((&amb, &c)).ompl()?;
                css.call_method1("setDelta", (p.opts.delta,)).ompl()?;
                let csi = ob.getattr("ConstrainedSpaceInformation").ompl()?.call1((&css,)).ompl()?;
                let ss = og.getattr("SimpleSetup").ompl()?.call1((&csi,)).ompl()?;
                ss.call_method1("setStateValidityChecker", (&checker,)).ompl()?;
                (css, csi, ss, Some(core), Some(c))
            }
        };
        let planner = og.getattr("RRTConnect").ompl()?.call1((&si,)).ompl()?;
        ss.call_method1("setPlanner", (&planner,)).ompl()?;
        // created here, before the start and goal states, as the planner's RNGs are
        let simplifier = og.getattr("PathSimplifier").ompl()?.call1((&si,)).ompl()?;
        Ok(Self { space, si, ss, planner, simplifier, checker, core, _constraint: constraint, kind: p.kind })
    }

    /// An OMPL state holding the planning coordinates `x`.
    fn state(&self, py: Python<'py>, x: &[f64]) -> Result<Bound<'py, PyAny>> {
        let s = self.space.call_method0("allocState").ompl()?;
        match self.kind {
            Kind::Arm6 => {
                for (i, v) in x.iter().enumerate() {
                    s.set_item(i, *v).ompl()?;
                }
            }
            Kind::Wb22 => {
                s.call_method1("copy", (PyList::new(py, x).ompl()?,)).ompl()?;
            }
        }
        Ok(s)
    }

    /// Sets the start of the problem and the goal configurations; returns their OMPL states,
    /// which the caller keeps alive for the solve.
    fn set_endpoints(&self, py: Python<'py>, ob: &Bound<'py, PyModule>, p: &Problem, goals: &[Vec<f64>]) -> Result<Vec<Bound<'py, PyAny>>> {
        let start = self.state(py, &p.x0)?;
        self.ss.call_method1("setStartState", (&start,)).ompl()?;
        let gs = ob.getattr("GoalStates").ompl()?.call1((&self.si,)).ompl()?;
        let mut states = vec![start];
        for g in goals {
            let s = self.state(py, g)?;
            gs.call_method1("addState", (&s,)).ompl()?;
            states.push(s);
        }
        self.ss.call_method1("setGoal", (&gs,)).ompl()?;
        Ok(states)
    }

    /// Vertices of the planner's trees, when OMPL reports them.
    fn tree_nodes(&self, ob: &Bound<'py, PyModule>) -> Option<u64> {
        let pd = ob.getattr("PlannerData").and_then(|c| c.call1((&self.si,))).ok()?;
        self.planner.call_method1("getPlannerData", (&pd,)).ok()?;
        pd.call_method0("numVertices").ok().and_then(|v| v.extract::<u64>().ok())
    }

    /// Simplifies `path` in place.
    fn simplify(&self, path: &Bound<'py, PyAny>, how: Simplify) -> Result<()> {
        let simplifier = &self.simplifier;
        match how {
            Simplify::Rope => {
                simplifier.call_method1("ropeShortcutPath", (path,)).ompl()?;
            }
            Simplify::Partial => {
                simplifier.call_method1("reduceVertices", (path,)).ompl()?;
                simplifier.call_method1("partialShortcutPath", (path,)).ompl()?;
            }
            Simplify::Full => {
                simplifier.call_method1("simplifyMax", (path,)).ompl()?;
            }
            Simplify::None => {}
        }
        Ok(())
    }

    /// The callback counts into the task's statistics.
    fn finish(&self, stats: &mut PlanStats) {
        stats.validity_calls = self.checker.borrow().calls;
        stats.projections = self.core.as_ref().map(|c| c.borrow().projections).unwrap_or(0);
    }
}

/// The planning coordinates of a path's states.
fn path_vertices(path: &Bound<'_, PyAny>, n: usize) -> Result<Vec<Vec<f64>>> {
    let states = path.call_method0("getStates").ompl()?;
    let mut verts = Vec::new();
    for s in states.try_iter().ompl()? {
        let mut v = vec![0.0; n];
        read_state(&s.ompl()?, &mut v).ompl()?;
        verts.push(v);
    }
    Ok(verts)
}
