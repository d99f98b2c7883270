//! The shooting problem, shared by the solvers that solve it.

use super::*;
use crate::convert::{dvec, vec_arg};
use memmo_mpc as mpc;
use numpy::PyArray1;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyList;

/// A shooting problem. Several solvers may solve it (Crocoddyl's shared problem): each call of
/// a solver lends the problem to it for the call, so every solver sees its current `x0`, models
/// and references.
#[pyclass(name = "ShootingProblem", module = "memmo")]
pub struct PyProblem {
    /// `None` while a solver has it (a solve running with the GIL released).
    pub(super) slot: Option<mpc::ShootingProblem>,
}

pub(super) fn problem_busy() -> PyErr {
    PyRuntimeError::new_err("the problem is being solved by a solver")
}

impl PyProblem {
    fn with<R>(&mut self, _py: Python<'_>, f: impl FnOnce(&mut mpc::ShootingProblem) -> PyResult<R>) -> PyResult<R> {
        f(self.slot.as_mut().ok_or_else(problem_busy)?)
    }
}

/// Runs `f` on `solver` with `problem` lent to it (moved in for the call, given back after it,
/// also when `f` fails).
pub(crate) fn lend<R>(
    py: Python<'_>,
    problem: &Py<PyProblem>,
    solver: &mut mpc::SolverFDDP,
    f: impl FnOnce(&mut mpc::SolverFDDP) -> PyResult<R>,
) -> PyResult<R> {
    let pb = problem.bind(py);
    let mut p = pb.try_borrow_mut().map_err(|_| problem_busy())?.slot.take().ok_or_else(problem_busy)?;
    solver.swap_problem(&mut p);
    let r = f(solver);
    std::mem::swap(&mut solver.problem, &mut p);
    pb.borrow_mut().slot = Some(p);
    r
}

#[pymethods]
impl PyProblem {
    #[new]
    fn new(x0: &Bound<'_, PyAny>, running_models: Vec<PyRef<'_, PyIam>>, terminal_model: PyRef<'_, PyIam>) -> PyResult<Self> {
        let nx = terminal_model.inner.nx();
        let x0 = vec_arg(x0, "x0", Some(nx))?;
        let running = running_models.iter().map(|m| m.inner.clone()).collect();
        Ok(Self { slot: Some(mpc::ShootingProblem::new(&x0, running, terminal_model.inner.clone()).pyr()?) })
    }
    /// Horizon length.
    #[getter(T)]
    fn horizon(&mut self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |p| Ok(p.horizon()))
    }
    #[getter]
    fn x0<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self.with(py, |p| Ok(p.x0().clone()))?;
        Ok(dvec(py, &v))
    }
    #[setter]
    fn set_x0(&mut self, py: Python<'_>, x0: &Bound<'_, PyAny>) -> PyResult<()> {
        let x = vec_arg(x0, "x0", None)?;
        self.with(py, |p| p.set_x0(&x).pyr())
    }
    #[getter]
    fn nthreads(&mut self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |p| Ok(p.nthreads()))
    }
    #[setter]
    fn set_nthreads(&mut self, py: Python<'_>, n: usize) -> PyResult<()> {
        self.with(py, |p| p.set_nthreads(n).pyr())
    }
    #[getter]
    fn nx(&mut self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |p| Ok(p.nx()))
    }
    #[getter]
    fn ndx(&mut self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |p| Ok(p.ndx()))
    }
    /// Total cost at `(xs, us)`.
    fn calc(&mut self, py: Python<'_>, xs: &Bound<'_, PyAny>, us: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (xs, us) = self.with(py, |p| {
            Ok((traj_arg(xs, "xs", &vec![p.nx(); p.horizon() + 1])?, traj_arg(us, "us", &p.running_models().iter().map(|m| m.nu()).collect::<Vec<_>>())?))
        })?;
        self.with(py, |p| p.calc(&xs, &us).pyr())
    }
    /// Derivatives at `(xs, us)` (after calc).
    fn calc_diff(&mut self, py: Python<'_>, xs: &Bound<'_, PyAny>, us: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (xs, us) = self.with(py, |p| {
            Ok((traj_arg(xs, "xs", &vec![p.nx(); p.horizon() + 1])?, traj_arg(us, "us", &p.running_models().iter().map(|m| m.nu()).collect::<Vec<_>>())?))
        })?;
        self.with(py, |p| p.calc_diff(&xs, &us).pyr())
    }
    /// States obtained by integrating `us` from `x0`.
    fn rollout<'py>(&mut self, py: Python<'py>, us: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyList>> {
        let us = self.with(py, |p| traj_arg(us, "us", &p.running_models().iter().map(|m| m.nu()).collect::<Vec<_>>()))?;
        let xs = self.with(py, |p| p.rollout(&us).pyr())?;
        traj_out(py, &xs)
    }
    /// Quasi-static controls of the running knots at the states `xs` (`T` of them), each with
    /// its knot's contacts (Crocoddyl's `quasiStatic`).
    fn quasi_static<'py>(&mut self, py: Python<'py>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyList>> {
        let xs = self.with(py, |p| traj_arg(xs, "xs", &vec![p.nx(); p.horizon()]))?;
        let us = self.with(py, |p| p.quasi_static(&xs).pyr())?;
        traj_out(py, &us)
    }
    /// Receding horizon: drop the first knot, append `model`.
    fn circular_append(&mut self, py: Python<'_>, model: PyRef<'_, PyIam>) -> PyResult<()> {
        let m = model.inner.clone();
        self.with(py, |p| p.circular_append(m).pyr())
    }
    /// Replaces the terminal model.
    fn set_terminal_model(&mut self, py: Python<'_>, model: PyRef<'_, PyIam>) -> PyResult<()> {
        let m = model.inner.clone();
        self.with(py, |p| p.set_terminal_model(m).pyr())
    }
    /// Replaces the running model at knot `t`.
    fn update_model(&mut self, py: Python<'_>, t: usize, model: PyRef<'_, PyIam>) -> PyResult<()> {
        let m = model.inner.clone();
        self.with(py, |p| p.update_model(t, m).pyr())
    }
    /// Cost of knot `t` of the last calc (the terminal knot is `T`).
    fn knot_cost(&mut self, py: Python<'_>, t: usize) -> PyResult<f64> {
        self.with(py, |p| {
            if t < p.horizon() {
                Ok(p.running_datas[t].cost)
            } else if t == p.horizon() {
                Ok(p.terminal_data.cost)
            } else {
                Err(PyValueError::new_err("knot out of range"))
            }
        })
    }
}
