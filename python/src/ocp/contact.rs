//! Contact models (6-D, 3-D) and their set.

use super::*;
use crate::convert::{se3_arg, vec3_arg, vec_arg};
use memmo_dynamics::Contact;
use memmo_mpc as mpc;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::sync::{Arc, Mutex};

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
