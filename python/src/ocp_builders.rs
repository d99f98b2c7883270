//! Python bindings of the thesis' OCP builders (`memmo.ocp.reach/avoid/walk/push/stairs`, through
//! `memmo._core.ocp_*` functions taking a dict of keyword arguments) and of the collision and
//! locomotion residuals (`ResidualModelCapsulePair`, `ResidualModelFeetCollision`,
//! `ResidualModelPointDistances`, `ResidualModelFootHeight`, `ResidualModelHighFly`,
//! `ResidualModelHighFlySigmoid`, `ResidualModelContactCoPRatio`, `Capsule`).

use crate::convert::{arr1, dvec, json_to_py, mat_arg, py_to_json, se3_arg, se3_out, vec_arg};
use crate::dynamics::PyModel;
use crate::ocp::{mpc_err, reference_arg, residual_init, traj_out, PyIam, PyProblem, PyResidual, PyState};
use memmo_dynamics::spatial::{Mat3, Vec3};
use memmo_dynamics::{Model, Preset, SE3};
use memmo_mpc::ocp::{self, Foot, Footstep, KnotInfo, Phase};
use memmo_mpc::residual as res;
use memmo_mpc::MpcError;
use memmo_scenario::AvoidScenario;
use nalgebra::DVector;
use numpy::PyArray1;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::sync::Arc;

fn pyr<T>(r: Result<T, MpcError>) -> PyResult<T> {
    r.map_err(mpc_err)
}

// ----------------------------------------------------------------------------------- kwargs
/// Keyword arguments with tracking of the consumed keys (unknown keys are a TypeError).
struct Kw<'py> {
    d: Bound<'py, PyDict>,
    used: Vec<String>,
    what: &'static str,
}

impl<'py> Kw<'py> {
    fn new(py: Python<'py>, d: Option<Bound<'py, PyDict>>, what: &'static str) -> Self {
        Self { d: d.unwrap_or_else(|| PyDict::new(py)), used: Vec::new(), what }
    }
    /// The value of `key` (None when missing or None).
    fn get(&mut self, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.used.push(key.to_string());
        match self.d.get_item(key)? {
            Some(v) if !v.is_none() => Ok(Some(v)),
            _ => Ok(None),
        }
    }
    fn f64(&mut self, key: &str, out: &mut f64) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<f64>().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a number", self.what)))?;
        }
        Ok(())
    }
    fn usize(&mut self, key: &str, out: &mut usize) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<usize>().map_err(|_| PyValueError::new_err(format!("{}: '{key}' must be a non-negative integer", self.what)))?;
        }
        Ok(())
    }
    fn bool(&mut self, key: &str, out: &mut bool) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<bool>().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a bool", self.what)))?;
        }
        Ok(())
    }
    fn string(&mut self, key: &str, out: &mut String) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<String>().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a string", self.what)))?;
        }
        Ok(())
    }
    fn arr<const N: usize>(&mut self, key: &str) -> PyResult<Option<[f64; N]>> {
        match self.get(key)? {
            Some(v) => {
                let x = vec_arg(&v, key, Some(N))?;
                let mut a = [0.0; N];
                a.copy_from_slice(&x);
                Ok(Some(a))
            }
            None => Ok(None),
        }
    }
    fn model(&mut self, out: &mut Option<Arc<Model>>) -> PyResult<()> {
        if let Some(v) = self.get("model")? {
            let m = v.extract::<PyRef<'_, PyModel>>().map_err(|_| PyTypeError::new_err(format!("{}: 'model' must be a memmo.Model", self.what)))?;
            *out = Some(m.inner.clone());
        }
        Ok(())
    }
    fn x0(&mut self, out: &mut Option<Vec<f64>>) -> PyResult<()> {
        if let Some(v) = self.get("x0")? {
            *out = Some(vec_arg(&v, "x0", None)?);
        }
        Ok(())
    }
    fn feet(&mut self, out: &mut [String; 2]) -> PyResult<()> {
        if let Some(v) = self.get("feet")? {
            let f: (String, String) = v.extract().map_err(|_| PyTypeError::new_err(format!("{}: 'feet' must be two frame names (left, right)", self.what)))?;
            *out = [f.0, f.1];
        }
        Ok(())
    }
    fn gains(&mut self, out: &mut [f64; 2]) -> PyResult<()> {
        if let Some(g) = self.arr::<2>("contact_gains")? {
            *out = g;
        }
        Ok(())
    }
    fn foot(&mut self, key: &str, out: &mut Foot) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            let s: String = v.extract().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be 'left' or 'right'", self.what)))?;
            *out = pyr(Foot::parse(&s))?;
        }
        Ok(())
    }
    fn finish(self, valid: &[&str]) -> PyResult<()> {
        let mut unknown = Vec::new();
        for (k, _) in self.d.iter() {
            let k: String = k.extract()?;
            if !self.used.contains(&k) {
                unknown.push(k);
            }
        }
        if unknown.is_empty() {
            return Ok(());
        }
        let mut names: Vec<&str> = self.used.iter().map(|s| s.as_str()).chain(valid.iter().copied()).collect();
        names.sort();
        names.dedup();
        Err(PyTypeError::new_err(format!("{}() got unexpected keyword argument(s) {:?}; valid: {}", self.what, unknown, names.join(", "))))
    }
}

