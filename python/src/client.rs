//! Python client of the memory server (`memmo.MemoryClient`, a tonic client on a private tokio
//! runtime, so no grpcio is needed), its errors (`memmo.MemoryServiceError`) and Alg. 3's
//! acceptance rule (`memmo.accept_memory_proposal`).

use crate::convert::{json_text_to_py as json_to_py, rows_arg, vec_arg};
use crate::memory::rows;
use crate::ocp::PySolver;
use memmo_memory::accept::{Decision, MemoryAcceptance};
use memmo_memory::MemoryError;
use memmo_memory_server::client::{BlockingMemoryClient, ClientError, RemoteQuery, RemoteResult};
use memmo_memory_server::metrics::code_name;
use memmo_memory_server::proto as pb;
use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyException, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::sync::Arc;
use std::time::Duration;

pyo3::create_exception!(
    memmo,
    MemoryServiceError,
    PyException,
    "An error status from the memory server. Attributes: `code` (the gRPC status name, e.g. \
     'RESOURCE_EXHAUSTED', 'INVALID_ARGUMENT', 'NOT_FOUND', 'DEADLINE_EXCEEDED', 'UNAVAILABLE'), \
     `code_value` (its number) and `message`."
);

fn client_err(py: Python<'_>, e: ClientError) -> PyErr {
    let code = e.code();
    let message = e.message();
    let err = MemoryServiceError::new_err(format!("{}: {message}", code_name(code)));
    let v = err.value(py);
    // Setting attributes on a fresh exception instance cannot fail in practice; if it did, the
    // exception still carries the code in its text.
    let _ = v.setattr("code", code_name(code));
    let _ = v.setattr("code_value", code as i32);
    let _ = v.setattr("message", message);
    err
}

/// A float vector without the finiteness check (the server is the judge of its input, and
/// answers INVALID_ARGUMENT with a message).
fn raw_vec(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let np = obj.py().import("numpy")?;
    let arr =
        np.call_method1("asarray", (obj, np.getattr("float64")?)).map_err(|e| PyValueError::new_err(format!("{name}: expected an array of numbers: {e}")))?;
    let nd: usize = arr.getattr("ndim")?.extract()?;
    if nd != 1 {
        return Err(PyValueError::new_err(format!("{name} must be a 1-D array, got {nd} dimensions")));
    }
    let a: numpy::PyReadonlyArray1<f64> = arr.call_method0("copy")?.extract()?;
    Ok(a.as_array().to_vec())
}

/// A `dim x knots` matrix as a `(knots, dim)` array: the column-major values are already the
/// row-major rows.
fn knot_rows<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_slice(py, m.as_slice()).reshape([m.ncols(), m.nrows()])
}

/// The memory server's answer: numpy `xs` (T + 1, nx), `us` (T, nu) and scalars.
#[pyclass(name = "MemoryServerResult", module = "memmo", get_all, frozen)]
pub struct PyRemoteResult {
    /// States (T + 1, nx); `xs[0]` is the x0 sent.
    xs: Py<PyArray2<f64>>,
    /// Controls (T, nu).
    us: Py<PyArray2<f64>>,
    /// Cost under the library's OCP.
    cost: f64,
    /// Task id of the winning neighbour.
    neighbour: u64,
    /// Its key distance.
    distance: f64,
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
    /// Seconds: lookup_s, refine_s, total_s (the memory's), queue_s, server_s, rpc_s.
    timings: Py<PyDict>,
    /// Library that answered.
    library: String,
    /// Its generation (1 at start, +1 per reload).
    generation: u64,
    /// The hand target in the world frame.
    target_world: Py<PyArray1<f64>>,
    /// The neighbour's task key.
    neighbour_theta: Py<PyArray1<f64>>,
    /// With diagnostics=True: world hand position at the last state.
    final_hand: Option<Py<PyArray1<f64>>>,
    /// With diagnostics=True: smallest forearm-pole clearance along xs.
    min_clearance: Option<f64>,
}

#[pymethods]
impl PyRemoteResult {
    fn __repr__(&self) -> String {
        format!(
            "MemoryServerResult(library='{}', neighbour={}, distance={:.4}, cost={:.6}, iterations={}, converged={})",
            self.library, self.neighbour, self.distance, self.cost, self.iterations, self.converged
        )
    }
}

