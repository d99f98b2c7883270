//! `memmo.ocp.reach`, `avoid` and `avoid_scenario` (mirrors `memmo_mpc::ocp::manipulation`).

use crate::convert::{arr1, json_to_py, py_to_json};
use crate::ocp::mpc_err;
use memmo_dynamics::Preset;
use memmo_mpc::ocp;
use memmo_scenario::AvoidScenario;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::handles::{ocp_dict, PyOcpCollision};
use super::kwargs::{dict_json, enum_arg, overlay, preset_arg, state_weights, Kw};

// ----------------------------------------------------------------------------------- builders
pub(super) const MANIP_KEYS: &[&str] = &[
    "robot",
    "model",
    "x0",
    "horizon",
    "dt",
    "target",
    "hand_frame",
    "hand_activation",
    "hand_alpha",
    "weights",
    "state_weights",
    "control",
    "feet",
    "contact_gains",
    "limits_margin",
    "velocity_limits_margin",
];

pub(super) fn reach_params(kw: &mut Kw<'_>, p: &mut ocp::ReachParams, collision_weights: Option<(&mut f64, &mut f64)>) -> PyResult<()> {
    let mut robot = String::new();
    kw.string("robot", &mut robot)?;
    if !robot.is_empty() {
        p.robot = preset_arg(&robot)?;
    }
    kw.grid(&mut p.model, &mut p.x0, &mut p.horizon, &mut p.dt)?;
    if let Some(t) = kw.arr::<3>("target")? {
        p.target = Some(t);
    }
    kw.string("hand_frame", &mut p.hand_frame)?;
    if let Some(a) = kw.get("hand_alpha")? {
        p.hand_alpha = Some(a.extract::<f64>().map_err(|_| PyTypeError::new_err("hand_alpha must be a number"))?);
    }
    if let Some(v) = kw.get("hand_activation")? {
        let s: String = v.extract().map_err(|_| PyTypeError::new_err("hand_activation must be 'log' or 'quad'"))?;
        match s.as_str() {
            "log" => {
                if p.hand_alpha.is_none() {
                    p.hand_alpha = Some(0.04);
                }
            }
            "quad" => p.hand_alpha = None,
            _ => return Err(PyValueError::new_err(format!("unknown hand_activation '{s}' (expected 'log' (a_L) or 'quad')"))),
        }
    }
    if let Some(v) = kw.get("weights")? {
        let mut patch = dict_json("weights", &v)?;
        // avoid's collision weights live beside the reaching ones
        if let Some((c, ct)) = collision_weights {
            for (key, out) in [("collision", c), ("collision_terminal", ct)] {
                if let Some(w) = patch.remove(key) {
                    *out = w.as_f64().ok_or_else(|| PyTypeError::new_err(format!("weights['{key}'] must be a number")))?;
                }
            }
        }
        overlay("weights", patch, &mut p.weights)?;
    }
    state_weights(kw, &mut p.state_weights)?;
    if let Some(c) = enum_arg(kw, "control")? {
        p.control = c;
    }
    kw.feet_and_limits(&mut p.feet, &mut p.contact_gains, &mut p.limits_margin)?;
    kw.f64("velocity_limits_margin", &mut p.velocity_limits_margin)?;
    Ok(())
}

pub(super) fn manip_out<'py>(py: Python<'py>, m: ocp::ManipulationOcp) -> PyResult<Bound<'py, PyDict>> {
    let d = ocp_dict(py, &m.ocp)?;
    d.set_item("target", arr1(py, &m.target))?;
    match (&m.collision, m.collision_threshold) {
        (Some(pair), Some(t)) => d.set_item("collision", Py::new(py, PyOcpCollision { model: m.ocp.model.clone(), pair: pair.clone(), threshold: t })?)?,
        _ => d.set_item("collision", py.None())?,
    }
    Ok(d)
}

/// `memmo.ocp.reach(**kwargs)` (thesis Sec. 4.3); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
pub(super) fn ocp_reach<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "reach");
    let mut p = ocp::ReachParams::default();
    reach_params(&mut kw, &mut p, None)?;
    kw.finish(MANIP_KEYS)?;
    let m = py.detach(|| ocp::reach(&p)).map_err(mpc_err)?;
    manip_out(py, m)
}

/// `memmo.ocp.avoid_scenario(robot)`: the avoid OCP's parameters as a library stores them.
#[pyfunction]
#[pyo3(signature = (robot="talos-arm6"))]
pub(super) fn ocp_avoid_scenario<'py>(py: Python<'py>, robot: &str) -> PyResult<Bound<'py, PyAny>> {
    let preset = preset_arg(robot)?;
    json_to_py(py, &AvoidScenario::for_free_flyer(preset == Preset::TalosWb22).to_json())
}

/// `memmo.ocp.avoid(**kwargs)` (thesis Sec. 7.3); see `memmo/ocp.py`.
#[pyfunction]
#[pyo3(signature = (kwargs=None))]
pub(super) fn ocp_avoid<'py>(py: Python<'py>, kwargs: Option<Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyDict>> {
    let mut kw = Kw::new(py, kwargs, "avoid");
    let mut p = ocp::AvoidParams::default();
    // a library's `ocp_params` (the scenario crate's type: unknown keys are errors); the other
    // keywords below override it
    if let Some(v) = kw.get("scenario")? {
        let s = AvoidScenario::from_json(&py_to_json(&v, "avoid: scenario")?).map_err(|e| PyValueError::new_err(format!("avoid: {e}")))?;
        p.set_scenario(&s);
    }
    // The robot decides the defaults of the reaching part (identical for arm6 and wb22).
    let (mut cw, mut cwt) = (p.collision_weight, p.collision_weight_terminal);
    reach_params(&mut kw, &mut p.reach, Some((&mut cw, &mut cwt)))?;
    p.collision_weight = cw;
    p.collision_weight_terminal = cwt;
    kw.bool("collision", &mut p.collision)?;
    if let Some(xy) = kw.arr::<2>("pole_xy")? {
        p.pole.x = xy[0];
        p.pole.y = xy[1];
    }
    kw.f64("pole_radius", &mut p.pole.radius)?;
    if let Some(z) = kw.arr::<2>("pole_z")? {
        p.pole.z = 0.5 * (z[0] + z[1]);
        p.pole.length = z[1] - z[0];
    } else if p.reach.model.as_ref().map_or(p.reach.robot == Preset::TalosWb22, |m| m.has_free_flyer()) {
        // a free flyer's pole stands on the floor (0 to 2 m in the world)
        p.pole.z = ocp::Pole::on_floor().z;
    }
    kw.string("elbow_frame", &mut p.elbow_frame)?;
    kw.f64("capsule_radius", &mut p.capsule_radius)?;
    kw.f64("d_min", &mut p.d_min)?;
    if let Some(v) = kw.get("collision_threshold")? {
        let s: String = v.extract().map_err(|_| PyTypeError::new_err("avoid: 'collision_threshold' must be 'axis' or 'surface'"))?;
        p.threshold = s.parse().map_err(|e| PyValueError::new_err(format!("avoid: {e}")))?;
    }
    kw.finish(MANIP_KEYS)?;
    let m = py.detach(|| ocp::avoid(&p)).map_err(mpc_err)?;
    manip_out(py, m)
}
