//! Actuation models: full and floating base.

use super::*;
use memmo_mpc as mpc;
use mpc::Actuation;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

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

pub(super) fn actuation_arg(obj: &Bound<'_, PyAny>) -> PyResult<Actuation> {
    if obj.cast::<PyActuationFull>().is_ok() {
        Ok(Actuation::Full)
    } else if obj.cast::<PyActuationFloatingBase>().is_ok() {
        Ok(Actuation::FloatingBase)
    } else {
        Err(PyValueError::new_err("expected ActuationModelFull or ActuationModelFloatingBase"))
    }
}