fn result_py(py: Python<'_>, r: &RemoteResult) -> PyResult<PyRemoteResult> {
    let t = PyDict::new(py);
    t.set_item("lookup_s", r.timings.memory.lookup_s)?;
    t.set_item("refine_s", r.timings.memory.refine_s)?;
    t.set_item("total_s", r.timings.memory.total_s)?;
    t.set_item("queue_s", r.timings.queue_s)?;
    t.set_item("server_s", r.timings.server_s)?;
    t.set_item("rpc_s", r.timings.rpc_s)?;
    Ok(PyRemoteResult {
        xs: knot_rows(py, &r.xs)?.unbind(),
        us: knot_rows(py, &r.us)?.unbind(),
        cost: r.cost,
        neighbour: r.neighbour,
        distance: r.distance,
        iterations: r.iterations,
        converged: r.converged,
        stop: r.stop,
        ffeas: r.ffeas,
        candidates: r.candidates.iter().map(|c| (c.id, c.distance, c.cost)).collect(),
        timings: t.unbind(),
        library: r.library.clone(),
        generation: r.generation,
        target_world: PyArray1::from_slice(py, &r.target_world).unbind(),
        neighbour_theta: PyArray1::from_slice(py, &r.neighbour_theta).unbind(),
        final_hand: r.final_hand.map(|h| PyArray1::from_slice(py, &h).unbind()),
        min_clearance: r.min_clearance,
    })
}

fn health_dict<'py>(py: Python<'py>, h: &pb::HealthResponse) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let status = pb::health_response::Status::try_from(h.status).map(|s| s.as_str_name()).unwrap_or("UNKNOWN");
    d.set_item("status", status)?;
    d.set_item("libraries", h.libraries)?;
    d.set_item("workers", h.workers)?;
    d.set_item("busy_workers", h.busy_workers)?;
    d.set_item("queue_depth", h.queue_depth)?;
    d.set_item("queue_capacity", h.queue_capacity)?;
    d.set_item("uptime_s", h.uptime_s)?;
    Ok(d)
}

fn info_dict<'py>(py: Python<'py>, i: &pb::InfoResponse) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("version", &i.version)?;
    d.set_item("default_library", &i.default_library)?;
    let libs = PyList::empty(py);
    for l in &i.libraries {
        let e = PyDict::new(py);
        e.set_item("name", &l.name)?;
        e.set_item("path", &l.path)?;
        e.set_item("model", &l.model)?;
        e.set_item("ocp", &l.ocp)?;
        e.set_item("nx", l.nx)?;
        e.set_item("nu", l.nu)?;
        e.set_item("theta_dim", l.theta_dim)?;
        e.set_item("T", l.horizon)?;
        e.set_item("dt", l.dt)?;
        e.set_item("trajectories", l.trajectories)?;
        e.set_item("generation", l.generation)?;
        e.set_item("loaded_unix_s", l.loaded_unix_s)?;
        e.set_item("meta", json_to_py(py, &l.meta_json)?)?;
        e.set_item("x0", PyArray1::from_slice(py, &l.x0))?;
        libs.append(e)?;
    }
    d.set_item("libraries", libs)?;
    d.set_item("workers", i.workers)?;
    d.set_item("queue_capacity", i.queue_capacity)?;
    d.set_item("max_k", i.max_k)?;
    d.set_item("max_refine_iters", i.max_refine_iters)?;
    d.set_item("max_message_bytes", i.max_message_bytes)?;
    Ok(d)
}

/// A client of `memory-server`: `MemoryClient("127.0.0.1:50051")`, then `health()`, `info()`,
/// `query(target, x0=None, k=1, refine_iters=2, library=None, deadline=None, diagnostics=False)`
/// and `reload(library=None, path=None)`. Server errors raise `MemoryServiceError` with the
/// gRPC status in `.code`. Calls release the GIL and may come from several threads at once.
#[pyclass(name = "MemoryClient", module = "memmo", frozen)]
pub struct PyMemoryClient {
    inner: Arc<BlockingMemoryClient>,
}