/// Sets named numeric fields from a dict.
fn apply_dict(what: &str, v: &Bound<'_, PyAny>, fields: &mut [(&str, &mut f64)]) -> PyResult<()> {
    let d = v.cast::<PyDict>().map_err(|_| PyTypeError::new_err(format!("{what} must be a dict")))?;
    for (k, val) in d.iter() {
        let k: String = k.extract()?;
        let Some((_, f)) = fields.iter_mut().find(|(n, _)| *n == k) else {
            let names: Vec<&str> = fields.iter().map(|(n, _)| *n).collect();
            return Err(PyValueError::new_err(format!("unknown {what} key '{k}' (valid: {})", names.join(", "))));
        };
        **f = val.extract::<f64>().map_err(|_| PyTypeError::new_err(format!("{what}['{k}'] must be a number")))?;
    }
    Ok(())
}

fn body_weights(what: &str, v: &Bound<'_, PyAny>, b: &mut ocp::BodyWeights) -> PyResult<()> {
    apply_dict(
        what,
        v,
        &mut [
            ("base_position", &mut b.base_position),
            ("base_orientation", &mut b.base_orientation),
            ("legs", &mut b.legs),
            ("torso", &mut b.torso),
            ("left_arm", &mut b.left_arm),
            ("right_arm", &mut b.right_arm),
            ("other", &mut b.other),
        ],
    )
}

fn state_weights(kw: &mut Kw<'_>, sw: &mut ocp::StateWeights) -> PyResult<()> {
    if let Some(v) = kw.get("state_weights")? {
        let d = v.cast::<PyDict>().map_err(|_| PyTypeError::new_err("state_weights must be a dict {'position': {...}, 'velocity': {...}}"))?;
        for (k, val) in d.iter() {
            let k: String = k.extract()?;
            match k.as_str() {
                "position" => body_weights("state_weights['position']", &val, &mut sw.position)?,
                "velocity" => body_weights("state_weights['velocity']", &val, &mut sw.velocity)?,
                _ => return Err(PyValueError::new_err(format!("unknown state_weights key '{k}' (position, velocity)"))),
            }
        }
    }
    Ok(())
}

fn contact_params(kw: &mut Kw<'_>, c: &mut ocp::ContactCostParams) -> PyResult<()> {
    kw.f64("mu", &mut c.mu)?;
    kw.f64("f_min", &mut c.f_min)?;
    kw.f64("half_length", &mut c.half_length)?;
    kw.f64("half_width", &mut c.half_width)?;
    kw.f64("cop_fz_min", &mut c.cop_fz_min)?;
    if let Some(v) = kw.get("cop")? {
        let s: String = v.extract().map_err(|_| PyTypeError::new_err("cop must be 'ratio' or 'barrier'"))?;
        c.cop = match s.as_str() {
            "ratio" => ocp::CopCost::Ratio,
            "barrier" => ocp::CopCost::Barrier,
            _ => return Err(PyValueError::new_err(format!("unknown cop '{s}' (expected 'ratio' (thesis (5.5)) or 'barrier')"))),
        };
    }
    Ok(())
}

fn placement_arg(v: &Bound<'_, PyAny>, what: &str) -> PyResult<SE3> {
    let np = v.py().import("numpy")?;
    let a = np.call_method1("asarray", (v, "float64"))?;
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    if shape == [4, 4] {
        return se3_arg(v, what);
    }
    let t = vec_arg(v, what, Some(3))?;
    Ok(SE3::new(Mat3::identity(), Vec3::new(t[0], t[1], t[2])))
}

fn footsteps_arg(v: &Bound<'_, PyAny>) -> PyResult<Vec<Footstep>> {
    let mut out = Vec::new();
    for (i, item) in v.try_iter()?.enumerate() {
        let item = item?;
        let (foot, pl): (Bound<'_, PyAny>, Bound<'_, PyAny>) = if let Ok(d) = item.cast::<PyDict>() {
            let f = d.get_item("foot")?.ok_or_else(|| PyValueError::new_err(format!("footsteps[{i}] needs a 'foot'")))?;
            let p = d.get_item("placement")?.ok_or_else(|| PyValueError::new_err(format!("footsteps[{i}] needs a 'placement'")))?;
            (f, p)
        } else {
            item.extract().map_err(|_| PyTypeError::new_err(format!("footsteps[{i}] must be (foot, placement) or {{'foot': ..., 'placement': ...}}")))?
        };
        let f: String = foot.extract().map_err(|_| PyTypeError::new_err(format!("footsteps[{i}]: the foot must be 'left' or 'right'")))?;
        out.push(Footstep { foot: pyr(Foot::parse(&f))?, placement: placement_arg(&pl, &format!("footsteps[{i}] placement"))? });
    }
    Ok(out)
}

