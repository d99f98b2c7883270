//! Activation models (quadratic, weighted, barriers, smooth norms).

use super::*;
use crate::convert::{dvec, vec_arg};
use memmo_mpc as mpc;
use mpc::Activation;
use nalgebra::DVector;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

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
