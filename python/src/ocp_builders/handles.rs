//! What a built OCP hands back: its dict, the knots, and the `OcpCosts`, `OcpCollision` and
//! `LocomotionHorizon` handles.

use crate::convert::{arr1, dvec, rows_arg, se3_out};
use crate::dynamics::PyModel;
use crate::ocp::{reference_arg, traj_out, PyIam, PyProblem, PyResidual};
use memmo_dynamics::Model;
use memmo_mpc::ocp::{self, KnotInfo, Phase};
use memmo_mpc::residual as res;
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::sync::Arc;

use super::pyr;
use super::residuals::PyResCapsulePair;

// ----------------------------------------------------------------------------------- outputs
/// A memmo.ShootingProblem built from the models of a Rust problem.
pub(super) fn py_problem<'py>(py: Python<'py>, p: &memmo_mpc::ShootingProblem) -> PyResult<Bound<'py, PyAny>> {
    let running = p.running_models().iter().map(|m| Py::new(py, PyIam { inner: m.clone() })).collect::<PyResult<Vec<_>>>()?;
    let terminal = Py::new(py, PyIam { inner: p.terminal_model().clone() })?;
    py.get_type::<PyProblem>().call1((dvec(py, p.x0()), PyList::new(py, running)?, terminal))
}

pub(super) fn ocp_dict<'py>(py: Python<'py>, o: &ocp::Ocp) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("problem", py_problem(py, &o.problem)?)?;
    d.set_item("x0", dvec(py, &o.x0))?;
    d.set_item("xs", traj_out(py, &o.xs)?)?;
    d.set_item("us", traj_out(py, &o.us)?)?;
    d.set_item("u_ref", dvec(py, &o.u_ref))?;
    d.set_item("dt", o.dt)?;
    d.set_item("costs", Py::new(py, PyOcpCosts { inner: o.costs.clone() })?)?;
    let frames = PyDict::new(py);
    for (n, f) in &o.frames {
        frames.set_item(n, *f)?;
    }
    d.set_item("frames", frames)?;
    d.set_item("model", Py::new(py, PyModel { inner: o.model.clone() })?)?;
    Ok(d)
}

pub(super) fn phase_name(p: &Phase) -> &'static str {
    match p {
        Phase::Standing => "standing",
        Phase::Double { .. } => "double",
        Phase::Single { .. } => "single",
        Phase::FinalDouble => "final_double",
    }
}

pub(super) fn knot_dict<'py>(py: Python<'py>, k: &KnotInfo) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("knot", k.knot)?;
    d.set_item("phase", phase_name(&k.phase))?;
    let step = match k.phase {
        Phase::Double { step } | Phase::Single { step, .. } => Some(step),
        _ => None,
    };
    d.set_item("step", step)?;
    d.set_item("swing", k.swing().map(|f| f.name()))?;
    d.set_item("contacts", (k.contacts[0], k.contacts[1]))?;
    d.set_item("progress", k.progress)?;
    d.set_item("feet", (se3_out(py, &k.feet[0])?, se3_out(py, &k.feet[1])?))?;
    d.set_item("references", (se3_out(py, &k.references[0])?, se3_out(py, &k.references[1])?))?;
    d.set_item("step_foot", k.step.map(|s| s.foot.name()))?;
    d.set_item("step_placement", k.step.map(|s| se3_out(py, &s.placement)).transpose()?)?;
    d.set_item("step_reference", k.step_reference.map(|s| se3_out(py, &s)).transpose()?)?;
    d.set_item("force", (k.force[0], k.force[1]))?;
    Ok(d)
}

// ----------------------------------------------------------------------------------- handles
/// Named handles on the cost sums of every knot of a built problem (`knot = T` is the terminal
/// knot; `knot=None` means every knot that has the term).
#[pyclass(name = "OcpCosts", module = "memmo")]
pub(super) struct PyOcpCosts {
    pub(super) inner: ocp::CostHandles,
}