fn preset_arg(s: &str) -> PyResult<Preset> {
    match s {
        "talos-arm6" | "arm6" => Ok(Preset::TalosArm6),
        "talos-wb22" | "wb22" => Ok(Preset::TalosWb22),
        _ => Err(PyValueError::new_err(format!("unknown robot '{s}' for reach/avoid (expected 'talos-arm6' or 'talos-wb22')"))),
    }
}

// ----------------------------------------------------------------------------------- outputs
fn traj_in(obj: &Bound<'_, PyAny>, nx: usize) -> PyResult<Vec<DVector<f64>>> {
    obj.try_iter()?.enumerate().map(|(i, x)| Ok(DVector::from_vec(vec_arg(&x?, &format!("xs[{i}]"), Some(nx))?))).collect()
}

/// A memmo.ShootingProblem built from the models of a Rust problem.
fn py_problem<'py>(py: Python<'py>, p: &memmo_mpc::ShootingProblem) -> PyResult<Bound<'py, PyAny>> {
    let running = p.running_models().iter().map(|m| Py::new(py, PyIam { inner: m.clone() })).collect::<PyResult<Vec<_>>>()?;
    let terminal = Py::new(py, PyIam { inner: p.terminal_model().clone() })?;
    py.get_type::<PyProblem>().call1((dvec(py, p.x0()), PyList::new(py, running)?, terminal))
}

fn ocp_dict<'py>(py: Python<'py>, o: &ocp::Ocp) -> PyResult<Bound<'py, PyDict>> {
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

fn phase_name(p: &Phase) -> &'static str {
    match p {
        Phase::Standing => "standing",
        Phase::Double { .. } => "double",
        Phase::Single { .. } => "single",
        Phase::FinalDouble => "final_double",
    }
}

fn knot_dict<'py>(py: Python<'py>, k: &KnotInfo) -> PyResult<Bound<'py, PyDict>> {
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
pub struct PyOcpCosts {
    inner: ocp::CostHandles,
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
pub struct PyOcpCollision {
    model: Arc<Model>,
    pair: Arc<res::ResidualCapsulePair>,
    threshold: f64,
}

#[pymethods]
impl PyOcpCollision {
    /// Signed surface distances capsule - pole along a state trajectory.
    fn clearances<'py>(&self, py: Python<'py>, xs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let xs = traj_in(xs, self.model.nq + self.model.nv)?;
        Ok(arr1(py, &pyr(ocp::trajectory_clearances(&self.model, &self.pair, &xs))?))
    }
    /// Minimum signed surface distance along a trajectory.
    fn min_clearance(&self, xs: &Bound<'_, PyAny>) -> PyResult<f64> {
        let xs = traj_in(xs, self.model.nq + self.model.nv)?;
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
pub struct PyHorizon {
    inner: ocp::LocomotionHorizon,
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

// ----------------------------------------------------------------------------------- builders
const MANIP_KEYS: &[&str] = &[
    "robot",
    "model",
    "x0",
    "horizon",
    "dt",
    "target",
    "hand_frame",
    "hand_activation",
    "hand_alpha",
    "weights",
    "state_weights",
    "control",
    "feet",
    "contact_gains",
    "limits_margin",
    "velocity_limits_margin",
];

fn reach_params(kw: &mut Kw<'_>, p: &mut ocp::ReachParams, collision_weights: Option<(&mut f64, &mut f64)>) -> PyResult<()> {
    let mut robot = String::new();
    kw.string("robot", &mut robot)?;
    if !robot.is_empty() {
        p.robot = preset_arg(&robot)?;
    }
    kw.model(&mut p.model)?;
    kw.x0(&mut p.x0)?;
    kw.usize("horizon", &mut p.horizon)?;
    kw.f64("dt", &mut p.dt)?;
    if let Some(t) = kw.arr::<3>("target")? {
        p.target = Some(t);
    }
    kw.string("hand_frame", &mut p.hand_frame)?;
    if let Some(a) = kw.get("hand_alpha")? {
        p.hand_alpha = Some(a.extract::<f64>().map_err(|_| PyTypeError::new_err("hand_alpha must be a number"))?);
    }
    if let Some(v) = kw.get("hand_activation")? {
        let s: String = v.extract().map_err(|_| PyTypeError::new_err("hand_activation must be 'log' or 'quad'"))?;
        match s.as_str() {
            "log" => {
                if p.hand_alpha.is_none() {
                    p.hand_alpha = Some(0.04);
                }
            }
            "quad" => p.hand_alpha = None,
            _ => return Err(PyValueError::new_err(format!("unknown hand_activation '{s}' (expected 'log' (a_L) or 'quad')"))),
        }
    }
    if let Some(v) = kw.get("weights")? {
        let w = &mut p.weights;
        let mut fields: Vec<(&str, &mut f64)> = vec![
            ("xreg", &mut w.xreg),
            ("xreg_terminal", &mut w.xreg_terminal),
            ("ureg", &mut w.ureg),
            ("hand", &mut w.hand),
            ("hand_terminal", &mut w.hand_terminal),
            ("limits", &mut w.limits),
            ("limits_terminal", &mut w.limits_terminal),
            ("com", &mut w.com),
            ("com_terminal", &mut w.com_terminal),
        ];
        if let Some((c, ct)) = collision_weights {
            fields.push(("collision", c));
            fields.push(("collision_terminal", ct));
        }
        apply_dict("weights", &v, &mut fields)?;
    }
    state_weights(kw, &mut p.state_weights)?;
    if let Some(v) = kw.get("control")? {
        let s: String = v.extract().map_err(|_| PyTypeError::new_err("control must be a string"))?;
        p.control = match s.as_str() {
            "auto" => ocp::ControlRegularization::Auto,
            "quasi_static" => ocp::ControlRegularization::QuasiStatic,
            "gravity" => ocp::ControlRegularization::Gravity,
            _ => return Err(PyValueError::new_err(format!("unknown control '{s}' (auto, quasi_static, gravity)"))),
        };
    }
    kw.feet(&mut p.feet)?;
    kw.gains(&mut p.contact_gains)?;
    kw.f64("limits_margin", &mut p.limits_margin)?;
    kw.f64("velocity_limits_margin", &mut p.velocity_limits_margin)?;
    Ok(())
}

fn manip_out<'py>(py: Python<'py>, m: ocp::ManipulationOcp) -> PyResult<Bound<'py, PyDict>> {
    let d = ocp_dict(py, &m.ocp)?;
    d.set_item("target", arr1(py, &m.target))?;
    match (&m.collision, m.collision_threshold) {
        (Some(pair), Some(t)) => d.set_item("collision", Py::new(py, PyOcpCollision { model: m.ocp.model.clone(), pair: pair.clone(), threshold: t })?)?,
        _ => d.set_item("collision", py.None())?,
    }
    Ok(d)
}

/// `memmo.ocp.reach(**kwargs)` (thesis Sec. 4.3); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
fn ocp_reach<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "reach");
    let mut p = ocp::ReachParams::default();
    reach_params(&mut kw, &mut p, None)?;
    kw.finish(MANIP_KEYS)?;
    let m = py.detach(|| ocp::reach(&p)).map_err(mpc_err)?;
    manip_out(py, m)
}

