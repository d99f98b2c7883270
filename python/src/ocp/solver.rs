//! The FDDP solver.

use super::*;
use crate::convert::{arr1, arr2};
use memmo_mpc as mpc;
use nalgebra::DVector;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyList;

struct PyCallback(Py<PyAny>);

impl mpc::Callback for PyCallback {
    fn call(&mut self, s: &mpc::SolverFDDP) {
        Python::attach(|py| {
            let info = pyo3::types::PyDict::new(py);
            let fill = || -> PyResult<()> {
                info.set_item("iter", s.iter)?;
                info.set_item("cost", s.cost)?;
                info.set_item("stop", s.stop)?;
                info.set_item("grad", s.d[0].abs())?;
                info.set_item("preg", s.preg)?;
                info.set_item("step", s.steplength)?;
                info.set_item("ffeas", s.ffeas)?;
                info.set_item("is_feasible", s.is_feasible)?;
                Ok(())
            };
            if let Err(e) = fill().and_then(|_| self.0.call1(py, (info,)).map(|_| ())) {
                e.print(py);
            }
        });
    }
}

/// The FDDP solver. Its problem is shared: other solvers may solve it too, and a change made to
/// the problem (x0, a model, a reference) is seen by the next call of each.
#[pyclass(name = "SolverFDDP", module = "memmo")]
pub struct PySolver {
    pub inner: mpc::SolverFDDP,
    verbose: bool,
    pub problem: Py<PyProblem>,
    /// Warm-start buffers reused across calls (an MPC loop passes a new one every iteration).
    warm: (Vec<DVector<f64>>, Vec<DVector<f64>>),
}

impl PySolver {
    /// Runs `f` with the problem lent to the solver.
    fn lent<R>(&mut self, py: Python<'_>, f: impl FnOnce(&mut mpc::SolverFDDP) -> PyResult<R>) -> PyResult<R> {
        lend(py, &self.problem, &mut self.inner, f)
    }
}

