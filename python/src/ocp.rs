//! Python bindings of the optimal-control crate with Crocoddyl's class names (snake_case methods).

use crate::convert::{arr1, arr2, dvec, mat_arg, se3_arg, vec3_arg, vec_arg, OrPy};
use crate::dynamics::PyModel;
use memmo_dynamics::spatial::Mat3;
use memmo_dynamics::{Contact, ContactType, ReferenceFrame};
use memmo_mpc as mpc;
use memmo_mpc::residual as res;
use mpc::{Activation, Actuation, MpcError};
use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyArithmeticError, PyKeyError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyList;
use std::sync::{Arc, Mutex};

/// Maps an optimal-control error to a Python exception.
pub fn mpc_err(e: MpcError) -> PyErr {
    match e {
        MpcError::Dynamics(d) => crate::convert::dyn_err(d),
        MpcError::UnknownName { .. } => PyKeyError::new_err(e.to_string()),
        MpcError::Diverged(_) => PyArithmeticError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

trait OrPyMpc<T> {
    fn pyr(self) -> PyResult<T>;
}
impl<T> OrPyMpc<T> for Result<T, MpcError> {
    fn pyr(self) -> PyResult<T> {
        self.map_err(mpc_err)
    }
}

fn lock_err<T>(_: T) -> PyErr {
    PyRuntimeError::new_err("internal lock poisoned")
}

// ----------------------------------------------------------------------------------- state
/// The multibody state space (`x = (q, v)`, `ndx = 2 nv`).
#[pyclass(name = "StateMultibody", module = "memmo", frozen)]
pub struct PyState {
    pub inner: mpc::StateMultibody,
}

#[pymethods]
impl PyState {
    #[new]
    fn new(model: &PyModel) -> Self {
        PyState { inner: mpc::StateMultibody::new(model.inner.clone()) }
    }
    #[getter]
    fn nx(&self) -> usize {
        self.inner.nx
    }
    #[getter]
    fn ndx(&self) -> usize {
        self.inner.ndx
    }
    #[getter]
    fn nq(&self) -> usize {
        self.inner.nq
    }
    #[getter]
    fn nv(&self) -> usize {
        self.inner.nv
    }
    /// The model.
    #[getter]
    fn model(&self) -> PyModel {
        PyModel { inner: self.inner.model().clone() }
    }
    /// `(neutral, 0)`.
    fn zero<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.zero())
    }
    /// `x1 (-) x0`.
    fn diff<'py>(&self, py: Python<'py>, x0: &Bound<'py, PyAny>, x1: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = &self.inner;
        let (a, b) = (vec_arg(x0, "x0", Some(s.nx))?, vec_arg(x1, "x1", Some(s.nx))?);
        let mut out = vec![0.0; s.ndx];
        s.diff(&a, &b, &mut out);
        Ok(arr1(py, &out))
    }
    /// `x (+) dx`.
    fn integrate<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>, dx: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = &self.inner;
        let (a, b) = (vec_arg(x, "x", Some(s.nx))?, vec_arg(dx, "dx", Some(s.ndx))?);
        let mut out = vec![0.0; s.nx];
        s.integrate(&a, &b, &mut out);
        Ok(arr1(py, &out))
    }
}

// ----------------------------------------------------------------------------------- actuation
/// Every degree of freedom actuated.
#[pyclass(name = "ActuationModelFull", module = "memmo", frozen)]
pub struct PyActuationFull {
    nv: usize,
}
#[pymethods]
impl PyActuationFull {
    #[new]
    fn new(state: &PyState) -> Self {
        Self { nv: state.inner.nv }
    }
    #[getter]
    fn nu(&self) -> usize {
        self.nv
    }
}

/// Free-flyer base unactuated.
#[pyclass(name = "ActuationModelFloatingBase", module = "memmo", frozen)]
pub struct PyActuationFloatingBase {
    nv: usize,
}
#[pymethods]
impl PyActuationFloatingBase {
    #[new]
    fn new(state: &PyState) -> PyResult<Self> {
        if !state.inner.model().has_free_flyer() {
            return Err(PyValueError::new_err("floating-base actuation needs a free-flyer model"));
        }
        Ok(Self { nv: state.inner.nv })
    }
    #[getter]
    fn nu(&self) -> usize {
        self.nv - 6
    }
}

fn actuation_arg(obj: &Bound<'_, PyAny>) -> PyResult<Actuation> {
    if obj.cast::<PyActuationFull>().is_ok() {
        Ok(Actuation::Full)
    } else if obj.cast::<PyActuationFloatingBase>().is_ok() {
        Ok(Actuation::FloatingBase)
    } else {
        Err(PyValueError::new_err("expected ActuationModelFull or ActuationModelFloatingBase"))
    }
}

// ----------------------------------------------------------------------------------- activations
/// Base class of activation models.
#[pyclass(name = "ActivationModelAbstract", module = "memmo", subclass, frozen)]
pub struct PyActivation {
    pub inner: Activation,
    pub nr: usize,
}

#[pymethods]
impl PyActivation {
    #[getter]
    fn nr(&self) -> usize {
        self.nr
    }
    /// `(value, Ar, diag(Arr))` at `r`.
    fn evaluate<'py>(&self, py: Python<'py>, r: &Bound<'py, PyAny>) -> PyResult<(f64, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let r = DVector::from_vec(vec_arg(r, "r", Some(self.nr))?);
        let mut d = mpc::ActivationData::new(self.nr);
        self.inner.calc(&mut d, &r);
        self.inner.calc_diff(&mut d, &r);
        Ok((d.a_value, dvec(py, &d.ar), dvec(py, &d.arr)))
    }
}

fn activation_init(inner: Activation, nr: usize) -> PyResult<PyClassInitializer<PyActivation>> {
    inner.check(nr).pyr()?;
    Ok(PyClassInitializer::from(PyActivation { inner, nr }))
}

