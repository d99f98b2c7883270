//! `memmo.ocp.walk` and what the locomotion builders share (mirrors `memmo_mpc::ocp::walk`).

use crate::ocp::mpc_err;
use memmo_mpc::ocp;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::handles::{knot_dict, ocp_dict, PyHorizon};
use super::kwargs::{contact_params, footsteps_arg, overlay_dict, state_weights, Kw};
use super::pyr;

pub(super) fn loco_out<'py>(py: Python<'py>, l: ocp::LocomotionOcp) -> PyResult<Bound<'py, PyDict>> {
    let d = ocp_dict(py, &l.ocp)?;
    let knots = l.knots().iter().map(|k| knot_dict(py, k)).collect::<PyResult<Vec<_>>>()?;
    d.set_item("knots", PyList::new(py, knots)?)?;
    d.set_item("horizon", Py::new(py, PyHorizon { inner: l.horizon })?)?;
    Ok(d)
}

pub(super) fn gait_arg(v: &Bound<'_, PyAny>) -> PyResult<ocp::Gait> {
    if let Ok(s) = v.extract::<String>() {
        return pyr(ocp::Gait::named(&s));
    }
    let mut g = ocp::Gait::gait1();
    overlay_dict("gait", v, &mut g)?;
    Ok(g)
}

pub(super) fn n_steps_arg(kw: &mut Kw<'_>, out: &mut Option<usize>) -> PyResult<()> {
    if let Some(v) = kw.get("n_steps")? {
        *out = Some(v.extract::<usize>().map_err(|_| PyValueError::new_err("n_steps must be a non-negative integer or None"))?);
    }
    Ok(())
}

/// `memmo.ocp.walk(**kwargs)` (thesis Sec. 5.2); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
pub(super) fn ocp_walk<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "walk");
    let mut p = ocp::WalkParams::default();
    kw.grid(&mut p.model, &mut p.x0, &mut p.horizon, &mut p.dt)?;
    if let Some(g) = kw.get("gait")? {
        p.gait = gait_arg(&g)?;
    }
    n_steps_arg(&mut kw, &mut p.n_steps)?;
    if let Some(f) = kw.get("footsteps")? {
        p.footsteps = Some(footsteps_arg(&f)?);
    }
    kw.foot("first_swing", &mut p.first_swing)?;
    kw.usize("initial_standing_knots", &mut p.initial_standing_knots)?;
    kw.f64("swing_apex", &mut p.swing_apex)?;
    kw.f64("landing_height", &mut p.landing_height)?;
    if let Some(v) = kw.get("weights")? {
        overlay_dict("weights", &v, &mut p.weights)?;
    }
    state_weights(&mut kw, &mut p.state_weights)?;
    kw.f64("foot_alpha", &mut p.foot_alpha)?;
    kw.bool("foot_cost_in_double_support", &mut p.foot_cost_in_double_support)?;
    contact_params(&mut kw, &mut p.contact)?;
    kw.feet_and_limits(&mut p.feet, &mut p.contact_gains, &mut p.limits_margin)?;
    kw.finish(&[])?;
    let l = py.detach(|| ocp::walk(&p)).map_err(mpc_err)?;
    loco_out(py, l)
}