/// `memmo.ocp.avoid_scenario(robot)`: the avoid OCP's parameters as a library stores them.
#[pyfunction]
#[pyo3(signature = (robot="talos-arm6"))]
fn ocp_avoid_scenario<'py>(py: Python<'py>, robot: &str) -> PyResult<Bound<'py, PyAny>> {
    let preset = preset_arg(robot)?;
    json_to_py(py, &AvoidScenario::for_free_flyer(preset == Preset::TalosWb22).to_json())
}

/// `memmo.ocp.avoid(**kwargs)` (thesis Sec. 7.3); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
fn ocp_avoid<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "avoid");
    let mut p = ocp::AvoidParams::default();
    // a library's `ocp_params` (the scenario crate's type: unknown keys are errors); the other
    // keywords below override it
    if let Some(v) = kw.get("scenario")? {
        let s = AvoidScenario::from_json(&py_to_json(&v, "avoid: scenario")?).map_err(|e| PyValueError::new_err(format!("avoid: {e}")))?;
        p.set_scenario(&s);
    }
    // The robot decides the defaults of the reaching part (identical for arm6 and wb22).
    let (mut cw, mut cwt) = (p.collision_weight, p.collision_weight_terminal);
    reach_params(&mut kw, &mut p.reach, Some((&mut cw, &mut cwt)))?;
    p.collision_weight = cw;
    p.collision_weight_terminal = cwt;
    kw.bool("collision", &mut p.collision)?;
    if let Some(xy) = kw.arr::<2>("pole_xy")? {
        p.pole.x = xy[0];
        p.pole.y = xy[1];
    }
    kw.f64("pole_radius", &mut p.pole.radius)?;
    if let Some(z) = kw.arr::<2>("pole_z")? {
        p.pole.z = 0.5 * (z[0] + z[1]);
        p.pole.length = z[1] - z[0];
    } else if p.reach.model.as_ref().map_or(p.reach.robot == Preset::TalosWb22, |m| m.has_free_flyer()) {
        // a free flyer's pole stands on the floor (0 to 2 m in the world)
        p.pole.z = ocp::Pole::on_floor().z;
    }
    kw.string("elbow_frame", &mut p.elbow_frame)?;
    kw.f64("capsule_radius", &mut p.capsule_radius)?;
    kw.f64("d_min", &mut p.d_min)?;
    kw.finish(MANIP_KEYS)?;
    let m = py.detach(|| ocp::avoid(&p)).map_err(mpc_err)?;
    manip_out(py, m)
}