/// `0.5 |r|^2`.
#[pyclass(name = "ActivationModelQuad", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActQuad;
#[pymethods]
impl PyActQuad {
    #[new]
    fn new(nr: usize) -> PyResult<PyClassInitializer<Self>> {
        Ok(activation_init(Activation::Quad, nr)?.add_subclass(Self))
    }
}

/// `0.5 r^T diag(w) r`.
#[pyclass(name = "ActivationModelWeightedQuad", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActWeightedQuad;
#[pymethods]
impl PyActWeightedQuad {
    #[new]
    fn new(weights: &Bound<'_, PyAny>) -> PyResult<PyClassInitializer<Self>> {
        let w = vec_arg(weights, "weights", None)?;
        let n = w.len();
        Ok(activation_init(Activation::WeightedQuad(DVector::from_vec(w)), n)?.add_subclass(Self))
    }
}

/// Bounds of a barrier activation.
#[pyclass(name = "ActivationBounds", module = "memmo", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyActivationBounds {
    lb: DVector<f64>,
    ub: DVector<f64>,
}
#[pymethods]
impl PyActivationBounds {
    #[new]
    fn new(lb: &Bound<'_, PyAny>, ub: &Bound<'_, PyAny>) -> PyResult<Self> {
        let lb = bounds_vec(lb, "lb")?;
        let ub = bounds_vec(ub, "ub")?;
        if lb.len() != ub.len() {
            return Err(PyValueError::new_err("lb and ub must have the same length"));
        }
        Ok(Self { lb: DVector::from_vec(lb), ub: DVector::from_vec(ub) })
    }
    #[getter]
    fn lb<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.lb)
    }
    #[getter]
    fn ub<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.ub)
    }
}

/// Bounds may be infinite (but not NaN).
fn bounds_vec(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let np = obj.py().import("numpy")?;
    let a = np.call_method1("asarray", (obj, "float64"))?;
    let v: Vec<f64> = a.call_method0("ravel")?.extract()?;
    if v.iter().any(|x| x.is_nan()) {
        return Err(PyValueError::new_err(format!("{name} has NaN entries")));
    }
    Ok(v)
}

/// `0.5 |min(r - lb, 0)|^2 + 0.5 |max(r - ub, 0)|^2`.
#[pyclass(name = "ActivationModelQuadraticBarrier", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActQuadBarrier;
#[pymethods]
impl PyActQuadBarrier {
    #[new]
    fn new(bounds: PyActivationBounds) -> PyResult<PyClassInitializer<Self>> {
        let n = bounds.lb.len();
        Ok(activation_init(Activation::QuadraticBarrier { lb: bounds.lb, ub: bounds.ub }, n)?.add_subclass(Self))
    }
}

/// Weighted quadratic barrier.
#[pyclass(name = "ActivationModelWeightedQuadraticBarrier", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActWQuadBarrier;
#[pymethods]
impl PyActWQuadBarrier {
    #[new]
    fn new(bounds: PyActivationBounds, weights: &Bound<'_, PyAny>) -> PyResult<PyClassInitializer<Self>> {
        let n = bounds.lb.len();
        let w = DVector::from_vec(vec_arg(weights, "weights", Some(n))?);
        Ok(activation_init(Activation::WeightedQuadraticBarrier { lb: bounds.lb, ub: bounds.ub, w }, n)?.add_subclass(Self))
    }
}

/// `log(1 + |r|^2 / alpha)`.
#[pyclass(name = "ActivationModelQuadFlatLog", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActQuadFlatLog;
#[pymethods]
impl PyActQuadFlatLog {
    #[new]
    #[pyo3(signature = (nr, alpha=1.0))]
    fn new(nr: usize, alpha: f64) -> PyResult<PyClassInitializer<Self>> {
        Ok(activation_init(Activation::QuadFlatLog { alpha }, nr)?.add_subclass(Self))
    }
}

/// `sum sqrt(r_i^2 + eps)`.
#[pyclass(name = "ActivationModelSmooth1Norm", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActSmooth1;
#[pymethods]
impl PyActSmooth1 {
    #[new]
    #[pyo3(signature = (nr, eps=1.0))]
    fn new(nr: usize, eps: f64) -> PyResult<PyClassInitializer<Self>> {
        Ok(activation_init(Activation::Smooth1Norm { eps }, nr)?.add_subclass(Self))
    }
}

/// `sqrt(|r|^2 + eps)`.
#[pyclass(name = "ActivationModelSmooth2Norm", module = "memmo", extends = PyActivation, frozen)]
pub struct PyActSmooth2;
#[pymethods]
impl PyActSmooth2 {
    #[new]
    #[pyo3(signature = (nr, eps=1.0))]
    fn new(nr: usize, eps: f64) -> PyResult<PyClassInitializer<Self>> {
        Ok(activation_init(Activation::Smooth2Norm { eps }, nr)?.add_subclass(Self))
    }
}

/// `0.5 (|r| - alpha)^2` inside the ball of radius alpha.
#[pyclass(name = "ActivationModel2NormBarrier", module = "memmo", extends = PyActivation, frozen)]
pub struct PyAct2NormBarrier;
#[pymethods]
impl PyAct2NormBarrier {
    #[new]
    #[pyo3(signature = (nr, alpha=0.1))]
    fn new(nr: usize, alpha: f64) -> PyResult<PyClassInitializer<Self>> {
        Ok(activation_init(Activation::NormBarrier { alpha }, nr)?.add_subclass(Self))
    }
}

// ----------------------------------------------------------------------------------- residuals
/// Base class of residual models.
#[pyclass(name = "ResidualModelAbstract", module = "memmo", subclass, frozen)]
pub struct PyResidual {
    pub inner: Arc<dyn res::ResidualModel>,
}