#[pymethods]
impl PyOcpCosts {
    /// Names of the terms present at one knot or more.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names()
    }
    /// Names of the terms of one knot.
    fn names_at(&self, knot: usize) -> PyResult<Vec<String>> {
        pyr(self.inner.names_at(knot))
    }
    /// Number of running knots.
    #[getter(T)]
    fn horizon(&self) -> usize {
        self.inner.running.len()
    }
    /// Switches a term on or off (every knot, or one); returns the number of knots changed.
    #[pyo3(signature = (name, active, knot=None))]
    fn change_cost_status(&self, name: &str, active: bool, knot: Option<usize>) -> PyResult<usize> {
        match knot {
            Some(t) => pyr(self.inner.set_active_at(t, name, active)).map(|_| 1),
            None => pyr(self.inner.set_active(name, active)),
        }
    }
    /// Whether the term is active at a knot.
    fn is_active(&self, name: &str, knot: usize) -> PyResult<bool> {
        pyr(self.inner.is_active_at(knot, name))
    }
    /// Sets a term's weight (every knot, or one).
    #[pyo3(signature = (name, weight, knot=None))]
    fn set_weight(&self, name: &str, weight: f64, knot: Option<usize>) -> PyResult<usize> {
        match knot {
            Some(t) => pyr(self.inner.set_weight_at(t, name, weight)).map(|_| 1),
            None => pyr(self.inner.set_weight(name, weight)),
        }
    }
    /// A term's weight at a knot.
    fn weight(&self, name: &str, knot: usize) -> PyResult<f64> {
        pyr(self.inner.weight_at(knot, name))
    }
    /// Sets the reference of a term's residual (every knot, or one): 3-vector, 4x4 placement,
    /// 3x3 rotation, or the residual's own layout.
    #[pyo3(signature = (name, value, knot=None))]
    fn set_reference(&self, name: &str, value: &Bound<'_, PyAny>, knot: Option<usize>) -> PyResult<usize> {
        let v = reference_arg(value)?;
        match knot {
            Some(t) => pyr(self.inner.set_reference_at(t, name, &v)).map(|_| 1),
            None => pyr(self.inner.set_reference(name, &v)),
        }
    }
    /// The reference of a term's residual at a knot (None when it has none).
    fn reference<'py>(&self, py: Python<'py>, name: &str, knot: usize) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
        Ok(pyr(self.inner.reference_at(knot, name))?.map(|v| arr1(py, &v)))
    }
}

/// The forearm-pole collision pair of an avoid problem.
#[pyclass(name = "OcpCollision", module = "memmo")]
pub(super) struct PyOcpCollision {
    pub(super) model: Arc<Model>,
    pub(super) pair: Arc<res::ResidualCapsulePair>,
    pub(super) threshold: f64,
}

#[pymethods]
impl PyOcpCollision {
    /// Signed surface distances capsule - pole along a state trajectory.
    fn clearances<'py>(&self, py: Python<'py>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let xs = rows_arg(xs, "xs", Some(self.model.nq + self.model.nv))?;
        Ok(arr1(py, &pyr(ocp::trajectory_clearances(&self.model, &self.pair, &xs))?))
    }
    /// Minimum signed surface distance along a trajectory.
    fn min_clearance(&self, xs: &Bound<'_, PyAny>) -> PyResult<f64> {
        let xs = rows_arg(xs, "xs", Some(self.model.nq + self.model.nv))?;
        Ok(pyr(ocp::trajectory_clearances(&self.model, &self.pair, &xs))?.into_iter().fold(f64::INFINITY, f64::min))
    }
    /// NormBarrier threshold on the axis distance (`d_min + r_capsule + r_pole`).
    #[getter]
    fn threshold(&self) -> f64 {
        self.threshold
    }
    /// The pole axis endpoints (world) and radius.
    #[getter]
    fn pole<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let c = self.pair.capsule2();
        PyTuple::new(py, [arr1(py, c.a.as_slice()).into_any(), arr1(py, c.b.as_slice()).into_any(), c.radius.into_pyobject(py)?.into_any()])
    }
    /// The shared collision residual.
    #[getter]
    fn residual(&self, py: Python<'_>) -> PyResult<Py<PyResCapsulePair>> {
        Py::new(py, PyClassInitializer::from(PyResidual { inner: self.pair.clone() }).add_subclass(PyResCapsulePair))
    }
}