fn loco_out<'py>(py: Python<'py>, l: ocp::LocomotionOcp) -> PyResult<Bound<'py, PyDict>> {
    let d = ocp_dict(py, &l.ocp)?;
    let knots = l.knots().iter().map(|k| knot_dict(py, k)).collect::<PyResult<Vec<_>>>()?;
    d.set_item("knots", PyList::new(py, knots)?)?;
    d.set_item("horizon", Py::new(py, PyHorizon { inner: l.horizon })?)?;
    Ok(d)
}

fn gait_arg(v: &Bound<'_, PyAny>) -> PyResult<ocp::Gait> {
    if let Ok(s) = v.extract::<String>() {
        return pyr(ocp::Gait::named(&s));
    }
    let mut g = ocp::Gait::gait1();
    apply_dict(
        "gait",
        v,
        &mut [("step_length", &mut g.step_length), ("step_width", &mut g.step_width), ("t_single", &mut g.t_single), ("t_double", &mut g.t_double)],
    )?;
    Ok(g)
}

fn n_steps_arg(kw: &mut Kw<'_>, out: &mut Option<usize>) -> PyResult<()> {
    if let Some(v) = kw.get("n_steps")? {
        *out = Some(v.extract::<usize>().map_err(|_| PyValueError::new_err("n_steps must be a non-negative integer or None"))?);
    }
    Ok(())
}

/// `memmo.ocp.walk(**kwargs)` (thesis Sec. 5.2); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
fn ocp_walk<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "walk");
    let mut p = ocp::WalkParams::default();
    kw.model(&mut p.model)?;
    kw.x0(&mut p.x0)?;
    kw.usize("horizon", &mut p.horizon)?;
    kw.f64("dt", &mut p.dt)?;
    if let Some(g) = kw.get("gait")? {
        p.gait = gait_arg(&g)?;
    }
    n_steps_arg(&mut kw, &mut p.n_steps)?;
    if let Some(f) = kw.get("footsteps")? {
        p.footsteps = Some(footsteps_arg(&f)?);
    }
    kw.foot("first_swing", &mut p.first_swing)?;
    kw.usize("initial_standing_knots", &mut p.initial_standing_knots)?;
    kw.f64("swing_apex", &mut p.swing_apex)?;
    kw.f64("landing_height", &mut p.landing_height)?;
    if let Some(v) = kw.get("weights")? {
        let w = &mut p.weights;
        apply_dict(
            "weights",
            &v,
            &mut [
                ("xreg", &mut w.xreg),
                ("xreg_terminal", &mut w.xreg_terminal),
                ("ureg", &mut w.ureg),
                ("foot", &mut w.foot),
                ("foot_terminal", &mut w.foot_terminal),
                ("limits", &mut w.limits),
                ("wrench", &mut w.wrench),
                ("cop", &mut w.cop),
            ],
        )?;
    }
    state_weights(&mut kw, &mut p.state_weights)?;
    kw.f64("foot_alpha", &mut p.foot_alpha)?;
    kw.bool("foot_cost_in_double_support", &mut p.foot_cost_in_double_support)?;
    contact_params(&mut kw, &mut p.contact)?;
    kw.feet(&mut p.feet)?;
    kw.gains(&mut p.contact_gains)?;
    kw.f64("limits_margin", &mut p.limits_margin)?;
    kw.finish(&[])?;
    let l = py.detach(|| ocp::walk(&p)).map_err(mpc_err)?;
    loco_out(py, l)
}

/// `memmo.ocp.push(**kwargs)` (thesis Sec. 6.2.1); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
fn ocp_push<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "push");
    let mut p = ocp::PushParams::default();
    kw.model(&mut p.model)?;
    kw.x0(&mut p.x0)?;
    kw.usize("horizon", &mut p.horizon)?;
    kw.f64("dt", &mut p.dt)?;
    kw.f64("t_single", &mut p.t_single)?;
    kw.f64("t_double", &mut p.t_double)?;
    n_steps_arg(&mut kw, &mut p.n_steps)?;
    kw.foot("first_swing", &mut p.first_swing)?;
    kw.usize("initial_standing_knots", &mut p.initial_standing_knots)?;
    p.com_target = kw.arr::<3>("com_target")?;
    if let Some(o) = kw.arr::<3>("com_offset")? {
        p.com_offset = o;
    }
    if let Some(v) = kw.get("weights")? {
        let w = &mut p.weights;
        apply_dict(
            "weights",
            &v,
            &mut [
                ("xreg", &mut w.xreg),
                ("xreg_terminal", &mut w.xreg_terminal),
                ("ureg", &mut w.ureg),
                ("limits", &mut w.limits),
                ("height", &mut w.height),
                ("height_terminal", &mut w.height_terminal),
                ("rotation", &mut w.rotation),
                ("rotation_terminal", &mut w.rotation_terminal),
                ("wrench", &mut w.wrench),
                ("cop", &mut w.cop),
                ("high_fly", &mut w.high_fly),
                ("high_fly_terminal", &mut w.high_fly_terminal),
                ("feet_collision", &mut w.feet_collision),
                ("feet_collision_terminal", &mut w.feet_collision_terminal),
                ("com_terminal", &mut w.com_terminal),
                ("com_velocity", &mut w.com_velocity),
                ("com_velocity_terminal", &mut w.com_velocity_terminal),
            ],
        )?;
    }
    state_weights(&mut kw, &mut p.state_weights)?;
    kw.f64("gamma", &mut p.gamma)?;
    if let Some(g) = kw.get("ground_height")? {
        p.ground_height = Some(g.extract::<f64>().map_err(|_| PyTypeError::new_err("ground_height must be a number"))?);
    }
    kw.f64("feet_distance", &mut p.feet_distance)?;
    kw.f64("height_alpha", &mut p.height_alpha)?;
    kw.f64("com_eps", &mut p.com_eps)?;
    if let Some(r) = kw.get("foot_rotation")? {
        let m = mat_arg(&r, "foot_rotation", Some(3), Some(3))?;
        p.foot_rotation = Mat3::from_fn(|i, j| m[(i, j)]);
    }
    contact_params(&mut kw, &mut p.contact)?;
    kw.feet(&mut p.feet)?;
    kw.gains(&mut p.contact_gains)?;
    kw.f64("limits_margin", &mut p.limits_margin)?;
    kw.finish(&[])?;
    let l = py.detach(|| ocp::push(&p)).map_err(mpc_err)?;
    loco_out(py, l)
}