#[pymethods]
impl PyResidual {
    #[getter]
    fn nr(&self) -> usize {
        self.inner.nr()
    }
    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind()
    }
    /// The reference (target) of the residual.
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.inner.reference().map(|r| arr1(py, &r)).ok_or_else(|| PyValueError::new_err(format!("the {} residual has no reference", self.inner.kind())))
    }
    #[setter]
    fn set_reference(&self, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let v = reference_arg(value)?;
        self.inner.set_reference(&v).pyr()
    }
}

fn reference_arg(value: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let np = value.py().import("numpy")?;
    let a = np.call_method1("asarray", (value, "float64"))?;
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    if shape == [4, 4] {
        let m = se3_arg(value, "reference")?;
        let mut v = m.rotation.as_slice().to_vec();
        v.extend_from_slice(m.translation.as_slice());
        return Ok(v);
    }
    if shape == [3, 3] {
        let m = mat_arg(value, "reference", Some(3), Some(3))?;
        return Ok(m.as_slice().to_vec());
    }
    vec_arg(value, "reference", None)
}

fn residual_init(r: Arc<dyn res::ResidualModel>) -> PyClassInitializer<PyResidual> {
    PyClassInitializer::from(PyResidual { inner: r })
}

/// `x (-) x_ref`.
#[pyclass(name = "ResidualModelState", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResState;
#[pymethods]
impl PyResState {
    #[new]
    #[pyo3(signature = (state, xref=None, nu=None))]
    fn new(state: &PyState, xref: Option<&Bound<'_, PyAny>>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let x = match xref {
            Some(x) if !x.is_instance_of::<pyo3::types::PyInt>() => vec_arg(x, "xref", Some(state.inner.nx))?,
            _ => state.inner.zero().as_slice().to_vec(),
        };
        Ok(residual_init(Arc::new(res::ResidualState::new(&state.inner, &x).pyr()?)).add_subclass(Self))
    }
}

/// `u - u_ref`.
#[pyclass(name = "ResidualModelControl", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResControl;
#[pymethods]
impl PyResControl {
    #[new]
    #[pyo3(signature = (state, uref_or_nu))]
    fn new(state: &PyState, uref_or_nu: &Bound<'_, PyAny>) -> PyResult<PyClassInitializer<Self>> {
        let _ = state;
        let u = if let Ok(nu) = uref_or_nu.extract::<usize>() { vec![0.0; nu] } else { vec_arg(uref_or_nu, "uref", None)? };
        Ok(residual_init(Arc::new(res::ResidualControl::new(&u).pyr()?)).add_subclass(Self))
    }
}

/// `S^T u - g(q)`.
#[pyclass(name = "ResidualModelControlGrav", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResControlGrav;
#[pymethods]
impl PyResControlGrav {
    #[new]
    #[pyo3(signature = (state, nu=None))]
    fn new(state: &PyState, nu: Option<usize>) -> PyClassInitializer<Self> {
        let _ = nu;
        residual_init(Arc::new(res::ResidualControlGrav::new(state.inner.nv))).add_subclass(Self)
    }
}

/// Frame translation towards a target.
#[pyclass(name = "ResidualModelFrameTranslation", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResFrameTranslation;
#[pymethods]
impl PyResFrameTranslation {
    #[new]
    #[pyo3(signature = (state, frame_id, xref, nu=None))]
    fn new(state: &PyState, frame_id: usize, xref: &Bound<'_, PyAny>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let p = vec3_arg(xref, "xref")?;
        Ok(residual_init(Arc::new(res::ResidualFrameTranslation::new(state.inner.model(), frame_id, [p.x, p.y, p.z]).pyr()?)).add_subclass(Self))
    }
}

/// Frame placement (SE3 log) towards a target.
#[pyclass(name = "ResidualModelFramePlacement", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResFramePlacement;
#[pymethods]
impl PyResFramePlacement {
    #[new]
    #[pyo3(signature = (state, frame_id, pref, nu=None))]
    fn new(state: &PyState, frame_id: usize, pref: &Bound<'_, PyAny>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let m = se3_arg(pref, "pref")?;
        Ok(residual_init(Arc::new(res::ResidualFramePlacement::new(state.inner.model(), frame_id, m).pyr()?)).add_subclass(Self))
    }
}

/// Frame rotation (SO3 log) towards a target.
#[pyclass(name = "ResidualModelFrameRotation", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResFrameRotation;
#[pymethods]
impl PyResFrameRotation {
    #[new]
    #[pyo3(signature = (state, frame_id, rref, nu=None))]
    fn new(state: &PyState, frame_id: usize, rref: &Bound<'_, PyAny>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let m = mat_arg(rref, "rref", Some(3), Some(3))?;
        let r = Mat3::from_fn(|i, j| m[(i, j)]);
        Ok(residual_init(Arc::new(res::ResidualFrameRotation::new(state.inner.model(), frame_id, r).pyr()?)).add_subclass(Self))
    }
}

/// Frame velocity in a reference frame.
#[pyclass(name = "ResidualModelFrameVelocity", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResFrameVelocity;
#[pymethods]
impl PyResFrameVelocity {
    #[new]
    #[pyo3(signature = (state, frame_id, vref, reference="local", nu=None))]
    fn new(state: &PyState, frame_id: usize, vref: &Bound<'_, PyAny>, reference: &str, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let v = vec_arg(vref, "vref", Some(6))?;
        let rf: ReferenceFrame = reference.parse().py()?;
        let arr = [v[0], v[1], v[2], v[3], v[4], v[5]];
        Ok(residual_init(Arc::new(res::ResidualFrameVelocity::new(state.inner.model(), frame_id, arr, rf).pyr()?)).add_subclass(Self))
    }
}