#[pymethods]
impl PySolver {
    #[new]
    fn new(problem: Bound<'_, PyProblem>) -> PyResult<Self> {
        let inner = mpc::SolverFDDP::new_shared(problem.borrow().slot.as_ref().ok_or_else(problem_busy)?);
        Ok(PySolver { inner, verbose: false, problem: problem.unbind(), warm: Default::default() })
    }
    /// Solves from a warm start; returns True on convergence.
    #[pyo3(signature = (init_xs=None, init_us=None, maxiter=100, is_feasible=false, init_reg=None))]
    fn solve(
        &mut self,
        py: Python<'_>,
        init_xs: Option<&Bound<'_, PyAny>>,
        init_us: Option<&Bound<'_, PyAny>>,
        maxiter: usize,
        is_feasible: bool,
        init_reg: Option<f64>,
    ) -> PyResult<bool> {
        if self.verbose {
            self.inner.set_callbacks(vec![Box::new(mpc::CallbackVerbose::default())]);
        }
        let warm = &mut self.warm;
        lend(py, &self.problem, &mut self.inner, |solver| {
            let t = solver.horizon();
            let nx = solver.problem.nx();
            let nus: Vec<usize> = solver.problem.running_models().iter().map(|m| m.nu()).collect();
            let (mut wx, mut wu) = std::mem::take(warm);
            let (init_xs, init_us) = (non_empty(init_xs), non_empty(init_us));
            let filled = (|| -> PyResult<()> {
                if let Some(x) = init_xs {
                    traj_into(x, "init_xs", &vec![nx; t + 1], &mut wx)?;
                }
                if let Some(u) = init_us {
                    traj_into(u, "init_us", &nus, &mut wu)?;
                }
                Ok(())
            })();
            if let Err(e) = filled {
                *warm = (wx, wu);
                return Err(e);
            }
            let (xs, us) = (init_xs.map(|_| wx.as_slice()), init_us.map(|_| wu.as_slice()));
            let r = py.detach(|| solver.solve(xs, us, maxiter, is_feasible, init_reg)).pyr();
            *warm = (wx, wu);
            r
        })
    }
    /// One FDDP iteration (MPC mode) from a warm start.
    fn solve_one_iteration(&mut self, py: Python<'_>, init_xs: &Bound<'_, PyAny>, init_us: &Bound<'_, PyAny>) -> PyResult<bool> {
        self.solve(py, Some(init_xs), Some(init_us), 1, false, None)
    }
    /// Prints a table per iteration when True.
    #[getter]
    fn verbose(&self) -> bool {
        self.verbose
    }
    #[setter]
    fn set_verbose(&mut self, v: bool) {
        self.verbose = v;
        if !v {
            self.inner.set_callbacks(vec![]);
        }
    }
    /// Python callables called after each iteration with a dict (iter, cost, stop, grad, preg,
    /// step, ffeas, is_feasible).
    fn set_callbacks(&mut self, callbacks: Vec<Py<PyAny>>) {
        self.inner.set_callbacks(callbacks.into_iter().map(|c| Box::new(PyCallback(c)) as Box<dyn mpc::Callback>).collect());
    }
    #[getter]
    fn problem(&self, py: Python<'_>) -> Py<PyProblem> {
        self.problem.clone_ref(py)
    }
    #[getter]
    fn xs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        traj_out(py, &self.inner.xs)
    }
    #[getter]
    fn us<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        traj_out(py, &self.inner.us)
    }
    #[getter]
    fn fs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        traj_out(py, &self.inner.fs)
    }
    #[getter]
    fn k<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        traj_out(py, &self.inner.k)
    }
    #[getter(K)]
    fn kk<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        mats_out(py, &self.inner.kk)
    }
    #[getter(Vx)]
    fn vx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        traj_out(py, &self.inner.vx)
    }
    #[getter(Vxx)]
    fn vxx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        mats_out(py, &self.inner.vxx)
    }
    #[getter(Qu)]
    fn qu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        traj_out(py, &self.inner.qu)
    }
    #[getter]
    fn cost(&self) -> f64 {
        self.inner.cost
    }
    #[getter]
    fn stop(&self) -> f64 {
        self.inner.stop
    }
    #[getter]
    fn iter(&self) -> usize {
        self.inner.iter
    }
    #[getter]
    fn ffeas(&self) -> f64 {
        self.inner.ffeas
    }
    #[getter]
    fn is_feasible(&self) -> bool {
        self.inner.is_feasible
    }
    #[getter]
    fn step_length(&self) -> f64 {
        self.inner.steplength
    }
    #[getter]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, &self.inner.d)
    }
    #[getter]
    fn preg(&self) -> f64 {
        self.inner.preg
    }
    /// Stop trial rollouts of a feasible iterate once their partial cost proves the step
    /// rejected (the same iterates; True by default).
    #[getter]
    fn early_rejection(&self) -> bool {
        self.inner.early_rejection
    }
    #[setter]
    fn set_early_rejection(&mut self, v: bool) {
        self.inner.early_rejection = v;
    }
    /// Trial rollouts the last solve stopped early.
    #[getter]
    fn early_rejections(&self) -> usize {
        self.inner.early_rejections
    }
    #[getter]
    fn th_stop(&self) -> f64 {
        self.inner.th_stop
    }
    #[setter]
    fn set_th_stop(&mut self, v: f64) -> PyResult<()> {
        if !(v > 0.0) {
            return Err(PyValueError::new_err("th_stop must be positive"));
        }
        self.inner.th_stop = v;
        Ok(())
    }
    #[getter]
    fn th_acceptstep(&self) -> f64 {
        self.inner.th_acceptstep
    }
    #[setter]
    fn set_th_acceptstep(&mut self, v: f64) {
        self.inner.th_acceptstep = v;
    }
    #[getter]
    fn reg_min(&self) -> f64 {
        self.inner.reg_min
    }
    #[getter]
    fn reg_max(&self) -> f64 {
        self.inner.reg_max
    }
    #[getter]
    fn alphas(&self) -> Vec<f64> {
        self.inner.alphas.clone()
    }
    /// The line search's step lengths, tried in order (Crocoddyl's `alphas`; each in (0, 1]).
    #[setter]
    fn set_alphas(&mut self, alphas: Vec<f64>) -> PyResult<()> {
        if alphas.is_empty() || alphas.iter().any(|a| !(*a > 0.0 && *a <= 1.0)) {
            return Err(PyValueError::new_err(format!("alphas must be a non-empty list of step lengths in (0, 1], got {alphas:?}")));
        }
        self.inner.alphas = alphas;
        Ok(())
    }
    /// Sets the candidate iterate.
    #[pyo3(signature = (xs, us, is_feasible=false))]
    fn set_candidate(&mut self, py: Python<'_>, xs: &Bound<'_, PyAny>, us: &Bound<'_, PyAny>, is_feasible: bool) -> PyResult<()> {
        self.lent(py, |s| {
            let nx = s.problem.nx();
            let nus: Vec<usize> = s.problem.running_models().iter().map(|m| m.nu()).collect();
            let xs = traj_arg(xs, "xs", &vec![nx; s.horizon() + 1])?;
            let us = traj_arg(us, "us", &nus)?;
            s.set_candidate(&xs, &us, is_feasible).pyr()
        })
    }
    /// Derivatives at the candidate (first call also runs calc) and gaps.
    fn calc_diff(&mut self, py: Python<'_>) -> PyResult<f64> {
        self.lent(py, |s| s.calc_diff().pyr())
    }
    /// The Riccati backward pass.
    fn backward_pass(&mut self, py: Python<'_>) -> PyResult<()> {
        self.lent(py, |s| s.backward_pass().pyr())
    }
    /// The forward pass for a step length.
    fn forward_pass(&mut self, py: Python<'_>, steplength: f64) -> PyResult<()> {
        self.lent(py, |s| s.forward_pass(steplength).pyr())
    }
    /// `du_0/dx_0 = -K_0`.
    fn riccati_gain<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.riccati_gain())
    }
    /// `du_0/dr*` of the named frame-translation cost (nu x 3), at the current iterate.
    fn target_sensitivity<'py>(&mut self, py: Python<'py>, cost_name: &str) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let k = self.lent(py, |s| s.target_sensitivity(cost_name).pyr())?;
        arr2(py, &k)
    }
}
