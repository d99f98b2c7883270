//! Python bindings of the thesis' OCP builders (`memmo.ocp.reach/avoid/walk/push/stairs`, through
//! `memmo._core.ocp_*` functions taking a dict of keyword arguments) and of the collision and
//! locomotion residuals (`ResidualModelCapsulePair`, `ResidualModelFeetCollision`,
//! `ResidualModelPointDistances`, `ResidualModelFootHeight`, `ResidualModelHighFly`,
//! `ResidualModelHighFlySigmoid`, `ResidualModelContactCoPRatio`, `Capsule`).

mod handles;
mod kwargs;
mod manipulation;
mod push;
mod residuals;
mod stairs;
mod walk;

use crate::ocp::mpc_err;
use handles::{PyHorizon, PyOcpCollision, PyOcpCosts};
use manipulation::{ocp_avoid, ocp_avoid_scenario, ocp_reach};
use memmo_mpc::MpcError;
use push::ocp_push;
use pyo3::prelude::*;
use residuals::{
    bezier_swing, sigmoid_height, PyCapsule, PyResCapsulePair, PyResCoPRatio, PyResFeetCollision, PyResFootHeight, PyResHighFly, PyResHighFlySigmoid,
    PyResPointDistances,
};
use stairs::ocp_stairs;
use walk::ocp_walk;

pub(super) fn pyr<T>(r: Result<T, MpcError>) -> PyResult<T> {
    r.map_err(mpc_err)
}

/// Registers the builders and residual classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOcpCosts>()?;
    m.add_class::<PyOcpCollision>()?;
    m.add_class::<PyHorizon>()?;
    m.add_class::<PyCapsule>()?;
    m.add_class::<PyResCapsulePair>()?;
    m.add_class::<PyResFeetCollision>()?;
    m.add_class::<PyResPointDistances>()?;
    m.add_class::<PyResFootHeight>()?;
    m.add_class::<PyResHighFly>()?;
    m.add_class::<PyResHighFlySigmoid>()?;
    m.add_class::<PyResCoPRatio>()?;
    m.add_function(wrap_pyfunction!(ocp_reach, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_avoid, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_avoid_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_walk, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_push, m)?)?;
    m.add_function(wrap_pyfunction!(ocp_stairs, m)?)?;
    m.add_function(wrap_pyfunction!(sigmoid_height, m)?)?;
    m.add_function(wrap_pyfunction!(bezier_swing, m)?)?;
    Ok(())
}