/// Centre-of-mass position.
#[pyclass(name = "ResidualModelCoMPosition", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResCoM;
#[pymethods]
impl PyResCoM {
    #[new]
    #[pyo3(signature = (state, cref, nu=None))]
    fn new(state: &PyState, cref: &Bound<'_, PyAny>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = (state, nu);
        let c = vec3_arg(cref, "cref")?;
        Ok(residual_init(Arc::new(res::ResidualCoMPosition::new([c.x, c.y, c.z]).pyr()?)).add_subclass(Self))
    }
}

/// Centre-of-mass velocity.
#[pyclass(name = "ResidualModelCoMVelocity", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResCoMVel;
#[pymethods]
impl PyResCoMVel {
    #[new]
    #[pyo3(signature = (state, vref, nu=None))]
    fn new(state: &PyState, vref: &Bound<'_, PyAny>, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = (state, nu);
        let c = vec3_arg(vref, "vref")?;
        Ok(residual_init(Arc::new(res::ResidualCoMVelocity::new([c.x, c.y, c.z]).pyr()?)).add_subclass(Self))
    }
}

/// Contact force/wrench of the contact on a frame.
#[pyclass(name = "ResidualModelContactForce", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResContactForce;
#[pymethods]
impl PyResContactForce {
    #[new]
    #[pyo3(signature = (state, frame_id, fref, nc, nu=None))]
    fn new(state: &PyState, frame_id: usize, fref: &Bound<'_, PyAny>, nc: usize, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        let kind = match nc {
            6 => ContactType::Six,
            3 => ContactType::Three,
            _ => return Err(PyValueError::new_err("nc must be 6 or 3")),
        };
        if frame_id >= state.inner.model().nframes() {
            return Err(PyValueError::new_err(format!("frame index {frame_id} out of range")));
        }
        let f = vec_arg(fref, "fref", None)?;
        let f = if f.len() == 6 && nc == 3 { f[..3].to_vec() } else { f };
        Ok(residual_init(Arc::new(res::ResidualContactForce::new(frame_id, kind, &f).pyr()?)).add_subclass(Self))
    }
}

/// The linearised wrench cone of a rectangular sole.
#[pyclass(name = "WrenchCone", module = "memmo", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyWrenchCone {
    inner: res::WrenchCone,
}
#[pymethods]
impl PyWrenchCone {
    #[new]
    #[pyo3(signature = (rot, mu, box_, nf=4, inner_appr=true, min_nforce=0.0, max_nforce=f64::INFINITY))]
    fn new(rot: &Bound<'_, PyAny>, mu: f64, box_: &Bound<'_, PyAny>, nf: usize, inner_appr: bool, min_nforce: f64, max_nforce: f64) -> PyResult<Self> {
        let r = mat_arg(rot, "rot", Some(3), Some(3))?;
        let b = vec_arg(box_, "box", Some(2))?;
        let r = Mat3::from_fn(|i, j| r[(i, j)]);
        Ok(Self { inner: res::WrenchCone::new(&r, mu, [b[0], b[1]], nf, inner_appr, min_nforce, max_nforce).pyr()? })
    }
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.a)
    }
    #[getter]
    fn lb<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.lb)
    }
    #[getter]
    fn ub<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.ub)
    }
}

/// `A lambda` (or `A (lambda - lambda_ref)`) with a wrench cone.
#[pyclass(name = "ResidualModelContactWrenchCone", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResWrenchCone;
#[pymethods]
impl PyResWrenchCone {
    #[new]
    #[pyo3(signature = (state, frame_id, cone, nu=None, fref=None))]
    fn new(state: &PyState, frame_id: usize, cone: PyWrenchCone, nu: Option<usize>, fref: Option<&Bound<'_, PyAny>>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        if frame_id >= state.inner.model().nframes() {
            return Err(PyValueError::new_err(format!("frame index {frame_id} out of range")));
        }
        let r: Arc<dyn res::ResidualModel> = match fref {
            Some(f) => {
                let f = vec_arg(f, "fref", Some(6))?;
                Arc::new(res::ResidualContactWrenchCone::tracking(frame_id, &cone.inner, [f[0], f[1], f[2], f[3], f[4], f[5]]).pyr()?)
            }
            None => Arc::new(res::ResidualContactWrenchCone::new(frame_id, &cone.inner)),
        };
        Ok(residual_init(r).add_subclass(Self))
    }
}

/// The CoP support region of a rectangular sole.
#[pyclass(name = "CoPSupport", module = "memmo", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyCoPSupport {
    r: Mat3,
    box_: [f64; 2],
    a: DMatrix<f64>,
    lb: DVector<f64>,
    ub: DVector<f64>,
}
#[pymethods]
impl PyCoPSupport {
    #[new]
    fn new(rot: &Bound<'_, PyAny>, box_: &Bound<'_, PyAny>) -> PyResult<Self> {
        let r = mat_arg(rot, "rot", Some(3), Some(3))?;
        let b = vec_arg(box_, "box", Some(2))?;
        let r = Mat3::from_fn(|i, j| r[(i, j)]);
        let (a, lb, ub) = res::cop_support(&r, [b[0], b[1]]).pyr()?;
        Ok(Self { r, box_: [b[0], b[1]], a, lb, ub })
    }
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.a)
    }
    #[getter]
    fn lb<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.lb)
    }
    #[getter]
    fn ub<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.ub)
    }
}

/// `A_cop lambda` (keep the local CoP in the sole).
#[pyclass(name = "ResidualModelContactCoPPosition", module = "memmo", extends = PyResidual, frozen)]
pub struct PyResCoP;
#[pymethods]
impl PyResCoP {
    #[new]
    #[pyo3(signature = (state, frame_id, cop, nu=None))]
    fn new(state: &PyState, frame_id: usize, cop: PyCoPSupport, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        if frame_id >= state.inner.model().nframes() {
            return Err(PyValueError::new_err(format!("frame index {frame_id} out of range")));
        }
        Ok(residual_init(Arc::new(res::ResidualContactCoP::new(frame_id, &cop.r, cop.box_).pyr()?)).add_subclass(Self))
    }
}

