//! Differential and integrated action models and their data.

use super::*;
use crate::convert::{arr1, arr2, dvec, vec_arg};
use memmo_mpc as mpc;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyKeyError;
use pyo3::prelude::*;
use std::sync::Arc;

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
