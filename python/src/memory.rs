//! Python bindings of the trajectory library (`memmo.Library`, `memmo.TaskIndex`), the memory
//! of motion (`memmo.Memory`) and the convergence grid (`memmo.run_grid`).

use crate::convert::{json_to_py, vec_arg};
use crate::ocp::mpc_err;
use memmo_datasets::{DatasetError, Library, LibraryMeta, TaskIndex, TrajectoryRecord};
use memmo_library_builder::grid::{run_grid as grid_run, summary_table, Axis, GridOptions, GridReport};
use memmo_memory::{Memory, MemoryError, MemoryOptions, Query, QueryResult, Refined, StoredTrajectory};
use nalgebra::DVector;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde_json::{json, Value};
use std::path::PathBuf;
use std::sync::Arc;

/// Maps a dataset error onto a Python exception.
pub fn data_err(e: DatasetError) -> PyErr {
    let msg = e.to_string();
    match &e {
        DatasetError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        DatasetError::Io { .. } => PyOSError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// Maps a memory error onto a Python exception.
pub fn mem_err(e: MemoryError) -> PyErr {
    match e {
        MemoryError::Dataset(d) => data_err(d),
        MemoryError::Ocp(m) => mpc_err(m),
        MemoryError::Model(d) => crate::convert::dyn_err(d),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// The metadata as JSON (extras parsed when they are JSON text).
pub fn meta_json(m: &LibraryMeta) -> Value {
    let extra: serde_json::Map<String, Value> =
        m.extra.iter().map(|(k, v)| (k.clone(), serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.clone())))).collect();
    json!({
        "model": m.model, "model_hash": m.model_hash, "ocp": m.ocp, "ocp_params": m.ocp_params,
        "dt": m.dt, "T": m.horizon, "nx": m.nx, "nu": m.nu, "theta_dim": m.theta_dim,
        "obstacle": m.obstacle, "generator": {"name": m.generator.name, "version": m.generator.version},
        "seed": m.seed, "created_utc": m.created_utc, "extra": Value::Object(extra),
    })
}

pub(crate) fn rows<'py>(py: Python<'py>, v: &[DVector<f64>]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = v.first().map_or(0, |x| x.len());
    let flat: Vec<f64> = v.iter().flat_map(|x| x.iter().copied()).collect();
    PyArray1::from_vec(py, flat).reshape([v.len(), n])
}

fn vec_rows<'py>(py: Python<'py>, v: &[Vec<f64>]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = v.first().map_or(0, |x| x.len());
    let flat: Vec<f64> = v.iter().flat_map(|x| x.iter().copied()).collect();
    PyArray1::from_vec(py, flat).reshape([v.len(), n])
}

fn traj_arg(obj: &Bound<'_, PyAny>, name: &str, n: usize, dim: usize) -> PyResult<Vec<DVector<f64>>> {
    let m = crate::convert::mat_arg(obj, name, Some(n), Some(dim))?;
    Ok((0..n).map(|i| m.row(i).transpose()).collect())
}

fn record_dict<'py>(py: Python<'py>, r: &TrajectoryRecord) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", r.id)?;
    d.set_item("theta", PyArray1::from_slice(py, &r.theta))?;
    d.set_item("x0", PyArray1::from_slice(py, &r.x0))?;
    match &r.xs {
        Some(xs) => d.set_item("xs", vec_rows(py, xs)?)?,
        None => d.set_item("xs", py.None())?,
    }
    match &r.us {
        Some(us) => d.set_item("us", vec_rows(py, us)?)?,
        None => d.set_item("us", py.None())?,
    }
    d.set_item("cost", r.cost)?;
    d.set_item("status", &r.status)?;
    d.set_item("planner_time_s", r.planner_time_s)?;
    d.set_item("tree_nodes", r.tree_nodes)?;
    d.set_item("path_length", r.path_length)?;
    d.set_item("min_clearance", r.min_clearance)?;
    Ok(d)
}

/// A K-D tree over task keys (`TaskIndex(thetas, ids=None, scaling=None)`).
#[pyclass(name = "TaskIndex", module = "memmo")]
pub struct PyTaskIndex {
    inner: TaskIndex,
}