// ----------------------------------------------------------------------------------- costs
/// A residual with an activation.
#[pyclass(name = "CostModelResidual", module = "memmo", frozen)]
pub struct PyCostResidual {
    inner: mpc::CostModelResidual,
}
#[pymethods]
impl PyCostResidual {
    /// `CostModelResidual(state, activation, residual)` or `CostModelResidual(state, residual)`.
    #[new]
    #[pyo3(signature = (state, a, b=None))]
    fn new(state: &PyState, a: &Bound<'_, PyAny>, b: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let _ = state;
        let (act, r) = match b {
            Some(r) => (Some(a.cast::<PyActivation>().map_err(|_| PyValueError::new_err("expected an activation model"))?.get().inner.clone()), r),
            None => (None, a),
        };
        let r = r.cast::<PyResidual>().map_err(|_| PyValueError::new_err("expected a residual model"))?.get().inner.clone();
        let inner = match act {
            Some(a) => mpc::CostModelResidual::new(r, a).pyr()?,
            None => mpc::CostModelResidual::quad(r),
        };
        Ok(Self { inner })
    }
}

enum Slot<T> {
    Building(T),
    Frozen(Arc<T>),
}

impl<T> Slot<T> {
    fn freeze(&mut self) -> Arc<T>
    where
        T: Default,
    {
        if let Slot::Building(b) = self {
            let v = std::mem::take(b);
            *self = Slot::Frozen(Arc::new(v));
        }
        match self {
            Slot::Frozen(a) => a.clone(),
            Slot::Building(_) => unreachable!("frozen above"),
        }
    }
}

/// A named sum of weighted costs.
#[pyclass(name = "CostModelSum", module = "memmo")]
pub struct PyCostSum {
    slot: Mutex<Slot<mpc::CostModelSum>>,
    nu: usize,
}

impl PyCostSum {
    fn with<R>(&self, f: impl FnOnce(&mpc::CostModelSum) -> R) -> PyResult<R> {
        let g = self.slot.lock().map_err(lock_err)?;
        Ok(match &*g {
            Slot::Building(b) => f(b),
            Slot::Frozen(a) => f(a),
        })
    }
    pub fn frozen(&self) -> PyResult<Arc<mpc::CostModelSum>> {
        Ok(self.slot.lock().map_err(lock_err)?.freeze())
    }
}

#[pymethods]
impl PyCostSum {
    #[new]
    #[pyo3(signature = (state, nu=None))]
    fn new(state: &PyState, nu: Option<usize>) -> Self {
        Self { slot: Mutex::new(Slot::Building(mpc::CostModelSum::new())), nu: nu.unwrap_or(state.inner.nv) }
    }
    /// Adds a named term (only before the sum is used by an action model).
    #[pyo3(signature = (name, cost, weight, active=true))]
    fn add_cost(&self, name: &str, cost: &PyCostResidual, weight: f64, active: bool) -> PyResult<()> {
        let mut g = self.slot.lock().map_err(lock_err)?;
        match &mut *g {
            Slot::Building(b) => {
                b.add_cost(name, cost.inner.clone(), weight).pyr()?;
                if !active {
                    b.change_cost_status(name, false).pyr()?;
                }
                Ok(())
            }
            Slot::Frozen(_) => Err(PyValueError::new_err("costs cannot be added once the sum is used by an action model")),
        }
    }
    /// Switches a term on or off.
    fn change_cost_status(&self, name: &str, active: bool) -> PyResult<()> {
        self.with(|c| c.change_cost_status(name, active))?.pyr()
    }
    /// Changes a term's weight.
    fn set_weight(&self, name: &str, weight: f64) -> PyResult<()> {
        self.with(|c| c.set_weight(name, weight))?.pyr()
    }
    /// The term's weight.
    fn weight(&self, name: &str) -> PyResult<f64> {
        self.with(|c| c.item(name).map(|i| i.weight()))?.pyr()
    }
    /// Whether the term is active.
    fn is_active(&self, name: &str) -> PyResult<bool> {
        self.with(|c| c.item(name).map(|i| i.active()))?.pyr()
    }
    /// Names of the terms.
    #[getter]
    fn names(&self) -> PyResult<Vec<String>> {
        self.with(|c| c.items().iter().map(|i| i.name.clone()).collect())
    }
    /// Sets the reference of the named term's residual.
    fn set_reference(&self, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let v = reference_arg(value)?;
        self.with(|c| c.item(name).and_then(|i| i.cost.residual.set_reference(&v)))?.pyr()
    }
    #[getter]
    fn nu(&self) -> usize {
        self.nu
    }
}

// ----------------------------------------------------------------------------------- contacts
/// Base class of rigid contacts.
#[pyclass(name = "ContactModelAbstract", module = "memmo", subclass, frozen)]
pub struct PyContact {
    inner: Contact,
}

#[pymethods]
impl PyContact {
    #[getter]
    fn nc(&self) -> usize {
        self.inner.kind.dim()
    }
    #[getter]
    fn frame_id(&self) -> usize {
        self.inner.frame
    }
}

fn check_local(reference: &str) -> PyResult<()> {
    match reference.to_ascii_lowercase().as_str() {
        "local" => Ok(()),
        other => Err(PyValueError::new_err(format!("only LOCAL contacts are supported, got '{other}'"))),
    }
}

fn gains_arg(g: Option<&Bound<'_, PyAny>>) -> PyResult<[f64; 2]> {
    match g {
        None => Ok([0.0, 0.0]),
        Some(g) => {
            let v = vec_arg(g, "gains", Some(2))?;
            Ok([v[0], v[1]])
        }
    }
}