#[pymethods]
impl PyMemoryClient {
    /// Connects (raises `MemoryServiceError` with code UNAVAILABLE when nothing listens).
    /// `token` (or `token_file`, its first line): the server's shared secret (`--token-file`),
    /// sent with every call; `timeout`: the deadline of calls without their own, in seconds.
    #[new]
    #[pyo3(signature = (address, token=None, token_file=None, timeout=None))]
    fn new(py: Python<'_>, address: String, token: Option<String>, token_file: Option<std::path::PathBuf>, timeout: Option<f64>) -> PyResult<Self> {
        let mut opts = memmo_memory_server::client::ClientOptions::default();
        use memmo_memory_server::auth::Token;
        opts.token = match (token, token_file) {
            (Some(_), Some(_)) => return Err(PyValueError::new_err("pass token or token_file, not both")),
            (Some(t), None) => Some(Token::new(&t).map_err(|e| PyValueError::new_err(format!("token: {e}")))?),
            (None, Some(f)) => Some(Token::from_file(&f).map_err(|e| PyValueError::new_err(e.to_string()))?),
            (None, None) => None,
        };
        if let Some(t) = timeout {
            if !(t > 0.0 && t.is_finite()) {
                return Err(PyValueError::new_err(format!("timeout must be a positive number of seconds, got {t}")));
            }
            opts.timeout = std::time::Duration::from_secs_f64(t);
        }
        let c = py.detach(|| BlockingMemoryClient::connect_with(&address, &opts)).map_err(|e| client_err(py, e))?;
        Ok(Self { inner: Arc::new(c) })
    }

    /// The server address.
    #[getter]
    fn address(&self) -> String {
        self.inner.addr().to_string()
    }

    /// Liveness and load: a dict with `status` ('SERVING' or 'NOT_SERVING' while draining),
    /// `libraries`, `workers`, `busy_workers`, `queue_depth`, `queue_capacity`, `uptime_s`.
    fn health<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.clone();
        let h = py.detach(move || c.health()).map_err(|e| client_err(py, e))?;
        health_dict(py, &h)
    }

    /// The libraries (name, path, model, dimensions, generation, metadata, x0) and the
    /// server's limits.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.clone();
        let i = py.detach(move || c.info()).map_err(|e| client_err(py, e))?;
        info_dict(py, &i)
    }

    /// The nearest library trajectories refined by `refine_iters` FDDP iterations from `x0`
    /// (default: the library's initial state); the best of `k`. `deadline` in seconds. `pole`:
    /// the current pole axis for a library over a pole range (appended to the key).
    #[pyo3(signature = (target, x0=None, k=1, refine_iters=2, library=None, deadline=None, diagnostics=false, pole=None))]
    #[allow(clippy::too_many_arguments)]
    fn query(
        &self,
        py: Python<'_>,
        target: &Bound<'_, PyAny>,
        x0: Option<&Bound<'_, PyAny>>,
        k: usize,
        refine_iters: usize,
        library: Option<String>,
        deadline: Option<f64>,
        diagnostics: bool,
        pole: Option<(f64, f64)>,
    ) -> PyResult<PyRemoteResult> {
        let deadline = match deadline {
            Some(d) if d.is_finite() && d > 0.0 && d < 1e6 => Some(Duration::from_secs_f64(d)),
            Some(d) => return Err(PyValueError::new_err(format!("deadline must be a positive number of seconds, got {d}"))),
            None => None,
        };
        let mut target = raw_vec(target, "target")?;
        target.extend(pole.iter().flat_map(|p| [p.0, p.1]));
        let q = RemoteQuery { library, target, x0: x0.map(|x| raw_vec(x, "x0")).transpose()?, k, refine_iters, deadline, diagnostics };
        let c = self.inner.clone();
        let r = py.detach(move || c.query(&q)).map_err(|e| client_err(py, e))?;
        result_py(py, &r)
    }

    /// Swaps a library file in on the server (`path` None: reload its current file). A file
    /// that does not load raises (INVALID_ARGUMENT or NOT_FOUND) and the old library stays.
    #[pyo3(signature = (library=None, path=None))]
    fn reload<'py>(&self, py: Python<'py>, library: Option<String>, path: Option<String>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.clone();
        let r = py.detach(move || c.reload(library.as_deref(), path.as_deref())).map_err(|e| client_err(py, e))?;
        let d = PyDict::new(py);
        d.set_item("library", r.library)?;
        d.set_item("path", r.path)?;
        d.set_item("generation", r.generation)?;
        d.set_item("trajectories", r.trajectories)?;
        d.set_item("load_s", r.load_s)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("MemoryClient('{}')", self.inner.addr())
    }
}

