//! `memmo.ocp.stairs` (mirrors `memmo_mpc::ocp::stairs`).

use crate::ocp::mpc_err;
use memmo_mpc::ocp;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::kwargs::{contact_params, footsteps_arg, overlay_dict, state_weights, Kw};
use super::walk::loco_out;

/// `memmo.ocp.stairs(**kwargs)` (thesis Sec. 6.2.2); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
pub(super) fn ocp_stairs<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "stairs");
    let mut p = ocp::StairsParams::default();
    kw.grid(&mut p.model, &mut p.x0, &mut p.horizon, &mut p.dt)?;
    kw.f64("t_single", &mut p.t_single)?;
    kw.f64("t_double", &mut p.t_double)?;
    if let Some(f) = kw.get("footsteps")? {
        p.footsteps = Some(footsteps_arg(&f)?);
    }
    if let Some(v) = kw.get("staircase")? {
        overlay_dict("staircase", &v, &mut p.staircase)?;
    }
    kw.usize("initial_standing_knots", &mut p.initial_standing_knots)?;
    kw.f64("landing_height", &mut p.landing_height)?;
    if let Some(v) = kw.get("weights")? {
        overlay_dict("weights", &v, &mut p.weights)?;
    }
    state_weights(&mut kw, &mut p.state_weights)?;
    kw.f64("gamma", &mut p.gamma)?;
    kw.f64("sigmoid_height_offset", &mut p.sigmoid_height_offset)?;
    kw.f64("sigmoid_x_offset", &mut p.sigmoid_x_offset)?;
    kw.f64("sigmoid_width", &mut p.sigmoid_width)?;
    kw.bool("sigmoid_one_sided", &mut p.sigmoid_one_sided)?;
    if let Some(d) = kw.arr::<2>("sigmoid_direction")? {
        p.sigmoid_direction = d;
    }
    if let Some(g) = kw.get("ground_height")? {
        p.ground_height = Some(g.extract::<f64>().map_err(|_| PyTypeError::new_err("ground_height must be a number"))?);
    }
    kw.f64("foot_alpha", &mut p.foot_alpha)?;
    contact_params(&mut kw, &mut p.contact)?;
    kw.feet_and_limits(&mut p.feet, &mut p.contact_gains, &mut p.limits_margin)?;
    kw.finish(&[])?;
    let l = py.detach(|| ocp::stairs(&p)).map_err(mpc_err)?;
    loco_out(py, l)
}