#[pymethods]
impl PyTaskIndex {
    #[new]
    #[pyo3(signature = (thetas, ids=None, scaling=None))]
    fn new(thetas: &Bound<'_, PyAny>, ids: Option<Vec<u64>>, scaling: Option<Vec<f64>>) -> PyResult<Self> {
        let m = crate::convert::mat_arg(thetas, "thetas", None, None)?;
        let keys: Vec<Vec<f64>> = (0..m.nrows()).map(|i| m.row(i).iter().copied().collect()).collect();
        let ids = ids.unwrap_or_else(|| (0..m.nrows() as u64).collect());
        if ids.len() != keys.len() {
            return Err(PyValueError::new_err(format!("{} ids for {} keys", ids.len(), keys.len())));
        }
        let scaling = scaling.unwrap_or_else(|| vec![1.0; m.ncols()]);
        Ok(Self { inner: TaskIndex::build(&keys, &ids, &scaling).map_err(data_err)? })
    }

    /// `(id, distance)` of the nearest key.
    fn nearest(&self, query: &Bound<'_, PyAny>) -> PyResult<(u64, f64)> {
        let q = vec_arg(query, "query", Some(self.inner.dim()))?;
        self.inner.nearest(&q).map_err(data_err)
    }

    /// The `k` nearest `(id, distance)`, nearest first.
    fn k_nearest(&self, query: &Bound<'_, PyAny>, k: usize) -> PyResult<Vec<(u64, f64)>> {
        let q = vec_arg(query, "query", Some(self.inner.dim()))?;
        self.inner.k_nearest(&q, k).map_err(data_err)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
}

/// A trajectory library read from Parquet (`Library.open(path)`), validated.
#[pyclass(name = "Library", module = "memmo")]
pub struct PyLibrary {
    inner: Library,
}

#[pymethods]
impl PyLibrary {
    /// Opens and validates a library file.
    #[staticmethod]
    fn open(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py.detach(|| Library::open(&path, None)).map_err(data_err)?;
        Ok(Self { inner })
    }

    /// The file metadata as a dict.
    #[getter]
    fn meta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &meta_json(&self.inner.meta))
    }

    /// Task ids in file order.
    #[getter]
    fn ids(&self) -> Vec<u64> {
        self.inner.records.iter().map(|r| r.id).collect()
    }

    /// Number of successful rows.
    #[getter]
    fn n_ok(&self) -> usize {
        self.inner.n_ok()
    }

    /// One row as a dict (numpy arrays; `xs`/`us` None for a failed task).
    fn record<'py>(&self, py: Python<'py>, id: u64) -> PyResult<Bound<'py, PyDict>> {
        let r = self.inner.get(id).ok_or_else(|| PyKeyError::new_err(format!("no task with id {id}")))?;
        record_dict(py, r)
    }

    /// `(ids, thetas)` of the successful rows.
    fn thetas<'py>(&self, py: Python<'py>) -> PyResult<(Vec<u64>, Bound<'py, PyArray2<f64>>)> {
        let (ids, th) = self.inner.thetas();
        Ok((ids, vec_rows(py, &th)?))
    }

    /// The K-D tree over the successful rows' keys.
    #[pyo3(signature = (scaling=None))]
    fn index(&self, scaling: Option<Vec<f64>>) -> PyResult<PyTaskIndex> {
        Ok(PyTaskIndex { inner: self.inner.index(scaling.as_deref()).map_err(data_err)? })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!("Library(model='{}', rows={}, ok={})", self.inner.meta.model, self.inner.len(), self.inner.n_ok())
    }
}

/// The answer of a memory query (or a solve): numpy `xs`, `us` and scalars.
#[pyclass(name = "MemoryResult", module = "memmo", get_all)]
pub struct PyMemoryResult {
    /// States (T + 1, nx).
    xs: Py<PyArray2<f64>>,
    /// Controls (T, nu).
    us: Py<PyArray2<f64>>,
    /// Cost after refinement.
    cost: f64,
    /// Library task used as warm start (None for a static solve).
    neighbour: Option<u64>,
    /// Key distance of the neighbour.
    distance: Option<f64>,
    /// FDDP iterations performed.
    iterations: usize,
    /// Whether FDDP converged.
    converged: bool,
    /// Last stopping criterion.
    stop: f64,
    /// Remaining gap.
    ffeas: f64,
    /// Every refined candidate: (id, distance, cost).
    candidates: Vec<(u64, f64, f64)>,
    /// Timings in seconds: lookup, refine, total.
    timings: Py<PyDict>,
}

