//! The state: `StateMultibody`.

use crate::convert::{arr1, dvec, vec_arg};
use crate::dynamics::PyModel;
use memmo_mpc as mpc;
use numpy::PyArray1;
use pyo3::prelude::*;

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
