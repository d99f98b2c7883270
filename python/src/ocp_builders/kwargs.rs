//! Keyword arguments of the builders: unknown keys are errors, and the dict keywords go
//! through the serde form of the `memmo_mpc::ocp` parameter types.

use crate::convert::{py_to_json, se3_arg, vec_arg};
use crate::dynamics::PyModel;
use memmo_dynamics::spatial::{Mat3, Vec3};
use memmo_dynamics::{Model, Preset, SE3};
use memmo_mpc::ocp::{self, Foot, Footstep};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

use super::pyr;

// ----------------------------------------------------------------------------------- kwargs
/// Keyword arguments with tracking of the consumed keys (unknown keys are a TypeError).
pub(super) struct Kw<'py> {
    d: Bound<'py, PyDict>,
    used: Vec<String>,
    what: &'static str,
}

impl<'py> Kw<'py> {
    pub(super) fn new(py: Python<'py>, d: Option<Bound<'py, PyDict>>, what: &'static str) -> Self {
        Self { d: d.unwrap_or_else(|| PyDict::new(py)), used: Vec::new(), what }
    }
    /// The value of `key` (None when missing or None).
    pub(super) fn get(&mut self, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.used.push(key.to_string());
        match self.d.get_item(key)? {
            Some(v) if !v.is_none() => Ok(Some(v)),
            _ => Ok(None),
        }
    }
    pub(super) fn f64(&mut self, key: &str, out: &mut f64) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<f64>().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a number", self.what)))?;
        }
        Ok(())
    }
    pub(super) fn usize(&mut self, key: &str, out: &mut usize) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<usize>().map_err(|_| PyValueError::new_err(format!("{}: '{key}' must be a non-negative integer", self.what)))?;
        }
        Ok(())
    }
    pub(super) fn bool(&mut self, key: &str, out: &mut bool) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<bool>().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a bool", self.what)))?;
        }
        Ok(())
    }
    pub(super) fn string(&mut self, key: &str, out: &mut String) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            *out = v.extract::<String>().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a string", self.what)))?;
        }
        Ok(())
    }
    pub(super) fn arr<const N: usize>(&mut self, key: &str) -> PyResult<Option<[f64; N]>> {
        match self.get(key)? {
            Some(v) => {
                let x = vec_arg(&v, key, Some(N))?;
                let mut a = [0.0; N];
                a.copy_from_slice(&x);
                Ok(Some(a))
            }
            None => Ok(None),
        }
    }
    pub(super) fn model(&mut self, out: &mut Option<Arc<Model>>) -> PyResult<()> {
        if let Some(v) = self.get("model")? {
            let m = v.extract::<PyRef<'_, PyModel>>().map_err(|_| PyTypeError::new_err(format!("{}: 'model' must be a memmo.Model", self.what)))?;
            *out = Some(m.inner.clone());
        }
        Ok(())
    }
    pub(super) fn x0(&mut self, out: &mut Option<Vec<f64>>) -> PyResult<()> {
        if let Some(v) = self.get("x0")? {
            *out = Some(vec_arg(&v, "x0", None)?);
        }
        Ok(())
    }
    pub(super) fn feet(&mut self, out: &mut [String; 2]) -> PyResult<()> {
        if let Some(v) = self.get("feet")? {
            let f: (String, String) = v.extract().map_err(|_| PyTypeError::new_err(format!("{}: 'feet' must be two frame names (left, right)", self.what)))?;
            *out = [f.0, f.1];
        }
        Ok(())
    }
    pub(super) fn gains(&mut self, out: &mut [f64; 2]) -> PyResult<()> {
        if let Some(g) = self.arr::<2>("contact_gains")? {
            *out = g;
        }
        Ok(())
    }
    pub(super) fn foot(&mut self, key: &str, out: &mut Foot) -> PyResult<()> {
        if let Some(v) = self.get(key)? {
            let s: String = v.extract().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be 'left' or 'right'", self.what)))?;
            *out = pyr(Foot::parse(&s))?;
        }
        Ok(())
    }
    /// The keywords every builder starts with: `model`, `x0`, `horizon`, `dt`.
    pub(super) fn grid(&mut self, model: &mut Option<Arc<Model>>, x0: &mut Option<Vec<f64>>, horizon: &mut usize, dt: &mut f64) -> PyResult<()> {
        self.model(model)?;
        self.x0(x0)?;
        self.usize("horizon", horizon)?;
        self.f64("dt", dt)
    }
    /// The keywords every builder with feet ends with: `feet`, `contact_gains`, `limits_margin`.
    pub(super) fn feet_and_limits(&mut self, feet: &mut [String; 2], gains: &mut [f64; 2], limits_margin: &mut f64) -> PyResult<()> {
        self.feet(feet)?;
        self.gains(gains)?;
        self.f64("limits_margin", limits_margin)
    }
    pub(super) fn finish(self, valid: &[&str]) -> PyResult<()> {
        let mut unknown = Vec::new();
        for (k, _) in self.d.iter() {
            let k: String = k.extract()?;
            if !self.used.contains(&k) {
                unknown.push(k);
            }
        }
        if unknown.is_empty() {
            return Ok(());
        }
        let mut names: Vec<&str> = self.used.iter().map(|s| s.as_str()).chain(valid.iter().copied()).collect();
        names.sort();
        names.dedup();
        Err(PyTypeError::new_err(format!("{}() got unexpected keyword argument(s) {:?}; valid: {}", self.what, unknown, names.join(", "))))
    }
}