#[pymethods]
impl PyMemoryResult {
    fn __repr__(&self) -> String {
        format!(
            "MemoryResult(neighbour={:?}, distance={:?}, cost={:.6}, iterations={}, converged={})",
            self.neighbour, self.distance, self.cost, self.iterations, self.converged
        )
    }
}

fn result_py(py: Python<'_>, r: &Refined, q: Option<&QueryResult>, total_s: f64) -> PyResult<PyMemoryResult> {
    let t = PyDict::new(py);
    match q {
        Some(q) => {
            t.set_item("lookup_s", q.timings.lookup_s)?;
            t.set_item("refine_s", q.timings.refine_s)?;
            t.set_item("total_s", q.timings.total_s)?;
        }
        None => t.set_item("total_s", total_s)?,
    }
    Ok(PyMemoryResult {
        xs: rows(py, &r.xs)?.unbind(),
        us: rows(py, &r.us)?.unbind(),
        cost: r.cost,
        neighbour: q.map(|q| q.neighbour),
        distance: q.map(|q| q.distance),
        iterations: r.iterations,
        converged: r.converged,
        stop: r.stop,
        ffeas: r.ffeas,
        candidates: q.map(|q| q.candidates.iter().map(|c| (c.id, c.distance, c.cost)).collect()).unwrap_or_default(),
        timings: t.unbind(),
    })
}

/// The memory of motion over a library: `Memory.open(path, scaling=None, pole=None)`, then
/// `query(target, x0=None, k=1, refine_iters=2)`.
#[pyclass(name = "Memory", module = "memmo")]
pub struct PyMemory {
    inner: Arc<Memory>,
}

impl PyMemory {
    fn nx(&self) -> usize {
        self.inner.meta().nx
    }
    fn x0_arg(&self, x0: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<f64>>> {
        x0.map(|x| vec_arg(x, "x0", Some(self.nx()))).transpose()
    }
    /// The task key: `target` (3 entries, or the whole key) and, in a library over a pole
    /// range, `pole` (the current pole axis, task frame).
    fn key_arg(&self, target: &Bound<'_, PyAny>, pole: Option<(f64, f64)>) -> PyResult<Vec<f64>> {
        let t = vec_arg(target, "target", None)?;
        self.inner.key(&t, pole.map(|p| [p.0, p.1])).map_err(mem_err)
    }
}

#[pymethods]
impl PyMemory {
    /// Opens a library as a memory (validates it, builds the K-D tree and the refinement OCP).
    /// `threads`: threads of one refinement (the knots in parallel; same results).
    /// `trajectory`: the stored trajectory it returns, `"optimized"` (the plan solved offline,
    /// where the library has one) or `"planned"`.
    #[staticmethod]
    #[pyo3(signature = (path, scaling=None, pole=None, threads=1, trajectory="optimized".to_string()))]
    fn open(py: Python<'_>, path: PathBuf, scaling: Option<Vec<f64>>, pole: Option<(f64, f64)>, threads: usize, trajectory: String) -> PyResult<Self> {
        let trajectory = parse_stored(&trajectory).map_err(|e| PyValueError::new_err(format!("trajectory: {e}")))?;
        let opts = MemoryOptions { scaling, pole: pole.map(|p| [p.0, p.1]), threads, trajectory, ..MemoryOptions::default() };
        let inner = py.detach(|| Memory::open(&path, &opts)).map_err(mem_err)?;
        Ok(Self { inner: Arc::new(inner) })
    }

    /// Nearest library trajectories refined by `refine_iters` FDDP iterations of the avoid OCP
    /// from `x0` (default: the library's initial state); the best of `k` is returned. In a
    /// library over a pole range, `pole=(x, y)` is the current pole (task frame; the
    /// refinement OCP has it), or `target` is the whole key `(x, y, z, pole x, pole y)`.
    #[pyo3(signature = (target, x0=None, k=1, refine_iters=2, pole=None))]
    fn query(
        &self,
        py: Python<'_>,
        target: &Bound<'_, PyAny>,
        x0: Option<&Bound<'_, PyAny>>,
        k: usize,
        refine_iters: usize,
        pole: Option<(f64, f64)>,
    ) -> PyResult<PyMemoryResult> {
        let q = Query { target: self.key_arg(target, pole)?, x0: self.x0_arg(x0)?, k, refine_iters };
        let m = self.inner.clone();
        let a = py.detach(move || m.query(&q)).map_err(mem_err)?;
        result_py(py, &a.refined, Some(&a), a.timings.total_s)
    }