/// Alg. 3's decision: `accepted`, `memory_cost`, `current_cost`, and the warm start to solve
/// from (`xs`, `us`, first state measured).
#[pyclass(name = "MemoryAcceptanceDecision", module = "memmo", get_all, frozen)]
pub struct PyDecision {
    /// Whether the memory's proposal is taken.
    accepted: bool,
    /// Cost of the proposal under the current OCP.
    memory_cost: f64,
    /// Cost of the shifted current solution under the current OCP.
    current_cost: f64,
    /// The chosen warm start's states (T + 1, nx).
    xs: Py<PyArray2<f64>>,
    /// The chosen warm start's controls (T, nu).
    us: Py<PyArray2<f64>>,
}

#[pymethods]
impl PyDecision {
    fn __repr__(&self) -> String {
        format!(
            "MemoryAcceptanceDecision(accepted={}, memory_cost={:.6}, current_cost={:.6})",
            if self.accepted { "True" } else { "False" },
            self.memory_cost,
            self.current_cost
        )
    }
}

fn proposal_arg(p: &Bound<'_, PyAny>) -> PyResult<(Vec<DVector<f64>>, Vec<DVector<f64>>)> {
    if let Ok(t) = p.cast::<PyTuple>() {
        if t.len() == 2 {
            return Ok((rows_arg(&t.get_item(0)?, "proposal xs", None)?, rows_arg(&t.get_item(1)?, "proposal us", None)?));
        }
    }
    match (p.getattr("xs"), p.getattr("us")) {
        (Ok(xs), Ok(us)) => Ok((rows_arg(&xs, "proposal.xs", None)?, rows_arg(&us, "proposal.us", None)?)),
        _ => Err(PyTypeError::new_err("proposal must have .xs and .us (e.g. a MemoryServerResult) or be a tuple (xs, us)")),
    }
}

