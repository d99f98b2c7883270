//! Residual models with Crocoddyl's names.

use super::*;
use crate::convert::{arr1, arr2, dvec, mat_arg, se3_arg, vec3_arg, vec_arg, OrPy};
use memmo_dynamics::spatial::Mat3;
use memmo_dynamics::{ContactType, ReferenceFrame};
use memmo_mpc::residual as res;
use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::sync::Arc;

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

pub(crate) fn reference_arg(value: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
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

pub(crate) fn residual_init(r: Arc<dyn res::ResidualModel>) -> PyClassInitializer<PyResidual> {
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