    /// The `k` nearest `(id, distance)` without refinement (`pole` as in `query`).
    #[pyo3(signature = (target, k=1, pole=None))]
    fn nearest(&self, target: &Bound<'_, PyAny>, k: usize, pole: Option<(f64, f64)>) -> PyResult<Vec<(u64, f64)>> {
        self.inner.nearest(&self.key_arg(target, pole)?, k).map_err(mem_err)
    }

    /// The stored `(xs, us)` of a task.
    fn trajectory<'py>(&self, py: Python<'py>, id: u64) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let (xs, us) = self.inner.trajectory(id).ok_or_else(|| PyKeyError::new_err(format!("no trajectory with id {id}")))?;
        Ok((rows(py, xs)?, rows(py, us)?))
    }

    /// Cost of a stored trajectory (with `x0` as first state) under the OCP for `target`
    /// (`pole` as in `query`).
    #[pyo3(signature = (id, target, x0=None, pole=None))]
    fn warm_start_cost(&self, py: Python<'_>, id: u64, target: &Bound<'_, PyAny>, x0: Option<&Bound<'_, PyAny>>, pole: Option<(f64, f64)>) -> PyResult<f64> {
        let (t, x0) = (self.key_arg(target, pole)?, self.x0_arg(x0)?);
        let m = self.inner.clone();
        py.detach(move || m.warm_start_cost(id, &t, x0.as_deref())).map_err(mem_err)
    }

    /// Refines a given warm start `(xs, us)` (xs[0] replaced by x0) by `iters` iterations
    /// (`pole` as in `query`).
    #[pyo3(signature = (target, xs, us, x0=None, iters=2, pole=None))]
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        py: Python<'_>,
        target: &Bound<'_, PyAny>,
        xs: &Bound<'_, PyAny>,
        us: &Bound<'_, PyAny>,
        x0: Option<&Bound<'_, PyAny>>,
        iters: usize,
        pole: Option<(f64, f64)>,
    ) -> PyResult<PyMemoryResult> {
        let meta = self.inner.meta();
        let (t, x0) = (self.key_arg(target, pole)?, self.x0_arg(x0)?);
        let xs = traj_arg(xs, "xs", meta.horizon + 1, meta.nx)?;
        let us = traj_arg(us, "us", meta.horizon, meta.nu)?;
        let m = self.inner.clone();
        let start = std::time::Instant::now();
        let r = py
            .detach(move || {
                let w = m.spec().world_target(&t);
                m.with_refiner_for(&t, |r| r.refine(w, x0.as_deref(), &xs, &us, iters))
            })
            .map_err(mem_err)?;
        result_py(py, &r, None, start.elapsed().as_secs_f64())
    }

    /// Solves the OCP from the static warm start (x0 repeated, gravity / quasi-static torque;
    /// `pole` as in `query`).
    #[pyo3(signature = (target, x0=None, maxiter=100, pole=None))]
    fn solve_static(
        &self,
        py: Python<'_>,
        target: &Bound<'_, PyAny>,
        x0: Option<&Bound<'_, PyAny>>,
        maxiter: usize,
        pole: Option<(f64, f64)>,
    ) -> PyResult<PyMemoryResult> {
        let (t, x0) = (self.key_arg(target, pole)?, self.x0_arg(x0)?);
        let m = self.inner.clone();
        let start = std::time::Instant::now();
        let r = py
            .detach(move || {
                let w = m.spec().world_target(&t);
                m.with_refiner_for(&t, |r| r.solve_static(w, x0.as_deref(), maxiter))
            })
            .map_err(mem_err)?;
        result_py(py, &r, None, start.elapsed().as_secs_f64())
    }

    /// World position of the hand at a state.
    fn hand_position<'py>(&self, py: Python<'py>, x: &Bound<'_, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = vec_arg(x, "x", Some(self.nx()))?;
        let p = self.inner.with_refiner(|r| r.hand_position(&x)).map_err(mem_err)?;
        Ok(PyArray1::from_slice(py, &p))
    }

    /// Smallest forearm-pole surface distance along a state trajectory (T + 1, nx).
    fn min_clearance(&self, xs: &Bound<'_, PyAny>) -> PyResult<f64> {
        let m = crate::convert::mat_arg(xs, "xs", None, Some(self.nx()))?;
        let xs: Vec<DVector<f64>> = (0..m.nrows()).map(|i| m.row(i).transpose()).collect();
        self.inner.with_refiner(|r| r.min_clearance(&xs)).map_err(mem_err)
    }

    /// The world-frame hand target of a task key (or of its first three entries).
    fn world_target<'py>(&self, py: Python<'py>, target: &Bound<'_, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = vec_arg(target, "target", None)?;
        if t.len() < 3 || t.len() > self.inner.meta().theta_dim {
            return Err(PyValueError::new_err(format!("target has {} entries, expected 3 to {}", t.len(), self.inner.meta().theta_dim)));
        }
        Ok(PyArray1::from_slice(py, &self.inner.spec().world_target(&t)))
    }

    /// The library metadata.
    #[getter]
    fn meta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &meta_json(self.inner.meta()))
    }

    /// The library's initial state.
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.spec().x0.as_slice())
    }

    /// Pole axis (x, y) of the refinement OCP, world frame (in a library over a pole range,
    /// the pole of a query without one; each query's refinement has the query's).
    #[getter]
    fn pole(&self) -> (f64, f64) {
        (self.inner.spec().params.pole.x, self.inner.spec().params.pole.y)
    }

    /// The refinement OCP's collision threshold on the forearm-pole axis distance (m), as the
    /// library's `ocp_params` set it (0.15: from the pole's axis; 0.22: 15 cm of clearance).
    #[getter]
    fn collision_alpha(&self) -> f64 {
        self.inner.spec().params.collision_alpha()
    }

    /// The stored trajectory the memory returns: `"optimized"` or `"planned"`.
    #[getter]
    fn stored_trajectory(&self) -> &'static str {
        self.inner.stored_trajectory().name()
    }

    /// How many of its trajectories are optimised ones (the others are plans: rows not
    /// optimised or whose optimisation failed, or every row with `trajectory="planned"`).
    #[getter]
    fn optimized_count(&self) -> usize {
        self.inner.optimized_len()
    }

    /// The range the library's tasks drew their pole axis from (task frame)
    /// `((xmin, xmax), (ymin, ymax))`, or None for a library built for one pole.
    #[getter]
    fn pole_range(&self) -> Option<((f64, f64), (f64, f64))> {
        self.inner.spec().pole_range.map(|r| ((r.x[0], r.x[1]), (r.y[0], r.y[1])))
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!("Memory(model='{}', trajectories={})", self.inner.meta().model, self.inner.len())
    }
}

