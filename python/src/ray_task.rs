//! One library task as a Python call, for `memmo build-library --ray` (`memmo.ray_bridge`):
//! a Ray task cannot hold a worker process's pipe, so it runs the worker's own loop
//! ([`memmo_library_builder::worker_loop`], the same per-task code as `python -m memmo.worker`)
//! over one task line and returns the frame the worker would have written.

use crate::library::{worker_planner, Runner};
use memmo_datasets::TrajectoryRecord;
use memmo_library_builder::{Task, TaskResult, WorkerConfig};
use memmo_planner::ompl::OmplPlanner;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

/// `_LibraryTask(config)`: the planner of a worker configuration (the JSON line a worker
/// reads first). `run(id, theta)` plans task `id` and returns its frame; `failed(id, theta,
/// status)` is the frame of a task that could not run (its Ray workers kept dying).
#[pyclass(name = "_LibraryTask", unsendable)]
pub struct LibraryTask {
    // taken out while a task runs (the runner borrows the interpreter for that call)
    planner: Option<OmplPlanner>,
    x0: Vec<f64>,
}

#[pymethods]
impl LibraryTask {
    #[new]
    fn new(py: Python<'_>, config: &str) -> PyResult<Self> {
        let cfg: WorkerConfig = serde_json::from_str(config.trim()).map_err(|e| PyValueError::new_err(format!("worker configuration: {e}")))?;
        let (planner, x0) = worker_planner(py, &cfg)?;
        Ok(LibraryTask { planner: Some(planner), x0 })
    }

    fn run<'py>(&mut self, py: Python<'py>, id: u64, theta: Vec<f64>) -> PyResult<Bound<'py, PyBytes>> {
        let task = Task::from_key(&theta).ok_or_else(|| PyValueError::new_err(format!("task {id}: a task key has 3 or 5 entries, got {}", theta.len())))?;
        let planner = self.planner.take().ok_or_else(|| PyRuntimeError::new_err("a task of this runner is already running"))?;
        let mut runner = Runner { py, planner, x0: self.x0.clone() };
        let line = memmo_library_builder::worker::task_line(id, &task);
        let mut out: Vec<u8> = Vec::new();
        let r = memmo_library_builder::worker_loop(&mut line.as_bytes(), &mut out, &mut runner);
        self.planner = Some(runner.planner);
        match r {
            Ok(1) => Ok(PyBytes::new(py, &out)),
            Ok(k) => Err(PyRuntimeError::new_err(format!("task {id}: {k} frames"))),
            Err(memmo_library_builder::BuildError::Interrupted) => Err(pyo3::exceptions::PyKeyboardInterrupt::new_err("interrupted")),
            Err(e) => Err(PyRuntimeError::new_err(format!("task {id}: {e}"))),
        }
    }

    fn failed<'py>(&self, py: Python<'py>, id: u64, theta: Vec<f64>, status: &str) -> Bound<'py, PyBytes> {
        let r =
            TaskResult { record: TrajectoryRecord::failed(id, theta, self.x0.clone(), status.to_string()), t_task: 0.0, rng_exact: false, base_residual: 0.0 };
        PyBytes::new(py, &memmo_library_builder::codec::encode(&r))
    }
}

/// Registers the class.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<LibraryTask>()
}