/// A dict keyword argument as a JSON object (the serde form the OCP parameter types read).
pub(super) fn dict_json(what: &str, v: &Bound<'_, PyAny>) -> PyResult<serde_json::Map<String, serde_json::Value>> {
    if !v.is_instance_of::<PyDict>() {
        return Err(PyTypeError::new_err(format!("{what} must be a dict")));
    }
    match py_to_json(v, what)? {
        serde_json::Value::Object(m) => Ok(m),
        _ => Err(PyTypeError::new_err(format!("{what} must be a dict with string keys"))),
    }
}

/// `patch` laid over `base`, object by object: what the patch leaves out keeps its value.
pub(super) fn merge_json(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(bv) => merge_json(bv, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, p) => *b = p,
    }
}

/// Lays `patch` over `current` through the parameter type's serde form (`deny_unknown_fields`):
/// an unknown key or a value of the wrong type is a ValueError naming it (with its path, e.g.
/// `state_weights['position']['legs']`), and `current` is left as it was.
pub(super) fn overlay<T: serde::Serialize + serde::de::DeserializeOwned>(
    what: &str,
    patch: serde_json::Map<String, serde_json::Value>,
    current: &mut T,
) -> PyResult<()> {
    let mut base = serde_json::to_value(&*current).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))?;
    merge_json(&mut base, serde_json::Value::Object(patch));
    *current = serde_path_to_error::deserialize(base).map_err(|e| {
        let at = e.path().to_string();
        let at = if at == "." { String::new() } else { format!("['{}']", at.replace('.', "']['")) };
        PyValueError::new_err(format!("{what}{at}: {}", e.inner()))
    })?;
    Ok(())
}

/// `overlay` of a dict keyword argument.
pub(super) fn overlay_dict<T: serde::Serialize + serde::de::DeserializeOwned>(what: &str, v: &Bound<'_, PyAny>, current: &mut T) -> PyResult<()> {
    overlay(what, dict_json(what, v)?, current)
}

/// A string keyword argument read as one of a serde enum's names.
pub(super) fn enum_arg<T: serde::de::DeserializeOwned>(kw: &mut Kw<'_>, key: &str) -> PyResult<Option<T>> {
    let Some(v) = kw.get(key)? else { return Ok(None) };
    let s: String = v.extract().map_err(|_| PyTypeError::new_err(format!("{}: '{key}' must be a string", kw.what)))?;
    serde_json::from_value(serde_json::Value::String(s)).map(Some).map_err(|e| PyValueError::new_err(format!("{}: {key}: {e}", kw.what)))
}

pub(super) fn state_weights(kw: &mut Kw<'_>, sw: &mut ocp::StateWeights) -> PyResult<()> {
    if let Some(v) = kw.get("state_weights")? {
        overlay_dict("state_weights", &v, sw)?;
    }
    Ok(())
}

/// The contact-cost keywords (`mu`, `f_min`, `half_length`, `half_width`, `cop`, `cop_fz_min`),
/// read through `ContactCostParams`' serde form.
pub(super) fn contact_params(kw: &mut Kw<'_>, c: &mut ocp::ContactCostParams) -> PyResult<()> {
    let mut patch = serde_json::Map::new();
    for key in ["mu", "f_min", "half_length", "half_width", "cop", "cop_fz_min"] {
        if let Some(v) = kw.get(key)? {
            patch.insert(key.to_string(), py_to_json(&v, key)?);
        }
    }
    overlay(kw.what, patch, c)
}

pub(super) fn placement_arg(v: &Bound<'_, PyAny>, what: &str) -> PyResult<SE3> {
    let np = v.py().import("numpy")?;
    let a = np.call_method1("asarray", (v, "float64"))?;
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    if shape == [4, 4] {
        return se3_arg(v, what);
    }
    let t = vec_arg(v, what, Some(3))?;
    Ok(SE3::new(Mat3::identity(), Vec3::new(t[0], t[1], t[2])))
}

pub(super) fn footsteps_arg(v: &Bound<'_, PyAny>) -> PyResult<Vec<Footstep>> {
    let mut out = Vec::new();
    for (i, item) in v.try_iter()?.enumerate() {
        let item = item?;
        let (foot, pl): (Bound<'_, PyAny>, Bound<'_, PyAny>) = if let Ok(d) = item.cast::<PyDict>() {
            let f = d.get_item("foot")?.ok_or_else(|| PyValueError::new_err(format!("footsteps[{i}] needs a 'foot'")))?;
            let p = d.get_item("placement")?.ok_or_else(|| PyValueError::new_err(format!("footsteps[{i}] needs a 'placement'")))?;
            (f, p)
        } else {
            item.extract().map_err(|_| PyTypeError::new_err(format!("footsteps[{i}] must be (foot, placement) or {{'foot': ..., 'placement': ...}}")))?
        };
        let f: String = foot.extract().map_err(|_| PyTypeError::new_err(format!("footsteps[{i}]: the foot must be 'left' or 'right'")))?;
        out.push(Footstep { foot: pyr(Foot::parse(&f))?, placement: placement_arg(&pl, &format!("footsteps[{i}] placement"))? });
    }
    Ok(out)
}

pub(super) fn preset_arg(s: &str) -> PyResult<Preset> {
    match s {
        "talos-arm6" | "arm6" => Ok(Preset::TalosArm6),
        "talos-wb22" | "wb22" => Ok(Preset::TalosWb22),
        _ => Err(PyValueError::new_err(format!("unknown robot '{s}' for reach/avoid (expected 'talos-arm6' or 'talos-wb22')"))),
    }
}