/// Arguments of `memmo query`.
#[derive(clap::Args, Debug, Clone)]
pub struct QueryArgs {
    /// Library of the memory (Parquet).
    #[arg(long, required_unless_present = "server", conflicts_with = "server")]
    pub library: Option<PathBuf>,
    /// Ask a running memory-server (HOST:PORT) instead of opening a library file.
    #[arg(long)]
    pub server: Option<String>,
    /// With --server: the library's name on the server (default: the server's default).
    #[arg(long, requires = "server")]
    pub library_name: Option<String>,
    /// Task key (hand target) X,Y,Z in the library's task frame.
    #[arg(long, allow_hyphen_values = true)]
    pub target: String,
    /// Current pole axis X,Y (task frame), for a library built over a pole range (its task keys are target and pole).
    #[arg(long, allow_hyphen_values = true)]
    pub pole: Option<String>,
    /// Current state (comma-separated nx values; default: the library's initial state).
    #[arg(long, allow_hyphen_values = true)]
    pub x0: Option<String>,
    /// Neighbours refined (the lowest refined cost wins).
    #[arg(long, default_value_t = 1)]
    pub k: usize,
    /// FDDP refinement iterations.
    #[arg(long, default_value_t = 2)]
    pub refine_iters: usize,
    /// Include xs and us in the JSON.
    #[arg(long)]
    pub full: bool,
}

pub(crate) fn traj_json(v: &[DVector<f64>]) -> Value {
    Value::Array(v.iter().map(|x| json!(x.as_slice())).collect())
}

