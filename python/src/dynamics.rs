//! Python bindings of the dynamics crate, with Pinocchio's names in snake_case.

use crate::convert::{arr1, arr2, dvec, fext_arg, se3_arg, se3_out, vec3_arg, vec_arg, OrPy};
use memmo_dynamics as md;
use memmo_dynamics::presets::{load_model as load_model_files, ModelOptions};
use memmo_dynamics::{Contact, ContactData, ContactType, Data, Model, Preset, ReferenceFrame, RobotFiles};
use nalgebra::DMatrix;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use std::path::PathBuf;
use std::sync::Arc;

/// A multibody model (immutable).
#[pyclass(name = "Model", module = "memmo", frozen)]
pub struct PyModel {
    /// The shared model.
    pub inner: Arc<Model>,
}

/// The workspace of the algorithms for one model.
#[pyclass(name = "Data", module = "memmo")]
pub struct PyData {
    /// The workspace.
    pub inner: Data,
}

fn parse_rf(s: &str) -> PyResult<ReferenceFrame> {
    s.parse::<ReferenceFrame>().py()
}

fn check_data(model: &Model, data: &PyData) -> PyResult<()> {
    if data.inner.fits(model) {
        Ok(())
    } else {
        Err(PyValueError::new_err("data was created for another model (use model.create_data())"))
    }
}

#[pymethods]
impl PyModel {
    /// Builds a model from a URDF file (optionally an SRDF, a free-flyer root, and joints locked
    /// at a reference configuration).
    #[staticmethod]
    #[pyo3(signature = (path, srdf=None, free_flyer=false, locked_joints=Vec::new(), reference="half_sitting".to_string()))]
    fn from_urdf(path: PathBuf, srdf: Option<PathBuf>, free_flyer: bool, locked_joints: Vec<String>, reference: String) -> PyResult<Self> {
        let opts = ModelOptions { free_flyer, srdf, locked_joints, reference: Some(reference), free_flyer_bounds: None };
        Ok(PyModel { inner: Arc::new(load_model_files(&path, &opts).py()?) })
    }

    /// Builds a model from URDF text.
    #[staticmethod]
    #[pyo3(signature = (xml, free_flyer=false))]
    fn from_urdf_string(xml: &str, free_flyer: bool) -> PyResult<Self> {
        Ok(PyModel { inner: Arc::new(md::urdf::model_from_urdf_str(xml, free_flyer).py()?) })
    }

    /// Returns a copy of this model with some joints locked at `reference`.
    #[pyo3(signature = (locked_joints, reference="half_sitting".to_string()))]
    fn reduced(&self, locked_joints: Vec<String>, reference: String) -> PyResult<Self> {
        let names: Vec<&str> = locked_joints.iter().map(|s| s.as_str()).collect();
        Ok(PyModel { inner: Arc::new(md::reduce::lock_joints_by_name(&self.inner, &names, &reference).py()?) })
    }