/// `memmo.ocp.stairs(**kwargs)` (thesis Sec. 6.2.2); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
fn ocp_stairs<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "stairs");
    let mut p = ocp::StairsParams::default();
    kw.model(&mut p.model)?;
    kw.x0(&mut p.x0)?;
    kw.usize("horizon", &mut p.horizon)?;
    kw.f64("dt", &mut p.dt)?;
    kw.f64("t_single", &mut p.t_single)?;
    kw.f64("t_double", &mut p.t_double)?;
    if let Some(f) = kw.get("footsteps")? {
        p.footsteps = Some(footsteps_arg(&f)?);
    }
    if let Some(v) = kw.get("staircase")? {
        let d = v.cast::<PyDict>().map_err(|_| PyTypeError::new_err("staircase must be a dict"))?;
        let s = &mut p.staircase;
        for (k, val) in d.iter() {
            let k: String = k.extract()?;
            match k.as_str() {
                "n_stairs" => s.n_stairs = val.extract().map_err(|_| PyValueError::new_err("staircase['n_stairs'] must be a non-negative integer"))?,
                "first_height" => s.first_height = val.extract()?,
                "height" => s.height = val.extract()?,
                "length" => s.length = val.extract()?,
                "first_swing" => s.first_swing = pyr(Foot::parse(&val.extract::<String>()?))?,
                _ => return Err(PyValueError::new_err(format!("unknown staircase key '{k}' (n_stairs, first_height, height, length, first_swing)"))),
            }
        }
    }
    kw.usize("initial_standing_knots", &mut p.initial_standing_knots)?;
    kw.f64("landing_height", &mut p.landing_height)?;
    if let Some(v) = kw.get("weights")? {
        let w = &mut p.weights;
        apply_dict(
            "weights",
            &v,
            &mut [
                ("xreg", &mut w.xreg),
                ("xreg_terminal", &mut w.xreg_terminal),
                ("ureg", &mut w.ureg),
                ("limits", &mut w.limits),
                ("foot", &mut w.foot),
                ("foot_terminal", &mut w.foot_terminal),
                ("wrench", &mut w.wrench),
                ("cop", &mut w.cop),
                ("high_fly", &mut w.high_fly),
                ("high_fly_terminal", &mut w.high_fly_terminal),
            ],
        )?;
    }
    state_weights(&mut kw, &mut p.state_weights)?;
    kw.f64("gamma", &mut p.gamma)?;
    kw.f64("sigmoid_height_offset", &mut p.sigmoid_height_offset)?;
    kw.f64("sigmoid_x_offset", &mut p.sigmoid_x_offset)?;
    kw.f64("sigmoid_width", &mut p.sigmoid_width)?;
    kw.bool("sigmoid_one_sided", &mut p.sigmoid_one_sided)?;
    if let Some(d) = kw.arr::<2>("sigmoid_direction")? {
        p.sigmoid_direction = d;
    }
    if let Some(g) = kw.get("ground_height")? {
        p.ground_height = Some(g.extract::<f64>().map_err(|_| PyTypeError::new_err("ground_height must be a number"))?);
    }
    kw.f64("foot_alpha", &mut p.foot_alpha)?;
    contact_params(&mut kw, &mut p.contact)?;
    kw.feet(&mut p.feet)?;
    kw.gains(&mut p.contact_gains)?;
    kw.f64("limits_margin", &mut p.limits_margin)?;
    kw.finish(&[])?;
    let l = py.detach(|| ocp::stairs(&p)).map_err(mpc_err)?;
    loco_out(py, l)
}

// ----------------------------------------------------------------------------------- residuals
/// A capsule (segment + radius) on a body or fixed in the world.
#[pyclass(name = "Capsule", module = "memmo", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyCapsule {
    inner: res::Capsule,
}