/// Runs `memmo query`; returns the JSON text.
pub fn run_query_cli(py: Python<'_>, a: QueryArgs) -> Result<String, String> {
    let target = crate::library::parse_floats(&a.target).map_err(|e| format!("--target: {e}"))?;
    let x0 = a.x0.as_deref().map(crate::library::parse_floats).transpose().map_err(|e| format!("--x0: {e}"))?;
    let pole = a.pole.as_deref().map(crate::library::parse_pair).transpose().map_err(|e| format!("--pole: {e}"))?.map(|p| [p.0, p.1]);
    if let Some(server) = &a.server {
        // the server checks the key against its library
        let key: Vec<f64> = target.iter().copied().chain(pole.into_iter().flatten()).collect();
        return py.detach(|| crate::client::run_remote_query(server, &a, key, x0));
    }
    let Some(library) = a.library.clone() else { return Err("--library or --server is required".into()) };
    py.detach(|| {
        let memory = Memory::open(&library, &MemoryOptions::default()).map_err(|e| format!("{}: {e}", library.display()))?;
        let target = memory.key(&target, pole).map_err(|e| e.to_string())?;
        let q = Query { target: target.clone(), x0, k: a.k, refine_iters: a.refine_iters };
        let r = memory.query(&q).map_err(|e| e.to_string())?;
        let world = memory.spec().world_target(&target);
        let (hand, clearance) = memory
            .with_refiner_for(&target, |f| Ok((f.hand_position(r.refined.xs[r.refined.xs.len() - 1].as_slice())?, f.min_clearance(&r.refined.xs)?)))
            .map_err(|e| e.to_string())?;
        let d = ((hand[0] - world[0]).powi(2) + (hand[1] - world[1]).powi(2) + (hand[2] - world[2]).powi(2)).sqrt();
        let finite = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
        let mut out = json!({
            "library": library.display().to_string(), "model": memory.meta().model,
            "target": target, "target_world": world, "k": a.k, "refine_iters": a.refine_iters,
            "neighbour": r.neighbour, "distance": r.distance, "neighbour_theta": memory.theta(r.neighbour),
            "cost": r.refined.cost, "iterations": r.refined.iterations, "converged": r.refined.converged,
            "stop": finite(r.refined.stop), "ffeas": finite(r.refined.ffeas),
            "final_hand": hand, "final_hand_distance": d, "min_clearance": clearance,
            "candidates": r.candidates.iter().map(|c| json!({"id": c.id, "distance": c.distance, "cost": c.cost})).collect::<Vec<_>>(),
            "xs_shape": [r.refined.xs.len(), memory.meta().nx], "us_shape": [r.refined.us.len(), memory.meta().nu],
            "timings": {"lookup_s": r.timings.lookup_s, "refine_s": r.timings.refine_s, "total_s": r.timings.total_s},
        });
        if a.full {
            out["xs"] = traj_json(&r.refined.xs);
            out["us"] = traj_json(&r.refined.us);
        }
        Ok(out.to_string())
    })
}

