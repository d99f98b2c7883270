//! The collision and locomotion residuals and the two trajectory helpers.

use crate::convert::{arr1, vec_arg};
use crate::dynamics::PyModel;
use crate::ocp::{residual_init, PyResidual, PyState};
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::Model;
use memmo_mpc::ocp;
use memmo_mpc::residual as res;
use numpy::PyArray1;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use std::sync::Arc;

use super::pyr;

// ----------------------------------------------------------------------------------- residuals
/// A capsule (segment + radius) on a body or fixed in the world.
#[pyclass(name = "Capsule", module = "memmo", frozen, from_py_object)]
#[derive(Clone)]
pub(super) struct PyCapsule {
    pub(super) inner: res::Capsule,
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
pub(super) struct PyResCapsulePair;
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
pub(super) struct PyResFeetCollision;
#[pymethods]
impl PyResFeetCollision {
    #[new]
    #[pyo3(signature = (state, left_frame, right_frame, half_length=0.1, nu=None))]
    fn new(state: &PyState, left_frame: usize, right_frame: usize, half_length: f64, nu: Option<usize>) -> PyResult<PyClassInitializer<Self>> {
        let _ = nu;
        Ok(residual_init(Arc::new(pyr(res::ResidualPointDistances::feet(state.inner.model(), left_frame, right_frame, half_length))?)).add_subclass(Self))
    }
}

pub(super) fn points_arg(model: &Model, v: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<res::BodyPoint>> {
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
pub(super) struct PyResPointDistances;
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
pub(super) struct PyResFootHeight;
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
pub(super) struct PyResHighFly;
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
pub(super) struct PyResHighFlySigmoid;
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
pub(super) struct PyResCoPRatio;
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
pub(super) fn sigmoid_height(x: f64, h: f64, x_h: f64, w: f64) -> PyResult<(f64, f64)> {
    if !(w > 0.0) {
        return Err(PyValueError::new_err("the sigmoid width w must be positive"));
    }
    Ok(res::sigmoid_height(x, h, x_h, w))
}

/// The minimum-jerk Bezier swing position at `tau` from `p0` to `p1` with an apex `apex` above
/// the chord.
#[pyfunction]
pub(super) fn bezier_swing<'py>(py: Python<'py>, p0: &Bound<'py, PyAny>, p1: &Bound<'py, PyAny>, apex: f64, tau: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (a, b) = (vec_arg(p0, "p0", Some(3))?, vec_arg(p1, "p1", Some(3))?);
    let p = ocp::bezier_swing(&Vec3::new(a[0], a[1], a[2]), &Vec3::new(b[0], b[1], b[2]), apex, tau);
    Ok(arr1(py, p.as_slice()))
}