    /// Configuration dimension.
    #[getter]
    fn nq(&self) -> usize {
        self.inner.nq
    }
    /// Tangent dimension.
    #[getter]
    fn nv(&self) -> usize {
        self.inner.nv
    }
    /// Number of joints, universe included.
    #[getter]
    fn njoints(&self) -> usize {
        self.inner.njoints()
    }
    /// Number of frames.
    #[getter]
    fn nframes(&self) -> usize {
        self.inner.nframes()
    }
    /// Model name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// Joint names (universe first).
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names.clone()
    }
    /// Frame names.
    #[getter]
    fn frame_names(&self) -> Vec<String> {
        self.inner.frames.iter().map(|f| f.name.clone()).collect()
    }
    /// Frame types (`"BODY"`, `"JOINT"`, `"FIXED_JOINT"`, ...).
    #[getter]
    fn frame_types(&self) -> Vec<&'static str> {
        self.inner.frames.iter().map(|f| f.frame_type.name()).collect()
    }
    /// Parent joint of each frame.
    #[getter]
    fn frame_parent_joints(&self) -> Vec<usize> {
        self.inner.frames.iter().map(|f| f.parent_joint).collect()
    }
    /// Parent frame of each frame.
    #[getter]
    fn frame_parent_frames(&self) -> Vec<usize> {
        self.inner.frames.iter().map(|f| f.parent_frame).collect()
    }
    /// Parent joint of each joint.
    #[getter]
    fn parents(&self) -> Vec<usize> {
        self.inner.parents.clone()
    }
    /// Configuration index of each joint (0 for the universe).
    #[getter]
    fn idx_qs(&self) -> Vec<usize> {
        self.inner.joints.iter().enumerate().map(|(i, j)| if i == 0 { 0 } else { j.idx_q }).collect()
    }
    /// Velocity index of each joint (0 for the universe).
    #[getter]
    fn idx_vs(&self) -> Vec<usize> {
        self.inner.joints.iter().enumerate().map(|(i, j)| if i == 0 { 0 } else { j.idx_v }).collect()
    }
    /// Configuration size of each joint.
    #[getter]
    fn nqs(&self) -> Vec<usize> {
        self.inner.joints.iter().enumerate().map(|(i, j)| if i == 0 { 0 } else { j.nq() }).collect()
    }
    /// Tangent size of each joint.
    #[getter]
    fn nvs(&self) -> Vec<usize> {
        self.inner.joints.iter().enumerate().map(|(i, j)| if i == 0 { 0 } else { j.nv() }).collect()
    }
    /// Pinocchio short names of the joint types.
    #[getter]
    fn joint_types(&self) -> Vec<&'static str> {
        self.inner.joints.iter().enumerate().map(|(i, j)| if i == 0 { "universe" } else { j.kind.short_name() }).collect()
    }
    /// Lower configuration bounds.
    #[getter]
    fn lower_position_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.lower_position_limit)
    }
    /// Upper configuration bounds.
    #[getter]
    fn upper_position_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.upper_position_limit)
    }
    /// Velocity limits.
    #[getter]
    fn velocity_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.velocity_limit)
    }
    /// Effort limits.
    #[getter]
    fn effort_limit<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.effort_limit)
    }
    /// Joint armature.
    #[getter]
    fn armature<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.armature)
    }
    /// Rotor inertia.
    #[getter]
    fn rotor_inertia<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.rotor_inertia)
    }
    /// Rotor gear ratio.
    #[getter]
    fn rotor_gear_ratio<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.rotor_gear_ratio)
    }
    /// Gravity as `[linear; angular]`.
    #[getter]
    fn gravity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, self.inner.gravity.to_vector().as_slice())
    }
    /// Named reference configurations.
    #[getter]
    fn reference_configurations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.inner.reference_configurations {
            d.set_item(k, dvec(py, v))?;
        }
        Ok(d)
    }
    /// Index of a frame by name (`KeyError` when unknown).
    fn frame_id(&self, name: &str) -> PyResult<usize> {
        self.inner.frame_id(name).py()
    }
    /// Index of a joint by name (`KeyError` when unknown).
    fn joint_id(&self, name: &str) -> PyResult<usize> {
        self.inner.joint_id(name).py()
    }
    /// True when a frame of this name exists.
    fn exist_frame(&self, name: &str) -> bool {
        self.inner.exist_frame(name)
    }
    /// True when a joint of this name exists.
    fn exist_joint(&self, name: &str) -> bool {
        self.inner.exist_joint(name)
    }
    /// Total mass.
    fn total_mass(&self) -> f64 {
        self.inner.total_mass()
    }
    /// `(mass, lever, inertia 3x3)` of the bodies attached to a joint.
    fn inertia<'py>(&self, py: Python<'py>, joint: usize) -> PyResult<(f64, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>)> {
        let y = self.inner.inertias.get(joint).ok_or_else(|| PyValueError::new_err(format!("joint index {joint} out of range")))?;
        Ok((y.mass, arr1(py, y.lever.as_slice()), arr2(py, &y.inertia)?))
    }
    /// Placement of a joint in its parent joint frame (4x4).
    fn joint_placement<'py>(&self, py: Python<'py>, joint: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.inner.joint_placements.get(joint).ok_or_else(|| PyValueError::new_err(format!("joint index {joint} out of range")))?;
        se3_out(py, m)
    }
    /// Placement of a frame in its parent joint frame (4x4).
    fn frame_local_placement<'py>(&self, py: Python<'py>, frame: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let f = self.inner.frames.get(frame).ok_or_else(|| PyValueError::new_err(format!("frame index {frame} out of range")))?;
        se3_out(py, &f.placement)
    }
    /// A fingerprint of the model (hex).
    fn fingerprint(&self) -> String {
        format!("{:016x}", self.inner.fingerprint())
    }
    /// A new workspace for this model.
    fn create_data(&self) -> PyData {
        PyData { inner: Data::new(&self.inner) }
    }
    fn __repr__(&self) -> String {
        format!(
            "memmo.Model('{}', nq={}, nv={}, njoints={}, nframes={})",
            self.inner.name,
            self.inner.nq,
            self.inner.nv,
            self.inner.njoints(),
            self.inner.nframes()
        )
    }
}

