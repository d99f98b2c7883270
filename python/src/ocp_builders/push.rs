//! `memmo.ocp.push` (mirrors `memmo_mpc::ocp::push`).

use crate::convert::mat_arg;
use crate::ocp::mpc_err;
use memmo_dynamics::spatial::Mat3;
use memmo_mpc::ocp;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::kwargs::{contact_params, overlay_dict, state_weights, Kw};
use super::walk::{loco_out, n_steps_arg};

/// `memmo.ocp.push(**kwargs)` (thesis Sec. 6.2.1); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
pub(super) fn ocp_push<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "push");
    let mut p = ocp::PushParams::default();
    kw.grid(&mut p.model, &mut p.x0, &mut p.horizon, &mut p.dt)?;
    kw.f64("t_single", &mut p.t_single)?;
    kw.f64("t_double", &mut p.t_double)?;
    n_steps_arg(&mut kw, &mut p.n_steps)?;
    kw.foot("first_swing", &mut p.first_swing)?;
    kw.usize("initial_standing_knots", &mut p.initial_standing_knots)?;
    p.com_target = kw.arr::<3>("com_target")?;
    if let Some(o) = kw.arr::<3>("com_offset")? {
        p.com_offset = o;
    }
    if let Some(v) = kw.get("weights")? {
        overlay_dict("weights", &v, &mut p.weights)?;
    }
    state_weights(&mut kw, &mut p.state_weights)?;
    kw.f64("gamma", &mut p.gamma)?;
    if let Some(g) = kw.get("ground_height")? {
        p.ground_height = Some(g.extract::<f64>().map_err(|_| PyTypeError::new_err("ground_height must be a number"))?);
    }
    kw.f64("feet_distance", &mut p.feet_distance)?;
    kw.f64("height_alpha", &mut p.height_alpha)?;
    kw.f64("com_eps", &mut p.com_eps)?;
    if let Some(r) = kw.get("foot_rotation")? {
        let m = mat_arg(&r, "foot_rotation", Some(3), Some(3))?;
        p.foot_rotation = Mat3::from_fn(|i, j| m[(i, j)]);
    }
    contact_params(&mut kw, &mut p.contact)?;
    kw.feet_and_limits(&mut p.feet, &mut p.contact_gains, &mut p.limits_margin)?;
    kw.finish(&[])?;
    let l = py.detach(|| ocp::push(&p)).map_err(mpc_err)?;
    loco_out(py, l)
}