#[pymethods]
impl PyCapsule {
    /// Axis joining the origins of two frames of the same body.
    #[staticmethod]
    fn between_frames(model: &PyModel, frame_a: usize, frame_b: usize, radius: f64) -> PyResult<Self> {
        Ok(Self { inner: pyr(res::Capsule::between_frames(&model.inner, frame_a, frame_b, radius))? })
    }
    /// Axis `[a, b]` given in the coordinates of `frame`.
    #[staticmethod]
    fn on_frame(model: &PyModel, frame: usize, a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>, radius: f64) -> PyResult<Self> {
        let (a, b) = (vec_arg(a, "a", Some(3))?, vec_arg(b, "b", Some(3))?);
        Ok(Self { inner: pyr(res::Capsule::on_frame(&model.inner, frame, [a[0], a[1], a[2]], [b[0], b[1], b[2]], radius))? })
    }
    /// Axis `[a, b]` fixed in the world.
    #[staticmethod]
    fn fixed(a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>, radius: f64) -> PyResult<Self> {
        let (a, b) = (vec_arg(a, "a", Some(3))?, vec_arg(b, "b", Some(3))?);
        Ok(Self { inner: pyr(res::Capsule::fixed([a[0], a[1], a[2]], [b[0], b[1], b[2]], radius))? })
    }
    /// A vertical pole at `(x, y)` from `z_min` to `z_max`.
    #[staticmethod]
    #[pyo3(signature = (x, y, z_min=-1.0, z_max=1.0, radius=0.02))]
    fn vertical_pole(x: f64, y: f64, z_min: f64, z_max: f64, radius: f64) -> PyResult<Self> {
        Ok(Self { inner: pyr(res::Capsule::vertical_pole(x, y, z_min, z_max, radius))? })
    }
    #[getter]
    fn radius(&self) -> f64 {
        self.inner.radius
    }
    /// Endpoints (joint frame for a body capsule, world otherwise).
    #[getter]
    fn axis<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        (arr1(py, self.inner.a.as_slice()), arr1(py, self.inner.b.as_slice()))
    }
    /// The joint the capsule moves with (0: fixed in the world).
    #[getter]
    fn joint(&self) -> usize {
        match self.inner.anchor {
            res::CapsuleAnchor::Body(j) => j,
            res::CapsuleAnchor::World => 0,
        }
    }
}

/// `p1 - p2` between the closest points of two capsule axes (thesis (7.1)); use with
/// `ActivationModel2NormBarrier(3, d_min + r1 + r2)`.
#[pyclass(name = "ResidualModelCapsulePair", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResCapsulePair;
#[pymethods]
impl PyResCapsulePair {
    #[new]
    #[pyo3(signature = (state, capsule1, capsule2, nu=None))]
    fn new(state: &PyState, capsule1: PyCapsule, capsule2: PyCapsule, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        Ok(residual_init(Arc::new(pyr(res::ResidualCapsulePair::new(state.inner.model(), capsule1.inner, capsule2.inner))?)).add_subclass(Self))
    }
}

/// Distances between the toe, centre and heel points of two soles (thesis (6.3)); use with
/// `ActivationModelQuadraticBarrier` on `[d_m, inf)`.
#[pyclass(name = "ResidualModelFeetCollision", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResFeetCollision;
#[pymethods]
impl PyResFeetCollision {
    #[new]
    #[pyo3(signature = (state, left_frame, right_frame, half_length=0.1, nu=None))]
    fn new(state: &PyState, left_frame: usize, right_frame: usize, half_length: f64, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        Ok(residual_init(Arc::new(pyr(res::ResidualPointDistances::feet(state.inner.model(), left_frame, right_frame, half_length))?)).add_subclass(Self))
    }
}