#[pymethods]
impl PyData {
    /// Centre of mass of the whole robot (after `center_of_mass`).
    #[getter]
    fn com<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, self.inner.com[0].as_slice())
    }
    /// Centre-of-mass velocity.
    #[getter]
    fn vcom<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, self.inner.vcom[0].as_slice())
    }
    /// Centre-of-mass acceleration.
    #[getter]
    fn acom<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, self.inner.acom[0].as_slice())
    }
    /// Joint-space inertia matrix.
    #[getter(M)]
    fn m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.m)
    }
    /// Its inverse.
    #[getter(Minv)]
    fn minv<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.minv)
    }
    /// Joint Jacobians (world frame, 6 x nv).
    #[getter(J)]
    fn j<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.j)
    }
    /// CoM Jacobian.
    #[getter(Jcom)]
    fn jcom<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.jcom)
    }
    /// Torques of the last RNEA.
    #[getter]
    fn tau<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.tau)
    }
    /// Accelerations of the last forward dynamics.
    #[getter]
    fn ddq<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        dvec(py, &self.inner.ddq)
    }
    /// Placement of joint `j` in the world (after forward kinematics), 4x4.
    fn joint_placement<'py>(&self, py: Python<'py>, joint: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.inner.o_mi.get(joint).ok_or_else(|| PyValueError::new_err(format!("joint index {joint} out of range")))?;
        se3_out(py, m)
    }
    /// Spatial velocity of joint `j` in its frame (after forward kinematics with v).
    fn joint_velocity<'py>(&self, py: Python<'py>, joint: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = self.inner.v.get(joint).ok_or_else(|| PyValueError::new_err(format!("joint index {joint} out of range")))?;
        Ok(arr1(py, m.to_vector().as_slice()))
    }
    /// Spatial acceleration of joint `j` in its frame (after forward kinematics with a).
    fn joint_acceleration<'py>(&self, py: Python<'py>, joint: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let m = self.inner.a.get(joint).ok_or_else(|| PyValueError::new_err(format!("joint index {joint} out of range")))?;
        Ok(arr1(py, m.to_vector().as_slice()))
    }
}

/// Loads a preset (`talos-arm6`, `talos-wb22`, `talos-legs14`, `talos-full`), from the installed
/// example-robot-data or explicit `urdf` / `srdf` paths.
#[pyfunction]
#[pyo3(signature = (preset, urdf=None, srdf=None))]
pub fn load_model(preset: &str, urdf: Option<PathBuf>, srdf: Option<PathBuf>) -> PyResult<PyModel> {
    let p: Preset = preset.parse().py()?;
    let files = match (urdf, srdf) {
        (Some(u), Some(s)) => Some(RobotFiles { urdf: u, srdf: s }),
        (None, None) => None,
        _ => return Err(PyValueError::new_err("give both urdf and srdf, or neither")),
    };
    Ok(PyModel { inner: Arc::new(md::load_preset(p, files.as_ref()).py()?) })
}

/// The folder of example-robot-data's robots, as memmo finds it.
#[pyfunction]
pub fn robot_data_dir() -> PyResult<String> {
    Ok(RobotFiles::find_robots_dir().py()?.display().to_string())
}

/// Neutral configuration.
#[pyfunction]
pub fn neutral<'py>(py: Python<'py>, model: &PyModel) -> Bound<'py, PyArray1<f64>> {
    dvec(py, &md::neutral(&model.inner))
}

/// Random configuration within the position limits (`seed` for reproducibility).
#[pyfunction]
#[pyo3(signature = (model, seed=None))]
pub fn random_configuration<'py>(py: Python<'py>, model: &PyModel, seed: Option<u64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let q = match seed {
        Some(s) => md::random_configuration(&model.inner, &mut rand::rngs::StdRng::seed_from_u64(s)),
        None => md::random_configuration(&model.inner, &mut rand::rngs::StdRng::from_os_rng()),
    }
    .py()?;
    Ok(dvec(py, &q))
}

/// `q (+) v`.
#[pyfunction]
pub fn integrate<'py>(py: Python<'py>, model: &PyModel, q: &Bound<'py, PyAny>, v: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    let q = vec_arg(q, "q", Some(m.nq))?;
    let v = vec_arg(v, "v", Some(m.nv))?;
    Ok(dvec(py, &md::integrate(m, &q, &v).py()?))
}