/// A rigid 6D contact holding a frame at a placement.
#[pyclass(name = "ContactModel6D", module = "memmo", extends = PyContact, frozen)]
pub struct PyContact6D;
#[pymethods]
impl PyContact6D {
    #[new]
    #[pyo3(signature = (state, frame_id, pref, reference="local", nu=None, gains=None))]
    fn new(
        state: &PyState,
        frame_id: usize,
        pref: &Bound<'_, PyAny>,
        reference: &str,
        nu: Option<usize>,
        gains: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        check_local(reference)?;
        if frame_id >= state.inner.model().nframes() {
            return Err(PyValueError::new_err(format!("frame index {frame_id} out of range")));
        }
        let m = se3_arg(pref, "pref")?;
        let name = state.inner.model().frames[frame_id].name.clone();
        Ok(PyClassInitializer::from(PyContact { inner: Contact::six_d(&name, frame_id, m, gains_arg(gains)?) }).add_subclass(Self))
    }
}

/// A rigid 3D point contact.
#[pyclass(name = "ContactModel3D", module = "memmo", extends = PyContact, frozen)]
pub struct PyContact3D;
#[pymethods]
impl PyContact3D {
    #[new]
    #[pyo3(signature = (state, frame_id, xref, reference="local", nu=None, gains=None))]
    fn new(
        state: &PyState,
        frame_id: usize,
        xref: &Bound<'_, PyAny>,
        reference: &str,
        nu: Option<usize>,
        gains: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        check_local(reference)?;
        if frame_id >= state.inner.model().nframes() {
            return Err(PyValueError::new_err(format!("frame index {frame_id} out of range")));
        }
        let p = vec3_arg(xref, "xref")?;
        let name = state.inner.model().frames[frame_id].name.clone();
        Ok(PyClassInitializer::from(PyContact { inner: Contact::three_d(&name, frame_id, p, gains_arg(gains)?) }).add_subclass(Self))
    }
}

/// A named set of contacts.
#[pyclass(name = "ContactModelMultiple", module = "memmo")]
pub struct PyContacts {
    slot: Mutex<Slot<mpc::ContactModelMultiple>>,
    model: Arc<memmo_dynamics::Model>,
}

impl PyContacts {
    pub fn frozen(&self) -> PyResult<Arc<mpc::ContactModelMultiple>> {
        Ok(self.slot.lock().map_err(lock_err)?.freeze())
    }
}

#[pymethods]
impl PyContacts {
    #[new]
    #[pyo3(signature = (state, nu=None))]
    fn new(state: &PyState, nu: Option<usize>) -> Self {
        let _ = nu;
        Self { slot: Mutex::new(Slot::Building(mpc::ContactModelMultiple::new())), model: state.inner.model().clone() }
    }
    /// Adds a named contact (only before use by an action model).
    #[pyo3(signature = (name, contact, active=true))]
    fn add_contact(&self, name: &str, contact: &Bound<'_, PyContact>, active: bool) -> PyResult<()> {
        let mut g = self.slot.lock().map_err(lock_err)?;
        match &mut *g {
            Slot::Building(b) => b.add_contact(&self.model, name, contact.get().inner.clone(), active).pyr(),
            Slot::Frozen(_) => Err(PyValueError::new_err("contacts cannot be added once the set is used by an action model")),
        }
    }
    /// Activates or deactivates a contact.
    fn change_contact_status(&self, name: &str, active: bool) -> PyResult<()> {
        let g = self.slot.lock().map_err(lock_err)?;
        match &*g {
            Slot::Building(b) => b.change_contact_status(name, active).pyr(),
            Slot::Frozen(a) => a.change_contact_status(name, active).pyr(),
        }
    }
}

// ----------------------------------------------------------------------------------- action models
/// Base class of differential action models.
#[pyclass(name = "DifferentialActionModelAbstract", module = "memmo", subclass, frozen)]
pub struct PyDam {
    pub inner: Arc<mpc::DifferentialActionModel>,
}

/// Buffers of a differential action model.
#[pyclass(name = "DifferentialActionData", module = "memmo")]
pub struct PyDamData {
    inner: mpc::DamData,
}

#[pymethods]
impl PyDam {
    #[getter]
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    fn create_data(&self) -> PyDamData {
        PyDamData { inner: self.inner.create_data() }
    }
    #[pyo3(signature = (data, x, u=None))]
    fn calc(&self, mut data: PyRefMut<'_, PyDamData>, x: &Bound<'_, PyAny>, u: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x = vec_arg(x, "x", Some(self.inner.state.nx))?;
        let u = u.map(|u| vec_arg(u, "u", Some(self.inner.nu()))).transpose()?;
        self.inner.calc(&mut data.inner, &x, u.as_deref()).pyr()
    }
    #[pyo3(signature = (data, x, u=None))]
    fn calc_diff(&self, mut data: PyRefMut<'_, PyDamData>, x: &Bound<'_, PyAny>, u: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x = vec_arg(x, "x", Some(self.inner.state.nx))?;
        let u = u.map(|u| vec_arg(u, "u", Some(self.inner.nu()))).transpose()?;
        self.inner.calc_diff(&mut data.inner, &x, u.as_deref()).pyr()
    }
    /// Residual value and Jacobians `(r, Rx, Ru)` of the named cost in `data`.
    fn residual<'py>(
        &self,
        py: Python<'py>,
        data: PyRef<'_, PyDamData>,
        name: &str,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let idx = self.inner.costs.items().iter().position(|c| c.name == name).ok_or_else(|| PyKeyError::new_err(format!("unknown cost '{name}'")))?;
        let rd = &data.inner.costs.terms[idx].residual;
        Ok((dvec(py, &rd.r), arr2(py, &rd.rx)?, arr2(py, &rd.ru)?))
    }
}

