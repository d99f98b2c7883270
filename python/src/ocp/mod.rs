//! Python bindings of the optimal-control crate with Crocoddyl's class names (snake_case
//! methods), one file per layer of the chain as in `memmo_mpc`.

mod action;
mod activation;
mod actuation;
mod contact;
mod cost;
mod problem;
mod residual;
mod solver;
mod state;

pub(crate) use action::*;
pub(crate) use activation::*;
pub(crate) use actuation::*;
pub(crate) use contact::*;
pub(crate) use cost::*;
pub(crate) use problem::*;
pub(crate) use residual::*;
pub(crate) use solver::*;
pub(crate) use state::*;

use crate::convert::{arr2, dvec, vec_arg};
use memmo_mpc as mpc;
use mpc::MpcError;
use nalgebra::{DMatrix, DVector};
use numpy::PyArray1;
use pyo3::exceptions::{PyArithmeticError, PyKeyError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyList;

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

pub(crate) fn traj_out<'py>(py: Python<'py>, v: &[DVector<f64>]) -> PyResult<Bound<'py, PyList>> {
    PyList::new(py, v.iter().map(|x| dvec(py, x)))
}

fn mats_out<'py>(py: Python<'py>, v: &[DMatrix<f64>]) -> PyResult<Bound<'py, PyList>> {
    let items = v.iter().map(|x| arr2(py, x)).collect::<PyResult<Vec<_>>>()?;
    PyList::new(py, items)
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