/// `q1 (-) q0`.
#[pyfunction]
pub fn difference<'py>(py: Python<'py>, model: &PyModel, q0: &Bound<'py, PyAny>, q1: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    let q0 = vec_arg(q0, "q0", Some(m.nq))?;
    let q1 = vec_arg(q1, "q1", Some(m.nq))?;
    Ok(dvec(py, &md::difference(m, &q0, &q1).py()?))
}

fn parse_arg(arg: &Bound<'_, PyAny>, names: [&str; 2]) -> PyResult<md::Arg> {
    if let Ok(i) = arg.extract::<i64>() {
        return match i {
            0 => Ok(md::Arg::Arg0),
            1 => Ok(md::Arg::Arg1),
            _ => Err(PyValueError::new_err(format!("arg must be 0 or 1, got {i}"))),
        };
    }
    let s: String = arg.extract().map_err(|_| PyValueError::new_err("arg must be 0, 1 or a name"))?;
    match s.as_str() {
        "arg0" | "ARG0" => Ok(md::Arg::Arg0),
        "arg1" | "ARG1" => Ok(md::Arg::Arg1),
        x if x == names[0] => Ok(md::Arg::Arg0),
        x if x == names[1] => Ok(md::Arg::Arg1),
        _ => Err(PyValueError::new_err(format!("arg must be 0, 1, '{}' or '{}', got '{s}'", names[0], names[1]))),
    }
}

/// Jacobian of `integrate(q, v)` w.r.t. `q` (arg 0 / "q") or `v` (arg 1 / "v").
#[pyfunction]
pub fn d_integrate<'py>(
    py: Python<'py>,
    model: &PyModel,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    arg: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    let a = parse_arg(arg, ["q", "v"])?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    let v = vec_arg(v, "v", Some(m.nv))?;
    arr2(py, &md::d_integrate(m, &q, &v, a).py()?)
}

/// Jacobian of `difference(q0, q1)` w.r.t. `q0` (arg 0) or `q1` (arg 1).
#[pyfunction]
pub fn d_difference<'py>(
    py: Python<'py>,
    model: &PyModel,
    q0: &Bound<'py, PyAny>,
    q1: &Bound<'py, PyAny>,
    arg: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    let a = parse_arg(arg, ["q0", "q1"])?;
    let q0 = vec_arg(q0, "q0", Some(m.nq))?;
    let q1 = vec_arg(q1, "q1", Some(m.nq))?;
    arr2(py, &md::d_difference(m, &q0, &q1, a).py()?)
}

/// Normalised copy of a configuration.
#[pyfunction]
pub fn normalize<'py>(py: Python<'py>, model: &PyModel, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    let mut q = vec_arg(q, "q", Some(m.nq))?;
    md::normalize(m, &mut q).py()?;
    Ok(arr1(py, &q))
}

/// Forward kinematics with optional velocity and acceleration.
#[pyfunction]
#[pyo3(signature = (model, data, q, v=None, a=None))]
pub fn forward_kinematics(
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'_, PyAny>,
    v: Option<&Bound<'_, PyAny>>,
    a: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    match (v, a) {
        (None, None) => md::forward_kinematics(m, &mut data.inner, &q).py(),
        (Some(v), None) => {
            let v = vec_arg(v, "v", Some(m.nv))?;
            md::forward_kinematics_v(m, &mut data.inner, &q, &v).py()
        }
        (Some(v), Some(a)) => {
            let v = vec_arg(v, "v", Some(m.nv))?;
            let a = vec_arg(a, "a", Some(m.nv))?;
            md::forward_kinematics_va(m, &mut data.inner, &q, &v, &a).py()
        }
        (None, Some(_)) => Err(PyValueError::new_err("an acceleration needs a velocity")),
    }
}

/// Updates every frame placement after forward kinematics.
#[pyfunction]
pub fn update_frame_placements(model: &PyModel, mut data: PyRefMut<'_, PyData>) -> PyResult<()> {
    check_data(&model.inner, &data)?;
    md::update_frame_placements(&model.inner, &mut data.inner);
    Ok(())
}

/// Forward kinematics and every frame placement.
#[pyfunction]
pub fn frames_forward_kinematics(model: &PyModel, mut data: PyRefMut<'_, PyData>, q: &Bound<'_, PyAny>) -> PyResult<()> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    md::frames_forward_kinematics(m, &mut data.inner, &q).py()
}

/// Placement of a frame in the world (4x4), from the last forward kinematics.
#[pyfunction]
pub fn frame_placement<'py>(py: Python<'py>, model: &PyModel, mut data: PyRefMut<'_, PyData>, frame_id: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    check_data(&model.inner, &data)?;
    let m = md::update_frame_placement(&model.inner, &mut data.inner, frame_id).py()?;
    se3_out(py, &m)
}