#[pymethods]
impl PyDamData {
    #[getter]
    fn xout<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.xout)
    }
    #[getter(Fx)]
    fn fx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.fx)
    }
    #[getter(Fu)]
    fn fu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.fu)
    }
    #[getter]
    fn cost(&self) -> f64 {
        self.inner.cost
    }
    #[getter(Lx)]
    fn lx<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.lx)
    }
    #[getter(Lu)]
    fn lu<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.lu)
    }
    #[getter(Lxx)]
    fn lxx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.lxx)
    }
    #[getter(Lxu)]
    fn lxu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.lxu)
    }
    #[getter(Luu)]
    fn luu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.luu)
    }
    /// Contact forces of the active contacts (stacked), after calc.
    #[getter]
    fn contact_forces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        match &self.inner.contacts {
            Some(c) => dvec(py, &c.data.lambda),
            None => arr1(py, &[]),
        }
    }
}

/// Free forward dynamics with costs.
#[pyclass(name = "DifferentialActionModelFreeFwdDynamics", module = "memmo", extends = PyDam, frozen)]
pub struct PyDamFree;
#[pymethods]
impl PyDamFree {
    #[new]
    fn new(state: &PyState, actuation: &Bound<'_, PyAny>, costs: &PyCostSum) -> PyResult<PyClassInitializer<Self>> {
        let a = actuation_arg(actuation)?;
        let dam = mpc::DifferentialActionModel::free(state.inner.clone(), a, costs.frozen()?).pyr()?;
        Ok(PyClassInitializer::from(PyDam { inner: Arc::new(dam) }).add_subclass(Self))
    }
}

/// Contact forward dynamics with costs.
#[pyclass(name = "DifferentialActionModelContactFwdDynamics", module = "memmo", extends = PyDam, frozen)]
pub struct PyDamContact;
#[pymethods]
impl PyDamContact {
    #[new]
    #[pyo3(signature = (state, actuation, contacts, costs, damping=0.0, enable_force=true))]
    fn new(
        state: &PyState,
        actuation: &Bound<'_, PyAny>,
        contacts: &PyContacts,
        costs: &PyCostSum,
        damping: f64,
        enable_force: bool,
    ) -> PyResult<PyClassInitializer<Self>> {
        let _ = enable_force;
        let a = actuation_arg(actuation)?;
        let dam = mpc::DifferentialActionModel::contact(state.inner.clone(), a, contacts.frozen()?, costs.frozen()?, damping).pyr()?;
        Ok(PyClassInitializer::from(PyDam { inner: Arc::new(dam) }).add_subclass(Self))
    }
}

/// Euler-integrated action model.
#[pyclass(name = "IntegratedActionModelEuler", module = "memmo", frozen)]
pub struct PyIam {
    pub inner: Arc<mpc::IntegratedActionModelEuler>,
}

/// Buffers of an integrated action model.
#[pyclass(name = "ActionData", module = "memmo")]
pub struct PyActionData {
    inner: mpc::ActionData,
}

#[pymethods]
impl PyIam {
    #[new]
    #[pyo3(signature = (dam, dt=1e-3))]
    fn new(dam: &Bound<'_, PyDam>, dt: f64) -> PyResult<Self> {
        Ok(Self { inner: Arc::new(mpc::IntegratedActionModelEuler::new(dam.get().inner.clone(), dt).pyr()?) })
    }
    #[getter]
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt
    }
    #[getter]
    fn differential(&self) -> PyDam {
        PyDam { inner: self.inner.dam.clone() }
    }
    fn create_data(&self) -> PyActionData {
        PyActionData { inner: self.inner.create_data() }
    }
    /// Running step (`u` given) or terminal cost (`u = None`).
    #[pyo3(signature = (data, x, u=None))]
    fn calc(&self, mut data: PyRefMut<'_, PyActionData>, x: &Bound<'_, PyAny>, u: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x = vec_arg(x, "x", Some(self.inner.nx()))?;
        match u {
            Some(u) => {
                let u = vec_arg(u, "u", Some(self.inner.nu()))?;
                self.inner.calc(&mut data.inner, &x, &u).pyr()
            }
            None => self.inner.calc_terminal(&mut data.inner, &x).pyr(),
        }
    }
    #[pyo3(signature = (data, x, u=None))]
    fn calc_diff(&self, mut data: PyRefMut<'_, PyActionData>, x: &Bound<'_, PyAny>, u: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let x = vec_arg(x, "x", Some(self.inner.nx()))?;
        match u {
            Some(u) => {
                let u = vec_arg(u, "u", Some(self.inner.nu()))?;
                self.inner.calc_diff(&mut data.inner, &x, &u).pyr()
            }
            None => self.inner.calc_diff_terminal(&mut data.inner, &x).pyr(),
        }
    }
    /// Quasi-static control at `x` (zero velocity).
    #[pyo3(signature = (data, x, maxiter=100, tol=1e-9))]
    fn quasi_static<'py>(
        &self,
        py: Python<'py>,
        mut data: PyRefMut<'_, PyActionData>,
        x: &Bound<'py, PyAny>,
        maxiter: usize,
        tol: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = vec_arg(x, "x", Some(self.inner.nx()))?;
        Ok(dvec(py, &self.inner.quasi_static(&mut data.inner, &x, maxiter, tol).pyr()?))
    }
}

#[pymethods]
impl PyActionData {
    #[getter]
    fn xnext<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.xnext)
    }
    #[getter]
    fn cost(&self) -> f64 {
        self.inner.cost
    }
    #[getter(Fx)]
    fn fx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.fx)
    }
    #[getter(Fu)]
    fn fu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.fu)
    }
    #[getter(Lx)]
    fn lx<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.lx)
    }
    #[getter(Lu)]
    fn lu<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.lu)
    }
    #[getter(Lxx)]
    fn lxx<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.lxx)
    }
    #[getter(Lxu)]
    fn lxu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.lxu)
    }
    #[getter(Luu)]
    fn luu<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.luu)
    }
    /// The differential model's buffers.
    #[getter]
    fn differential(&self) -> PyDamData {
        PyDamData { inner: self.inner.dam.clone() }
    }
}