fn points_arg(model: &Model, v: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<res::BodyPoint>> {
    v.try_iter()?
        .enumerate()
        .map(|(i, it)| {
            let (f, p): (usize, Bound<'_, PyAny>) = it?.extract().map_err(|_| PyTypeError::new_err(format!("{what}[{i}] must be (frame_id, point)")))?;
            let p = vec_arg(&p, &format!("{what}[{i}] point"), Some(3))?;
            pyr(res::BodyPoint::on_frame(model, f, [p[0], p[1], p[2]]))
        })
        .collect()
}

/// Distances between every point of a first set and every point of a second set (points given
/// as `(frame_id, local point)`).
#[pyclass(name = "ResidualModelPointDistances", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResPointDistances;
#[pymethods]
impl PyResPointDistances {
    #[new]
    #[pyo3(signature = (state, first, second, nu=None))]
    fn new(state: &PyState, first: &Bound<'_, PyAny>, second: &Bound<'_, PyAny>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let m = state.inner.model();
        let r = pyr(res::ResidualPointDistances::new(points_arg(m, first, "first")?, points_arg(m, second, "second")?))?;
        Ok(residual_init(Arc::new(r)).add_subclass(Self))
    }
}

/// `z_frame - z_ref` (thesis (6.1)).
#[pyclass(name = "ResidualModelFootHeight", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResFootHeight;
#[pymethods]
impl PyResFootHeight {
    #[new]
    #[pyo3(signature = (state, frame_id, z_ref=0.0, nu=None))]
    fn new(state: &PyState, frame_id: usize, z_ref: f64, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        Ok(residual_init(Arc::new(pyr(res::ResidualFootHeight::new(state.inner.model(), frame_id, z_ref))?)).add_subclass(Self))
    }
}

/// `v_xy exp(-gamma (z - z0))` (thesis (6.2)).
#[pyclass(name = "ResidualModelHighFly", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResHighFly;
#[pymethods]
impl PyResHighFly {
    #[new]
    #[pyo3(signature = (state, frame_id, gamma=300.0, z0=0.0, nu=None))]
    fn new(state: &PyState, frame_id: usize, gamma: f64, z0: f64, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        Ok(residual_init(Arc::new(pyr(res::ResidualHighFly::flat(state.inner.model(), frame_id, gamma, z0))?)).add_subclass(Self))
    }
}

/// `v_xy exp(-gamma |z - z0 - s(x)|)` over the sigmoid `s` of thesis (6.8)-(6.12); reference
/// `[h, x_h, w]`.
#[pyclass(name = "ResidualModelHighFlySigmoid", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResHighFlySigmoid;
#[pymethods]
impl PyResHighFlySigmoid {
    #[new]
    #[pyo3(signature = (state, frame_id, h, x_h, w=0.01, gamma=300.0, direction=None, z0=0.0, nu=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        state: &PyState,
        frame_id: usize,
        h: f64,
        x_h: f64,
        w: f64,
        gamma: f64,
        direction: Option<&Bound<'_, PyAny>>,
        z0: f64,
        nu: Option<usize>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let dir = match direction {
            Some(d) => {
                let v = vec_arg(d, "direction", Some(2))?;
                [v[0], v[1]]
            }
            None => [1.0, 0.0],
        };
        Ok(residual_init(Arc::new(pyr(res::ResidualHighFly::sigmoid(state.inner.model(), frame_id, gamma, h, x_h, w, dir, z0))?)).add_subclass(Self))
    }
}

/// `(-tau_y, tau_x) / (W f_z)` of the 6D contact on a frame (thesis (5.5)).
#[pyclass(name = "ResidualModelContactCoPRatio", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResCoPRatio;
#[pymethods]
impl PyResCoPRatio {
    #[new]
    #[pyo3(signature = (state, frame_id, half_width=0.05, fz_min=1.0, nu=None))]
    fn new(state: &PyState, frame_id: usize, half_width: f64, fz_min: f64, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        Ok(residual_init(Arc::new(pyr(res::ResidualContactCoPRatio::new(state.inner.model(), frame_id, half_width, fz_min))?)).add_subclass(Self))
    }
}

/// The sigmoid height map of thesis (6.8): `(s(x), s'(x))`.
#[pyfunction]
#[pyo3(signature = (x, h, x_h, w))]
fn sigmoid_height(x: f64, h: f64, x_h: f64, w: f64) -> PyResult<(f64, f64)> {
    if !(w > 0.0) {
        return Err(PyValueError::new_err("the sigmoid width w must be positive"));
    }
    Ok(res::sigmoid_height(x, h, x_h, w))
}

/// The minimum-jerk Bezier swing position at `tau` from `p0` to `p1` with an apex `apex` above
/// the chord.
#[pyfunction]
fn bezier_swing<'py>(py: Python<'py>, p0: &Bound<'py, PyAny>, p1: &Bound<'py, PyAny>, apex: f64, tau: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (a, b) = (vec_arg(p0, "p0", Some(3))?, vec_arg(p1, "p1", Some(3))?);
    let p = ocp::bezier_swing(&Vec3::new(a[0], a[1], a[2]), &Vec3::new(b[0], b[1], b[2]), apex, tau);
    Ok(arr1(py, p.as_slice()))
}

/// Registers the builders and residual classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOcpCosts>()?;
    m.add_class::<PyOcpCollision>()?;
    m.add_class::<PyHorizon>()?;
    m.add_class::<PyCapsule>()?;
    m.add_class::<PyResCapsulePair>()?;
    m.add_class::<PyResFeetCollision>()?;
    m.add_class::<PyResPointDistances>()?;
    m.add_class::<PyResFootHeight>()?;
    m.add_class::<PyResHighFly>()?;
    m.add_class::<PyResHighFlySigmoid>()?;
    m.add_class::<PyResCoPRatio>()?;
    m.add_function(wrap_pyfunction!(ocp_reach, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_avoid, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_avoid_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_walk, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_push, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_stairs, m)?)?;
    m.add_function(wrap_pyfunction!(sigmoid_height, m)?)?;
    m.add_function(wrap_pyfunction!(bezier_swing, m)?)?;
    Ok(())
}