/// Spatial velocity of a frame `[linear; angular]`.
#[pyfunction]
#[pyo3(signature = (model, data, frame_id, reference="local"))]
pub fn frame_velocity<'py>(py: Python<'py>, model: &PyModel, data: PyRef<'_, PyData>, frame_id: usize, reference: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
    check_data(&model.inner, &data)?;
    let m = md::frame_velocity(&model.inner, &data.inner, frame_id, parse_rf(reference)?).py()?;
    Ok(arr1(py, m.to_vector().as_slice()))
}

/// Spatial acceleration of a frame.
#[pyfunction]
#[pyo3(signature = (model, data, frame_id, reference="local"))]
pub fn frame_acceleration<'py>(
    py: Python<'py>,
    model: &PyModel,
    data: PyRef<'_, PyData>,
    frame_id: usize,
    reference: &str,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    check_data(&model.inner, &data)?;
    let m = md::frame_acceleration(&model.inner, &data.inner, frame_id, parse_rf(reference)?).py()?;
    Ok(arr1(py, m.to_vector().as_slice()))
}

/// Classical acceleration of a frame.
#[pyfunction]
#[pyo3(signature = (model, data, frame_id, reference="local"))]
pub fn frame_classical_acceleration<'py>(
    py: Python<'py>,
    model: &PyModel,
    data: PyRef<'_, PyData>,
    frame_id: usize,
    reference: &str,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    check_data(&model.inner, &data)?;
    let m = md::frame_classical_acceleration(&model.inner, &data.inner, frame_id, parse_rf(reference)?).py()?;
    Ok(arr1(py, m.to_vector().as_slice()))
}

/// Every joint Jacobian in the world frame (6 x nv).
#[pyfunction]
pub fn compute_joint_jacobians<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    md::compute_joint_jacobians(m, &mut data.inner, &q).py()?;
    arr2(py, &data.inner.j)
}

/// Jacobian of a frame at `q` (6 x nv) in `reference` ("local", "world", "local_world_aligned").
#[pyfunction]
#[pyo3(signature = (model, data, q, frame_id, reference="local"))]
pub fn frame_jacobian<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    frame_id: usize,
    reference: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    let mut out = DMatrix::zeros(6, m.nv);
    md::compute_frame_jacobian(m, &mut data.inner, &q, frame_id, parse_rf(reference)?, &mut out).py()?;
    arr2(py, &out)
}

/// Jacobian of a joint frame at `q` (6 x nv).
#[pyfunction]
#[pyo3(signature = (model, data, q, joint_id, reference="local"))]
pub fn joint_jacobian<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    joint_id: usize,
    reference: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    md::compute_joint_jacobians(m, &mut data.inner, &q).py()?;
    let mut out = DMatrix::zeros(6, m.nv);
    md::joint_jacobian(m, &data.inner, joint_id, parse_rf(reference)?, &mut out).py()?;
    arr2(py, &out)
}

/// Centre of mass (world); with `v` (and `a`) also fills `data.vcom` (and `data.acom`).
#[pyfunction]
#[pyo3(signature = (model, data, q, v=None, a=None))]
pub fn center_of_mass<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: Option<&Bound<'py, PyAny>>,
    a: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    let c = match (v, a) {
        (None, None) => md::center_of_mass(m, &mut data.inner, &q).py()?,
        (Some(v), None) => md::center_of_mass_v(m, &mut data.inner, &q, &vec_arg(v, "v", Some(m.nv))?).py()?.0,
        (Some(v), Some(a)) => md::center_of_mass_va(m, &mut data.inner, &q, &vec_arg(v, "v", Some(m.nv))?, &vec_arg(a, "a", Some(m.nv))?).py()?.0,
        (None, Some(_)) => return Err(PyValueError::new_err("an acceleration needs a velocity")),
    };
    Ok(arr1(py, c.as_slice()))
}

/// Jacobian of the centre of mass (3 x nv).
#[pyfunction]
pub fn jacobian_center_of_mass<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    md::jacobian_center_of_mass(m, &mut data.inner, &q).py()?;
    arr2(py, &data.inner.jcom)
}

/// Total mass of the model.
#[pyfunction]
pub fn compute_total_mass(model: &PyModel) -> f64 {
    model.inner.total_mass()
}