// ----------------------------------------------------------------------------------- problem & solver
fn traj_arg(obj: &Bound<'_, PyAny>, name: &str, sizes: &[usize]) -> PyResult<Vec<DVector<f64>>> {
    let list: Vec<Bound<'_, PyAny>> = obj.try_iter()?.collect::<PyResult<_>>()?;
    if list.len() != sizes.len() {
        return Err(PyValueError::new_err(format!("{name} has {} entries, expected {}", list.len(), sizes.len())));
    }
    list.iter().enumerate().map(|(i, x)| Ok(DVector::from_vec(vec_arg(x, &format!("{name}[{i}]"), Some(sizes[i]))?))).collect()
}

/// `None` for a missing or empty sequence (Crocoddyl's default warm start).
fn non_empty<'a, 'py>(a: Option<&'a Bound<'py, PyAny>>) -> Option<&'a Bound<'py, PyAny>> {
    a.filter(|x| x.len().map(|n| n > 0).unwrap_or(true))
}

/// [`traj_arg`] into reused buffers: C-contiguous float64 arrays are read in place (no
/// intermediate vector), anything else goes through [`vec_arg`].
fn traj_into(obj: &Bound<'_, PyAny>, name: &str, sizes: &[usize], dst: &mut Vec<DVector<f64>>) -> PyResult<()> {
    use numpy::{PyArrayMethods, PyUntypedArrayMethods};
    let n = obj.len()?;
    if n != sizes.len() {
        return Err(PyValueError::new_err(format!("{name} has {n} entries, expected {}", sizes.len())));
    }
    dst.resize_with(n, || DVector::zeros(0));
    for (i, (item, d)) in obj.try_iter()?.zip(dst.iter_mut()).enumerate() {
        let item = item?;
        let fast = item.cast::<PyArray1<f64>>().ok().filter(|a| a.is_c_contiguous());
        let Some(a) = fast else {
            *d = DVector::from_vec(vec_arg(&item, &format!("{name}[{i}]"), Some(sizes[i]))?);
            continue;
        };
        // SAFETY: the GIL is held and the slice is copied at once, so nothing can write to the
        // array while it is read.
        let v = unsafe { a.as_slice() }.map_err(|e| PyValueError::new_err(format!("{name}[{i}]: {e}")))?;
        crate::convert::check_values(|| format!("{name}[{i}]"), v, Some(sizes[i]))?;
        if d.len() != v.len() {
            *d = DVector::zeros(v.len());
        }
        d.as_mut_slice().copy_from_slice(v);
    }
    Ok(())
}

fn traj_out<'py>(py: Python<'py>, v: &[DVector<f64>]) -> PyResult<Bound<'py, PyList>> {
    PyList::new(py, v.iter().map(|x| dvec(py, x)))
}

fn mats_out<'py>(py: Python<'py>, v: &[DMatrix<f64>]) -> PyResult<Bound<'py, PyList>> {
    let items = v.iter().map(|x| arr2(py, x)).collect::<PyResult<Vec<_>>>()?;
    PyList::new(py, items)
}

/// A shooting problem. Several solvers may solve it (Crocoddyl's shared problem): each call of
/// a solver lends the problem to it for the call, so every solver sees its current `x0`, models
/// and references.
#[pyclass(name = "ShootingProblem", module = "memmo")]
pub struct PyProblem {
    /// `None` while a solver has it (a solve running with the GIL released).
    slot: Option<mpc::ShootingProblem>,
}

fn problem_busy() -> PyErr {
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

/// Registers the optimal-control API.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyState>()?;
    m.add_class::<PyActuationFull>()?;
    m.add_class::<PyActuationFloatingBase>()?;
    m.add_class::<PyActivation>()?;
    m.add_class::<PyActQuad>()?;
    m.add_class::<PyActWeightedQuad>()?;
    m.add_class::<PyActivationBounds>()?;
    m.add_class::<PyActQuadBarrier>()?;
    m.add_class::<PyActWQuadBarrier>()?;
    m.add_class::<PyActQuadFlatLog>()?;
    m.add_class::<PyActSmooth1>()?;
    m.add_class::<PyActSmooth2>()?;
    m.add_class::<PyAct2NormBarrier>()?;
    m.add_class::<PyResidual>()?;
    m.add_class::<PyResState>()?;
    m.add_class::<PyResControl>()?;
    m.add_class::<PyResControlGrav>()?;
    m.add_class::<PyResFrameTranslation>()?;
    m.add_class::<PyResFramePlacement>()?;
    m.add_class::<PyResFrameRotation>()?;
    m.add_class::<PyResFrameVelocity>()?;
    m.add_class::<PyResCoM>()?;
    m.add_class::<PyResCoMVel>()?;
    m.add_class::<PyResContactForce>()?;
    m.add_class::<PyWrenchCone>()?;
    m.add_class::<PyResWrenchCone>()?;
    m.add_class::<PyCoPSupport>()?;
    m.add_class::<PyResCoP>()?;
    m.add_class::<PyCostResidual>()?;
    m.add_class::<PyCostSum>()?;
    m.add_class::<PyContact>()?;
    m.add_class::<PyContact6D>()?;
    m.add_class::<PyContact3D>()?;
    m.add_class::<PyContacts>()?;
    m.add_class::<PyDam>()?;
    m.add_class::<PyDamData>()?;
    m.add_class::<PyDamFree>()?;
    m.add_class::<PyDamContact>()?;
    m.add_class::<PyIam>()?;
    m.add_class::<PyActionData>()?;
    m.add_class::<PyProblem>()?;
    m.add_class::<PySolver>()?;
    Ok(())
}