/// Grid arguments shared by the CLI and `memmo.run_grid`.
#[derive(clap::Args, Debug, Clone)]
pub struct GridArgs {
    /// Library of the memory (Parquet).
    #[arg(long)]
    pub library: PathBuf,
    /// Pole axis X,Y (task frame; default: the library's pole, or the centre of its pole range). A library over a pole range is queried with it.
    #[arg(long, value_parser = crate::library::parse_pair)]
    pub pole: Option<(f64, f64)>,
    /// Library over a pole range: the weight W of the pole coordinates against the target's in the K-D tree's metric (scaling 1,1,1,W,W; default 1).
    #[arg(long)]
    pub pole_weight: Option<f64>,
    /// Target x: a value or LO:HI:N.
    #[arg(long, default_value = "0.65", allow_hyphen_values = true)]
    pub x: String,
    /// Target y: a value or LO:HI:N.
    #[arg(long, default_value = "0.1:0.5:21", allow_hyphen_values = true)]
    pub y: String,
    /// Target z: a value or LO:HI:N.
    #[arg(long, default_value = "-0.2:0.2:21", allow_hyphen_values = true)]
    pub z: String,
    /// Iteration cap.
    #[arg(long, default_value_t = 100)]
    pub max_iter: usize,
    /// Hand-target distance (m) under which a converged solve is a success.
    #[arg(long, default_value_t = 0.05)]
    pub reach_tol: f64,
    /// Neighbours refined by the memory.
    #[arg(long, default_value_t = 1)]
    pub k: usize,
    /// The memory's stored trajectory: optimized (the plan solved offline, where the library has one) or planned.
    #[arg(long, default_value = "optimized", value_parser = parse_stored)]
    pub trajectory: StoredTrajectory,
    /// Threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Do not draw grid.png.
    #[arg(long)]
    pub no_plot: bool,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn parse_stored(s: &str) -> Result<StoredTrajectory, String> {
    s.parse().map_err(|e: memmo_memory::MemoryError| e.to_string())
}

fn grid_options(a: &GridArgs) -> Result<GridOptions, String> {
    let mut o = GridOptions::new(&a.library, &a.out);
    o.pole = a.pole.map(|p| [p.0, p.1]);
    o.pole_weight = a.pole_weight;
    o.x = Axis::parse(&a.x).map_err(|e| e.to_string())?;
    o.y = Axis::parse(&a.y).map_err(|e| e.to_string())?;
    o.z = Axis::parse(&a.z).map_err(|e| e.to_string())?;
    o.max_iter = a.max_iter;
    o.reach_tol = a.reach_tol;
    o.k = a.k;
    o.trajectory = a.trajectory;
    o.threads = a.threads;
    o.progress = !a.no_progress;
    Ok(o)
}

fn plot_grid(py: Python<'_>, out: &std::path::Path) -> PyResult<()> {
    py.import("memmo.plots")?.call_method1("plot_grid", (out.to_path_buf(),))?;
    Ok(())
}

fn summary_json(r: &GridReport) -> Result<Value, String> {
    let text = std::fs::read_to_string(r.out.join("summary.json")).map_err(|e| e.to_string())?;
    serde_json::from_str(&text).map_err(|e| e.to_string())
}

/// Runs `memmo grid`; returns the text to print.
pub fn run_grid_cli(py: Python<'_>, a: GridArgs) -> Result<String, String> {
    let o = grid_options(&a)?;
    let r = py.detach(|| grid_run(&o)).map_err(|e| e.to_string())?;
    if !a.no_plot {
        plot_grid(py, &r.out).map_err(|e| format!("grid.png: {e}"))?;
    }
    Ok(if a.json { summary_json(&r)?.to_string() } else { summary_table(&r) })
}

/// `run_grid(library, out, pole=None, x="0.65", y="0.1:0.5:21", z="-0.2:0.2:21", max_iter=100,
/// reach_tol=0.05, k=1, threads=None, plot=True, progress=False, pole_weight=None,
/// trajectory="optimized")`: the convergence grid of thesis Fig. 7.3; returns the summary dict
/// (also written to `out/summary.json`). `trajectory`: the memory's stored trajectory,
/// `"optimized"` (where the library has one) or `"planned"`.
#[pyfunction]
#[pyo3(signature = (library, out, pole=None, x="0.65".to_string(), y="0.1:0.5:21".to_string(), z="-0.2:0.2:21".to_string(), max_iter=100, reach_tol=0.05, k=1, threads=None, plot=true, progress=false, pole_weight=None, trajectory="optimized".to_string()))]
#[allow(clippy::too_many_arguments)]
fn run_grid<'py>(
    py: Python<'py>,
    library: PathBuf,
    out: PathBuf,
    pole: Option<(f64, f64)>,
    x: String,
    y: String,
    z: String,
    max_iter: usize,
    reach_tol: f64,
    k: usize,
    threads: Option<usize>,
    plot: bool,
    progress: bool,
    pole_weight: Option<f64>,
    trajectory: String,
) -> PyResult<Bound<'py, PyAny>> {
    let trajectory = parse_stored(&trajectory).map_err(|e| PyValueError::new_err(format!("trajectory: {e}")))?;
    let a =
        GridArgs { library, pole, pole_weight, x, y, z, max_iter, reach_tol, k, trajectory, threads, out, no_plot: !plot, no_progress: !progress, json: true };
    let o = grid_options(&a).map_err(PyValueError::new_err)?;
    let r = py.detach(|| grid_run(&o)).map_err(|e| PyValueError::new_err(e.to_string()))?;
    if plot {
        plot_grid(py, &r.out)?;
    }
    json_to_py(py, &summary_json(&r).map_err(PyOSError::new_err)?)
}

/// Registers the classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTaskIndex>()?;
    m.add_class::<PyLibrary>()?;
    m.add_class::<PyMemory>()?;
    m.add_class::<PyMemoryResult>()?;
    m.add_function(wrap_pyfunction!(run_grid, m)?)?;
    Ok(())
}