/// Inverse dynamics (optionally with external forces, one 6-vector per joint in the joint frame).
#[pyfunction]
#[pyo3(signature = (model, data, q, v, a, fext=None))]
pub fn rnea<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    a: &Bound<'py, PyAny>,
    fext: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, a) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(a, "a", Some(m.nv))?);
    let tau = match fext_arg(fext, m.njoints())? {
        None => md::rnea(m, &mut data.inner, &q, &v, &a).py()?,
        Some(f) => md::rnea_fext(m, &mut data.inner, &q, &v, &a, &f).py()?,
    };
    Ok(dvec(py, tau))
}

/// Generalised gravity `g(q)`.
#[pyfunction]
pub fn compute_generalized_gravity<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    Ok(dvec(py, md::compute_generalized_gravity(m, &mut data.inner, &q).py()?))
}

/// Nonlinear effects `b(q, v)`.
#[pyfunction]
pub fn nonlinear_effects<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?);
    Ok(dvec(py, md::nonlinear_effects(m, &mut data.inner, &q, &v).py()?))
}

/// Joint-space inertia matrix (full, symmetric).
#[pyfunction]
pub fn crba<'py>(py: Python<'py>, model: &PyModel, mut data: PyRefMut<'_, PyData>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    arr2(py, md::crba(m, &mut data.inner, &q).py()?)
}

/// Forward dynamics by the articulated-body algorithm.
#[pyfunction]
#[pyo3(signature = (model, data, q, v, tau, fext=None))]
pub fn aba<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    fext: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, tau) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(tau, "tau", Some(m.nv))?);
    let ddq = match fext_arg(fext, m.njoints())? {
        None => md::aba(m, &mut data.inner, &q, &v, &tau).py()?,
        Some(f) => md::aba_fext(m, &mut data.inner, &q, &v, &tau, &f).py()?,
    };
    Ok(dvec(py, ddq))
}

/// Inverse of the joint-space inertia matrix.
#[pyfunction]
pub fn compute_minverse<'py>(py: Python<'py>, model: &PyModel, mut data: PyRefMut<'_, PyData>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let q = vec_arg(q, "q", Some(m.nq))?;
    arr2(py, md::compute_minverse(m, &mut data.inner, &q).py()?)
}

type Mats3<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// RNEA derivatives: `(dtau_dq, dtau_dv, dtau_da)`.
#[pyfunction]
#[pyo3(signature = (model, data, q, v, a, fext=None))]
pub fn compute_rnea_derivatives<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    a: &Bound<'py, PyAny>,
    fext: Option<&Bound<'py, PyAny>>,
) -> PyResult<Mats3<'py>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, a) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(a, "a", Some(m.nv))?);
    match fext_arg(fext, m.njoints())? {
        None => md::compute_rnea_derivatives(m, &mut data.inner, &q, &v, &a).py()?,
        Some(f) => md::compute_rnea_derivatives_fext(m, &mut data.inner, &q, &v, &a, &f).py()?,
    }
    let d = &data.inner;
    Ok((arr2(py, &d.dtau_dq)?, arr2(py, &d.dtau_dv)?, arr2(py, &d.m)?))
}

/// ABA derivatives: `(ddq_dq, ddq_dv, ddq_dtau)`.
#[pyfunction]
#[pyo3(signature = (model, data, q, v, tau, fext=None))]
pub fn compute_aba_derivatives<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    fext: Option<&Bound<'py, PyAny>>,
) -> PyResult<Mats3<'py>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, tau) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(tau, "tau", Some(m.nv))?);
    match fext_arg(fext, m.njoints())? {
        None => md::compute_aba_derivatives(m, &mut data.inner, &q, &v, &tau).py()?,
        Some(f) => md::compute_aba_derivatives_fext(m, &mut data.inner, &q, &v, &tau, &f).py()?,
    }
    let d = &data.inner;
    Ok((arr2(py, &d.ddq_dq)?, arr2(py, &d.ddq_dv)?, arr2(py, &d.minv)?))
}

/// Kinematic derivatives at `(q, v, a)` (needed before the frame derivatives).
#[pyfunction]
pub fn compute_forward_kinematics_derivatives(
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'_, PyAny>,
    v: &Bound<'_, PyAny>,
    a: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, a) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(a, "a", Some(m.nv))?);
    md::compute_forward_kinematics_derivatives(m, &mut data.inner, &q, &v, &a).py()
}