fn accept_err(e: MemoryError) -> PyErr {
    match e {
        MemoryError::Ocp(m) => crate::ocp::mpc_err(m),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// Alg. 3, lines 15-23: compares the memory's proposal with the shifted current solution under
/// the current OCP and returns the warm start to take. `solver` is the MPC's `SolverFDDP`
/// (its problem's `x0` must already be the measured state; the current solution defaults to
/// `solver.xs` / `solver.us`), or a `ShootingProblem` (then pass `xs` and `us`). `proposal`:
/// a `MemoryServerResult`, a `MemoryResult` or a tuple `(xs, us)`.
#[pyfunction]
#[pyo3(signature = (solver, proposal, xs=None, us=None))]
fn accept_memory_proposal(
    py: Python<'_>,
    solver: &Bound<'_, PyAny>,
    proposal: &Bound<'_, PyAny>,
    xs: Option<&Bound<'_, PyAny>>,
    us: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyDecision> {
    let (pxs, pus) = proposal_arg(proposal)?;
    let cur_xs = xs.map(|x| rows_arg(x, "xs", None)).transpose()?;
    let cur_us = us.map(|u| rows_arg(u, "us", None)).transpose()?;
    let mut acc = MemoryAcceptance::new();
    let d: Decision = if let Ok(s) = solver.cast::<PySolver>() {
        let mut s = s.try_borrow_mut().map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("the solver is busy"))?;
        let s = &mut *s;
        crate::ocp::lend(py, &s.problem, &mut s.inner, |inner| {
            let cx = cur_xs.unwrap_or_else(|| inner.xs.clone());
            let cu = cur_us.unwrap_or_else(|| inner.us.clone());
            acc.decide(&mut inner.problem, &cx, &cu, &pxs, &pus).map_err(accept_err)
        })?
    } else if solver.hasattr("calc")? && solver.hasattr("x0")? {
        let (Some(cx), Some(cu)) = (cur_xs, cur_us) else {
            return Err(PyValueError::new_err("with a ShootingProblem, pass the current solution as xs= and us="));
        };
        let x0 = DVector::from_vec(vec_arg(&solver.getattr("x0")?, "problem.x0", None)?);
        let x_dims: Vec<usize> = cx.iter().map(|x| x.len()).collect();
        let u_dims: Vec<usize> = cu.iter().map(|u| u.len()).collect();
        let mut py_err: Option<PyErr> = None;
        let cost = |xs: &[DVector<f64>], us: &[DVector<f64>]| -> memmo_memory::Result<f64> {
            let call = || -> PyResult<f64> { solver.call_method1("calc", (rows(py, xs)?, rows(py, us)?))?.extract() };
            call().map_err(|e| {
                let msg = e.to_string();
                py_err = Some(e);
                MemoryError::InvalidArgument(msg)
            })
        };
        let r = acc.decide_with(&x0, &x_dims, &u_dims, cost, &cx, &cu, &pxs, &pus);
        match (r, py_err) {
            (Ok(d), _) => d,
            (Err(_), Some(e)) => return Err(e),
            (Err(e), None) => return Err(accept_err(e)),
        }
    } else {
        return Err(PyTypeError::new_err("solver must be a SolverFDDP or a ShootingProblem"));
    };
    let (wx, wu) = acc.warm_start();
    Ok(PyDecision { accepted: d.accepted, memory_cost: d.memory_cost, current_cost: d.current_cost, xs: rows(py, wx)?.unbind(), us: rows(py, wu)?.unbind() })
}

/// Registers the client, its error and result classes, and the acceptance helper.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MemoryServiceError", m.py().get_type::<MemoryServiceError>())?;
    m.add_class::<PyMemoryClient>()?;
    m.add_class::<PyRemoteResult>()?;
    m.add_class::<PyDecision>()?;
    m.add_function(wrap_pyfunction!(accept_memory_proposal, m)?)?;
    Ok(())
}

/// `memmo query --server ADDR ...`: the same JSON as the in-process query, answered by the
/// server (plus `server`, `generation` and the server-side timings).
pub fn run_remote_query(server: &str, a: &crate::memory::QueryArgs, target: Vec<f64>, x0: Option<Vec<f64>>) -> Result<String, String> {
    use serde_json::{json, Value};
    let c = BlockingMemoryClient::connect(server).map_err(|e| e.to_string())?;
    let q =
        RemoteQuery { library: a.library_name.clone(), target: target.clone(), x0, k: a.k, refine_iters: a.refine_iters, deadline: None, diagnostics: true };
    let r = c.query(&q).map_err(|e| e.to_string())?;
    let info = c.info().map_err(|e| e.to_string())?;
    let lib = info.libraries.iter().find(|l| l.name == r.library);
    let finite = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    let final_hand_distance = match (r.final_hand, r.target_world.as_slice()) {
        (Some(h), [x, y, z]) => json!(((h[0] - x).powi(2) + (h[1] - y).powi(2) + (h[2] - z).powi(2)).sqrt()),
        _ => Value::Null,
    };
    let mut out = json!({
        "library": r.library, "server": server, "generation": r.generation, "model": lib.map(|l| l.model.clone()),
        "target": target, "target_world": r.target_world, "k": a.k, "refine_iters": a.refine_iters,
        "neighbour": r.neighbour, "distance": r.distance, "neighbour_theta": r.neighbour_theta,
        "cost": r.cost, "iterations": r.iterations, "converged": r.converged,
        "stop": finite(r.stop), "ffeas": finite(r.ffeas),
        "final_hand": r.final_hand, "final_hand_distance": final_hand_distance, "min_clearance": r.min_clearance.map(finite),
        "candidates": r.candidates.iter().map(|c| json!({"id": c.id, "distance": c.distance, "cost": c.cost})).collect::<Vec<_>>(),
        "xs_shape": [r.xs.ncols(), r.xs.nrows()], "us_shape": [r.us.ncols(), r.us.nrows()],
        "timings": {
            "lookup_s": r.timings.memory.lookup_s, "refine_s": r.timings.memory.refine_s, "total_s": r.timings.memory.total_s,
            "queue_s": r.timings.queue_s, "server_s": r.timings.server_s, "rpc_s": r.timings.rpc_s,
        },
    });
    if a.full {
        let knots = |m: &DMatrix<f64>| Value::Array(m.column_iter().map(|c| json!(c.iter().collect::<Vec<_>>())).collect());
        out["xs"] = knots(&r.xs);
        out["us"] = knots(&r.us);
    }
    Ok(out.to_string())
}