/// The receding-horizon helper of the walking problems (thesis Alg. 2).
#[pyclass(name = "LocomotionHorizon", module = "memmo")]
pub(super) struct PyHorizon {
    pub(super) inner: ocp::LocomotionHorizon,
}

#[pymethods]
impl PyHorizon {
    /// Knot `k` of the timeline (phase, contacts, references, force references).
    fn knot<'py>(&self, py: Python<'py>, k: usize) -> PyResult<Bound<'py, PyDict>> {
        knot_dict(py, &self.inner.knot(k))
    }
    /// Knots `first .. first + count`.
    fn knots<'py>(&self, py: Python<'py>, first: usize, count: usize) -> PyResult<Bound<'py, PyList>> {
        let items = (first..first + count).map(|k| knot_dict(py, &self.inner.knot(k))).collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, items)
    }
    /// The timeline knot the next `recede` appends.
    #[getter]
    fn next_knot(&self) -> usize {
        self.inner.next_knot()
    }
    /// Knots per double / single support, number of steps (None: unbounded), robot weight (N).
    #[getter]
    fn schedule<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.schedule();
        let d = PyDict::new(py);
        d.set_item("n_double", s.n_double)?;
        d.set_item("n_single", s.n_single)?;
        d.set_item("n_initial", s.n_initial)?;
        d.set_item("n_steps", s.n_steps())?;
        d.set_item("weight", s.weight)?;
        d.set_item("f_min", s.f_min)?;
        d.set_item("landing_height", s.landing_height)?;
        d.set_item("initial_feet", (se3_out(py, &s.initial_feet[0])?, se3_out(py, &s.initial_feet[1])?))?;
        Ok(d)
    }
    /// Footstep `j`: `(foot, 4x4 placement)`.
    fn footstep<'py>(&self, py: Python<'py>, j: usize) -> PyResult<(&'static str, Bound<'py, numpy::PyArray2<f64>>)> {
        let s = pyr(self.inner.schedule().footstep(j))?;
        Ok((s.foot.name(), se3_out(py, &s.placement)?))
    }
    /// The running model of timeline knot `k`.
    fn running_model(&self, py: Python<'_>, k: usize) -> PyResult<Py<PyIam>> {
        Py::new(py, PyIam { inner: pyr(self.inner.running_model(k))?.0 })
    }
    /// The terminal model of a horizon ending at timeline knot `k`.
    fn terminal_model(&self, py: Python<'_>, k: usize) -> PyResult<Py<PyIam>> {
        Py::new(py, PyIam { inner: pyr(self.inner.terminal_model(k))?.0 })
    }
    /// One receding step on `problem` (a memmo.ShootingProblem): circular-append the model of
    /// `next_knot`, replace the terminal model; returns the appended knot.
    fn recede<'py>(&mut self, py: Python<'py>, problem: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let k = self.inner.next_knot();
        let m = Py::new(py, PyIam { inner: pyr(self.inner.running_model(k))?.0 })?;
        let t = Py::new(py, PyIam { inner: pyr(self.inner.terminal_model(k + 1))?.0 })?;
        problem.call_method1("circular_append", (m,))?;
        problem.call_method1("set_terminal_model", (t,))?;
        self.inner.skip(1);
        knot_dict(py, &self.inner.knot(k))
    }
    /// Stop walking after the step in progress at `next_knot` (Alg. 2's IsWalking = False).
    fn stop(&mut self) {
        self.inner.stop();
    }
}