type Mats4<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// Frame acceleration derivatives `(v_dq, a_dq, a_dv, a_da)` after the kinematic derivatives.
#[pyfunction]
#[pyo3(signature = (model, data, frame_id, reference="local"))]
pub fn frame_acceleration_derivatives<'py>(
    py: Python<'py>,
    model: &PyModel,
    data: PyRef<'_, PyData>,
    frame_id: usize,
    reference: &str,
) -> PyResult<Mats4<'py>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let mut out = md::FrameAccelerationDerivatives::new(m);
    md::frame_acceleration_derivatives(m, &data.inner, frame_id, parse_rf(reference)?, &mut out).py()?;
    Ok((arr2(py, &out.v_dq)?, arr2(py, &out.a_dq)?, arr2(py, &out.a_dv)?, arr2(py, &out.a_da)?))
}

/// Frame velocity derivatives `(v_dq, v_dv)` after the kinematic derivatives.
#[pyfunction]
#[pyo3(signature = (model, data, frame_id, reference="local"))]
pub fn frame_velocity_derivatives<'py>(
    py: Python<'py>,
    model: &PyModel,
    data: PyRef<'_, PyData>,
    frame_id: usize,
    reference: &str,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    let m = &model.inner;
    check_data(m, &data)?;
    let mut out = md::FrameAccelerationDerivatives::new(m);
    md::frame_acceleration_derivatives(m, &data.inner, frame_id, parse_rf(reference)?, &mut out).py()?;
    Ok((arr2(py, &out.v_dq)?, arr2(py, &out.a_da)?))
}

/// A rigid contact on a frame for [`contact_dynamics`]: `kind` is "6d" (placement fixed at the
/// 4x4 `reference`) or "3d" (point fixed at the 3-vector `reference`); Baumgarte `gains`.
#[pyclass(name = "RigidContact", module = "memmo", from_py_object)]
#[derive(Clone)]
pub struct PyRigidContact {
    /// The contact.
    pub inner: Contact,
}

#[pymethods]
impl PyRigidContact {
    #[new]
    #[pyo3(signature = (frame_id, kind="6d", reference=None, gains=(0.0, 50.0), name=None))]
    fn new(frame_id: usize, kind: &str, reference: Option<&Bound<'_, PyAny>>, gains: (f64, f64), name: Option<String>) -> PyResult<Self> {
        let name = name.unwrap_or_else(|| format!("contact_{frame_id}"));
        let gains = [gains.0, gains.1];
        if !gains.iter().all(|g| g.is_finite()) {
            return Err(PyValueError::new_err("gains must be finite"));
        }
        let inner = match kind.to_ascii_lowercase().as_str() {
            "6d" | "6" => {
                let r = match reference {
                    Some(r) => se3_arg(r, "reference")?,
                    None => md::SE3::identity(),
                };
                Contact::six_d(&name, frame_id, r, gains)
            }
            "3d" | "3" => {
                let p = match reference {
                    Some(r) => {
                        let nd: usize = r.getattr("ndim").and_then(|x| x.extract()).unwrap_or(1);
                        if nd == 2 {
                            se3_arg(r, "reference")?.translation
                        } else {
                            vec3_arg(r, "reference")?
                        }
                    }
                    None => md::spatial::Vec3::zeros(),
                };
                Contact::three_d(&name, frame_id, p, gains)
            }
            _ => return Err(PyValueError::new_err(format!("unknown contact kind '{kind}' (expected '6d' or '3d')"))),
        };
        Ok(PyRigidContact { inner })
    }
    /// Constraint dimension.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.kind.dim()
    }
    /// Frame index.
    #[getter]
    fn frame_id(&self) -> usize {
        self.inner.frame
    }
    fn __repr__(&self) -> String {
        let k = if self.inner.kind == ContactType::Six { "6d" } else { "3d" };
        format!("memmo.RigidContact(frame_id={}, kind='{k}', gains=({}, {}))", self.inner.frame, self.inner.gains[0], self.inner.gains[1])
    }
}

fn run_contact(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], contacts: &[Contact], damping: f64) -> PyResult<ContactData> {
    if contacts.is_empty() {
        return Err(PyValueError::new_err("at least one contact is needed"));
    }
    let mut cd = ContactData::new(model, contacts);
    md::contact_dynamics(model, data, contacts, &mut cd, q, v, tau, damping).py()?;
    Ok(cd)
}

/// Contact-constrained forward dynamics: `(ddq, lambda)` with `M ddq + b = tau + Jc^T lambda`.
#[pyfunction]
#[pyo3(signature = (model, data, q, v, tau, contacts, damping=0.0))]
#[allow(clippy::too_many_arguments)]
pub fn contact_dynamics<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    contacts: Vec<PyRigidContact>,
    damping: f64,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, tau) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(tau, "tau", Some(m.nv))?);
    let cs: Vec<Contact> = contacts.into_iter().map(|c| c.inner).collect();
    let cd = run_contact(m, &mut data.inner, &q, &v, &tau, &cs, damping)?;
    Ok((dvec(py, &cd.ddq), dvec(py, &cd.lambda)))
}

