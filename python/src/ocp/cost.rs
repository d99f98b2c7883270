//! Costs: a residual under an activation, and the weighted sum.

use super::*;
use memmo_mpc as mpc;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::sync::{Arc, Mutex};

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

pub(super) enum Slot<T> {
    Building(T),
    Frozen(Arc<T>),
}

impl<T> Slot<T> {
    pub(super) fn freeze(&mut self) -> Arc<T>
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