/// Contact dynamics derivatives: `(ddq_dq, ddq_dv, ddq_dtau, dlambda_dq, dlambda_dv, dlambda_dtau)`.
#[pyfunction]
#[pyo3(signature = (model, data, q, v, tau, contacts, damping=0.0))]
#[allow(clippy::too_many_arguments)]
pub fn contact_dynamics_derivatives<'py>(
    py: Python<'py>,
    model: &PyModel,
    mut data: PyRefMut<'_, PyData>,
    q: &Bound<'py, PyAny>,
    v: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    contacts: Vec<PyRigidContact>,
    damping: f64,
) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
    let m = &model.inner;
    check_data(m, &data)?;
    let (q, v, tau) = (vec_arg(q, "q", Some(m.nq))?, vec_arg(v, "v", Some(m.nv))?, vec_arg(tau, "tau", Some(m.nv))?);
    let cs: Vec<Contact> = contacts.into_iter().map(|c| c.inner).collect();
    let mut cd = run_contact(m, &mut data.inner, &q, &v, &tau, &cs, damping)?;
    md::contact_dynamics_derivatives(m, &mut data.inner, &cs, &mut cd, &q, &v).py()?;
    let items = [
        arr2(py, &cd.ddq_dq)?,
        arr2(py, &cd.ddq_dv)?,
        arr2(py, &cd.ddq_dtau)?,
        arr2(py, &cd.dlambda_dq)?,
        arr2(py, &cd.dlambda_dv)?,
        arr2(py, &cd.dlambda_dtau)?,
    ];
    pyo3::types::PyTuple::new(py, items)
}

/// Registers the dynamics API in the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyModel>()?;
    m.add_class::<PyData>()?;
    m.add_class::<PyRigidContact>()?;
    m.add_function(wrap_pyfunction!(load_model, m)?)?;
    m.add_function(wrap_pyfunction!(robot_data_dir, m)?)?;
    m.add_function(wrap_pyfunction!(neutral, m)?)?;
    m.add_function(wrap_pyfunction!(random_configuration, m)?)?;
    m.add_function(wrap_pyfunction!(integrate, m)?)?;
    m.add_function(wrap_pyfunction!(difference, m)?)?;
    m.add_function(wrap_pyfunction!(d_integrate, m)?)?;
    m.add_function(wrap_pyfunction!(d_difference, m)?)?;
    m.add_function(wrap_pyfunction!(normalize, m)?)?;
    m.add_function(wrap_pyfunction!(forward_kinematics, m)?)?;
    m.add_function(wrap_pyfunction!(update_frame_placements, m)?)?;
    m.add_function(wrap_pyfunction!(frames_forward_kinematics, m)?)?;
    m.add_function(wrap_pyfunction!(frame_placement, m)?)?;
    m.add_function(wrap_pyfunction!(frame_velocity, m)?)?;
    m.add_function(wrap_pyfunction!(frame_acceleration, m)?)?;
    m.add_function(wrap_pyfunction!(frame_classical_acceleration, m)?)?;
    m.add_function(wrap_pyfunction!(compute_joint_jacobians, m)?)?;
    m.add_function(wrap_pyfunction!(frame_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(joint_jacobian, m)?)?;
    m.add_function(wrap_pyfunction!(center_of_mass, m)?)?;
    m.add_function(wrap_pyfunction!(jacobian_center_of_mass, m)?)?;
    m.add_function(wrap_pyfunction!(compute_total_mass, m)?)?;
    m.add_function(wrap_pyfunction!(rnea, m)?)?;
    m.add_function(wrap_pyfunction!(compute_generalized_gravity, m)?)?;
    m.add_function(wrap_pyfunction!(nonlinear_effects, m)?)?;
    m.add_function(wrap_pyfunction!(crba, m)?)?;
    m.add_function(wrap_pyfunction!(aba, m)?)?;
    m.add_function(wrap_pyfunction!(compute_minverse, m)?)?;
    m.add_function(wrap_pyfunction!(compute_rnea_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(compute_aba_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(compute_forward_kinematics_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(frame_acceleration_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(frame_velocity_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(contact_dynamics, m)?)?;
    m.add_function(wrap_pyfunction!(contact_dynamics_derivatives, m)?)?;
    Ok(())
}
