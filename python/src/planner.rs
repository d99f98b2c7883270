//! Python bindings of the planner: `memmo.ReachPlanner`, `memmo.plan_reach`,
//! `memmo.capsule_distance`.

use crate::convert::{arr1, vec_arg};
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::{Preset, RobotFiles};
use memmo_planner::geometry::{capsule_distance_points, Capsule};
use memmo_planner::ompl::{OmplPlanner, PlanOutcome};
use memmo_planner::{PlannerError, Pole, Problem, ProblemOptions};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Arc;

/// Planner error -> Python exception.
pub fn plan_err(e: PlannerError) -> PyErr {
    match e {
        PlannerError::Dynamics(d) => crate::convert::dyn_err(d),
        PlannerError::Io(m) => PyFileNotFoundError::new_err(m),
        PlannerError::UnsupportedModel(m) => PyKeyError::new_err(m),
        PlannerError::InvalidArgument(m) | PlannerError::Geometry(m) => PyValueError::new_err(m),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}

/// The installed Talos files, also found from the interpreter's prefix (a venv run from
/// anywhere).
pub fn talos_files(py: Python<'_>) -> PyResult<RobotFiles> {
    if let Ok(f) = RobotFiles::find_talos() {
        return Ok(f);
    }
    let sys = py.import("sys")?;
    let prefix: String = sys.getattr("prefix")?.extract()?;
    let (maj, min): (u32, u32) = (sys.getattr("version_info")?.get_item(0)?.extract()?, sys.getattr("version_info")?.get_item(1)?.extract()?);
    let robots = PathBuf::from(prefix).join(format!("lib/python{maj}.{min}/site-packages/cmeel.prefix/share/example-robot-data/robots"));
    let f = RobotFiles::talos_in(&robots);
    if f.urdf.is_file() {
        Ok(f)
    } else {
        RobotFiles::find_talos().map_err(crate::convert::dyn_err)
    }
}

/// Builds the problem options from the keyword arguments shared by the API and the workers.
#[allow(clippy::too_many_arguments)]
pub fn problem_options(
    preset: Preset,
    pole: Option<(f64, f64)>,
    obstacle: bool,
    self_collision: bool,
    time_limit: Option<f64>,
    simplify: &str,
    pole_margin: Option<f64>,
    collision: &str,
) -> PyResult<ProblemOptions> {
    let mut o = ProblemOptions::for_preset(preset);
    o.collision.geometry = collision.parse().map_err(|e: memmo_planner::PlannerError| PyValueError::new_err(e.to_string()))?;
    if !obstacle {
        o.pole = None;
    } else if let Some((x, y)) = pole {
        if !(x.is_finite() && y.is_finite()) {
            return Err(PyValueError::new_err("pole position must be finite"));
        }
        o.pole = Some(Pole { x, y, ..Pole::default() });
    }
    o.collision.self_collision = self_collision;
    if let Some(t) = time_limit {
        if !(t > 0.0 && t.is_finite()) {
            return Err(PyValueError::new_err(format!("time_limit must be positive, got {t}")));
        }
        o.time_limit = t;
    }
    // the one spelling check, the planner's
    let simplify: memmo_planner::Simplify = simplify.parse().map_err(plan_err)?;
    o.simplify = simplify.to_string();
    if let Some(m) = pole_margin {
        if !(m >= 0.0 && m.is_finite()) {
            return Err(PyValueError::new_err("pole_margin must be >= 0"));
        }
        o.collision.pole_margin = m;
    }
    Ok(o)
}

/// Parses a planner model name.
pub fn parse_preset(model: &str) -> PyResult<Preset> {
    match model {
        "talos-arm6" => Ok(Preset::TalosArm6),
        "talos-wb22" => Ok(Preset::TalosWb22),
        other => Err(PyKeyError::new_err(format!("unknown planner model '{other}' (use talos-arm6 or talos-wb22)"))),
    }
}

fn rows<'py>(py: Python<'py>, m: &[Vec<f64>]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray2::from_vec2(py, m).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// An outcome as a Python dict (numpy arrays for xs, us, path).
pub fn outcome_dict<'py>(py: Python<'py>, task: u64, theta: [f64; 3], o: &PlanOutcome) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("task", task)?;
    d.set_item("theta", arr1(py, &theta))?;
    d.set_item("status", o.status.to_string())?;
    d.set_item("ok", o.status.is_ok())?;
    match &o.trajectory {
        Some(t) => {
            d.set_item("xs", rows(py, &t.xs)?)?;
            d.set_item("us", rows(py, &t.us)?)?;
            d.set_item("min_clearance", t.min_clearance)?;
        }
        None => {
            d.set_item("xs", py.None())?;
            d.set_item("us", py.None())?;
            d.set_item("min_clearance", py.None())?;
        }
    }
    match &o.path {
        Some(p) if !p.is_empty() => d.set_item("path", rows(py, p)?)?,
        _ => d.set_item("path", py.None())?,
    }
    let s = &o.stats;
    let st = PyDict::new(py);
    st.set_item("t_goals", s.t_goals)?;
    st.set_item("planner_time_s", s.planner_time)?;
    st.set_item("t_simplify", s.t_simplify)?;
    st.set_item("t_post", s.t_post)?;
    st.set_item("t_task", s.t_task)?;
    st.set_item("n_goals", s.n_goals)?;
    st.set_item("tree_nodes", s.tree_nodes)?;
    st.set_item("path_length", s.path_length)?;
    st.set_item("validity_calls", s.validity_calls)?;
    st.set_item("projections", s.projections)?;
    st.set_item("rng_exact", s.rng_exact)?;
    st.set_item("base_residual", s.base_residual)?;
    st.set_item("foot_residual", s.foot_residual)?;
    d.set_item("stats", st)?;
    Ok(d)
}

fn theta3(obj: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let v = vec_arg(obj, "target", Some(3))?;
    Ok([v[0], v[1], v[2]])
}

/// A reaching planner for one model and scenario (reuse it across targets).
#[pyclass(name = "ReachPlanner", module = "memmo", unsendable)]
pub struct PyReachPlanner {
    planner: OmplPlanner,
}

#[pymethods]
impl PyReachPlanner {
    /// `ReachPlanner(model, pole=(0.6, 0.3), obstacle=True, self_collision=True, time_limit=None,
    /// simplify="rope", pole_margin=0.01, seed=0, collision_backend="capsule", start=None,
    /// collision="meshes")`; `start`: the configuration q the paths start from (default
    /// half_sitting); `collision`: the geometry that decides, `"meshes"` (the URDF collision
    /// meshes through Coal), `"hulls"` (their convex hulls) or `"capsules"`;
    /// `collision_backend` `"coal"` or `"fcl"` checks the capsule model through those packages'
    /// Python bindings instead of Rust (cross-checks; with `collision="capsules"` only).
    #[new]
    #[pyo3(signature = (model, pole=None, obstacle=true, self_collision=true, time_limit=None, simplify="rope".to_string(), pole_margin=None, seed=0, collision_backend="capsule".to_string(), start=None, collision="meshes".to_string()))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: &str,
        pole: Option<(f64, f64)>,
        obstacle: bool,
        self_collision: bool,
        time_limit: Option<f64>,
        simplify: String,
        pole_margin: Option<f64>,
        seed: u64,
        collision_backend: String,
        start: Option<Vec<f64>>,
        collision: String,
    ) -> PyResult<Self> {
        let preset = parse_preset(model)?;
        let mut opts = problem_options(preset, pole, obstacle, self_collision, time_limit, &simplify, pole_margin, &collision)?;
        if collision_backend != "capsule" && opts.collision.geometry != memmo_planner::CollisionGeometry::Capsules {
            return Err(PyValueError::new_err(format!("collision_backend='{collision_backend}' checks the capsule model: pass collision='capsules' with it")));
        }
        opts.start = start;
        let files = talos_files(py)?;
        let ou = py.import("ompl.util")?;
        ou.call_method1("setLogLevel", (ou.getattr("LOG_WARN")?,))?;
        let problem = py.detach(|| Problem::new(preset, Some(&files), opts)).map_err(plan_err)?;
        let problem = Arc::new(problem);
        let mut planner = OmplPlanner::new(problem.clone(), seed);
        if collision_backend != "capsule" {
            let c = &problem.collision;
            let pole = c.pole.map(|p| (p.a.as_slice().to_vec(), p.b.as_slice().to_vec(), p.radius));
            let make = py.import("memmo.collision_backends")?.getattr("make_backend")?;
            let b = make.call1((collision_backend.as_str(), c.self_pairs.clone(), c.pole_bodies.clone(), pole, c.pole_margin, c.self_margin))?;
            planner.backend = Some(b.unbind());
        }
        Ok(PyReachPlanner { planner })
    }

    /// Plans from the start (half_sitting unless given) to `target` (hand position in the half-sitting base frame).
    /// Returns a dict: status, ok, xs (101 x nx), us (100 x nu), path, min_clearance, stats.
    #[pyo3(signature = (target, task_id=0))]
    fn plan<'py>(&mut self, py: Python<'py>, target: &Bound<'py, PyAny>, task_id: u64) -> PyResult<Bound<'py, PyDict>> {
        let theta = theta3(target)?;
        let o = self.planner.plan(py, task_id, theta).map_err(plan_err)?;
        outcome_dict(py, task_id, theta, &o)
    }

    /// Model name.
    #[getter]
    fn model(&self) -> &'static str {
        self.planner.problem.preset.name()
    }
    /// Dimension of the planning space.
    #[getter]
    fn dim(&self) -> usize {
        self.planner.problem.dim()
    }
    /// State dimension.
    #[getter]
    fn nx(&self) -> usize {
        self.planner.problem.nx()
    }
    /// Control dimension.
    #[getter]
    fn nu(&self) -> usize {
        self.planner.problem.nu()
    }
    /// Planning box (lower, upper).
    #[getter]
    fn bounds<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        (arr1(py, &self.planner.problem.lo), arr1(py, &self.planner.problem.hi))
    }
    /// half_sitting in planning coordinates.
    #[getter]
    fn x_start<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, &self.planner.problem.x0)
    }
    /// CoM support box (x0, x1, y0, y1), world frame.
    #[getter]
    fn com_box(&self) -> (f64, f64, f64, f64) {
        let b = self.planner.problem.com_box;
        (b[0], b[1], b[2], b[3])
    }
    /// Sole reference placements (4x4, world).
    #[getter]
    fn feet_reference<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
        self.planner.problem.feet_ref.iter().map(|m| crate::convert::se3_out(py, m)).collect()
    }
    /// Base placement at half_sitting (4x4; the frame of the targets and the pole).
    #[getter]
    fn base_reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        crate::convert::se3_out(py, &self.planner.problem.base0)
    }

    /// Pinocchio configuration of a planning state.
    fn x_to_q<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = &self.planner.problem;
        let x = vec_arg(x, "x", Some(p.dim()))?;
        let mut q = vec![0.0; p.model.nq];
        p.x_to_q(&x, &mut q);
        Ok(arr1(py, &q))
    }

    /// The validity check of the planner on a planning state; returns None when valid, else
    /// the reason ("limits", "com", "collision <a>/<b>").
    fn check(&self, x: &Bound<'_, PyAny>) -> PyResult<Option<String>> {
        let p = &self.planner.problem;
        let x = vec_arg(x, "x", Some(p.dim()))?;
        let mut ws = p.workspace();
        Ok(p.reject_x(&mut ws, &x).map(|r| p.describe(&r)))
    }

    /// The collision test of the selected backend on a planning state (None: valid).
    fn backend_check(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<Option<String>> {
        let p = &self.planner.problem;
        let x = vec_arg(x, "x", Some(p.dim()))?;
        let mut ws = p.workspace();
        let r = match &self.planner.backend {
            None => p.reject_x(&mut ws, &x),
            Some(b) => p.reject_x_with(&mut ws, &x, &mut |cd| memmo_planner::ompl::backend_collides(py, b, cd)),
        };
        Ok(r.map(|r| p.describe(&r)))
    }

    /// Sole residual |f(x)| (wb22).
    fn constraint_distance(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let p = &self.planner.problem;
        let x = vec_arg(x, "x", Some(p.dim()))?;
        let mut ws = p.workspace();
        p.constraint_distance(&mut ws, &x).map_err(plan_err)
    }

    /// Quasi-static torque of configuration q: (u, base residual).
    fn quasi_static_torque<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<(Bound<'py, PyArray1<f64>>, f64)> {
        let p = &self.planner.problem;
        let q = vec_arg(q, "q", Some(p.model.nq))?;
        let mut ws = p.workspace();
        let (u, r) = p.quasi_static_torque(&mut ws, &q).map_err(plan_err)?;
        Ok((arr1(py, &u), r))
    }

    /// The capsules of configuration q: list of (name, link, a, b, radius) in the world frame.
    #[allow(clippy::type_complexity)]
    fn capsules<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Vec<(String, String, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, f64)>> {
        let p = &self.planner.problem;
        let q = vec_arg(q, "q", Some(p.model.nq))?;
        let mut ws = p.workspace();
        memmo_dynamics::forward_kinematics(&p.model, &mut ws.data, &q).map_err(crate::convert::dyn_err)?;
        p.collision.update(&ws.data, &mut ws.cd);
        Ok(p.collision
            .bodies
            .iter()
            .zip(&ws.cd.world)
            .map(|(b, c)| (b.name.clone(), b.link.clone(), arr1(py, c.a.as_slice()), arr1(py, c.b.as_slice()), c.radius))
            .collect())
    }

    /// Names of the self-collision pairs checked, and of the pole bodies.
    fn collision_pairs(&self) -> (Vec<(String, String)>, Vec<String>, Vec<(String, String, f64)>) {
        let c = &self.planner.problem.collision;
        (
            c.self_pairs.iter().map(|&(a, b)| (c.bodies[a].name.clone(), c.bodies[b].name.clone())).collect(),
            c.pole_bodies.iter().map(|&i| c.bodies[i].name.clone()).collect(),
            c.dropped_pairs.clone(),
        )
    }

    /// The pole capsule (a, b, radius) in the world frame, or None.
    #[allow(clippy::type_complexity)]
    fn pole_capsule<'py>(&self, py: Python<'py>) -> Option<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, f64)> {
        self.planner.problem.collision.pole.map(|c| (arr1(py, c.a.as_slice()), arr1(py, c.b.as_slice()), c.radius))
    }

    /// What the collision model says about each pair at configuration q, on the deciding
    /// geometry: `{"pole": [(body, hit, distance)], "self": [(body, body, hit, distance)]}`.
    fn collision_report<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let p = &self.planner.problem;
        let q = vec_arg(q, "q", Some(p.model.nq))?;
        let mut ws = p.workspace();
        memmo_dynamics::forward_kinematics(&p.model, &mut ws.data, &q).map_err(crate::convert::dyn_err)?;
        let c = &p.collision;
        c.update(&ws.data, &mut ws.cd);
        let name = |i: usize| c.bodies[i].name.clone();
        let pole: Vec<(String, bool, f64)> =
            if c.pole.is_some() { c.pole_bodies.iter().map(|&i| (name(i), c.body_hits_pole(&ws.cd, i), c.pole_distance(&ws.cd, i))).collect() } else { vec![] };
        let pairs: Vec<(String, String, bool, f64)> =
            c.self_pairs.iter().map(|&(a, b)| (name(a), name(b), c.pair_hits(&ws.cd, a, b), c.pair_distance(&ws.cd, a, b))).collect();
        let d = PyDict::new(py);
        d.set_item("pole", pole)?;
        d.set_item("self", pairs)?;
        d.set_item("geometry", c.geometry.to_string())?;
        Ok(d)
    }

    /// The collision model: "meshes", "hulls" or "capsules".
    #[getter]
    fn collision(&self) -> String {
        self.planner.problem.collision.geometry.to_string()
    }

    /// Pole clearance and smallest self distance of configuration q (on the deciding geometry).
    fn distances(&self, q: &Bound<'_, PyAny>) -> PyResult<(f64, f64)> {
        let p = &self.planner.problem;
        let q = vec_arg(q, "q", Some(p.model.nq))?;
        let mut ws = p.workspace();
        memmo_dynamics::forward_kinematics(&p.model, &mut ws.data, &q).map_err(crate::convert::dyn_err)?;
        p.collision.update(&ws.data, &mut ws.cd);
        Ok((p.collision.pole_clearance(&ws.cd), p.collision.min_self_distance(&ws.cd)))
    }
}

/// `plan_reach(model, target, seed=0, task_id=0, **options)`: one plan with a fresh planner.
#[pyfunction]
#[pyo3(signature = (model, target, seed=0, task_id=0, pole=None, obstacle=true, self_collision=true, time_limit=None, simplify="rope".to_string(), pole_margin=None, start=None, collision="meshes".to_string()))]
#[allow(clippy::too_many_arguments)]
fn plan_reach<'py>(
    py: Python<'py>,
    model: &str,
    target: &Bound<'py, PyAny>,
    seed: u64,
    task_id: u64,
    pole: Option<(f64, f64)>,
    obstacle: bool,
    self_collision: bool,
    time_limit: Option<f64>,
    simplify: String,
    pole_margin: Option<f64>,
    start: Option<Vec<f64>>,
    collision: String,
) -> PyResult<Bound<'py, PyDict>> {
    let mut p = PyReachPlanner::new(py, model, pole, obstacle, self_collision, time_limit, simplify, pole_margin, seed, "capsule".into(), start, collision)?;
    p.plan(py, target, task_id)
}

/// Signed distance between two capsules (segments a-b with radii), and the closest points.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn capsule_distance<'py>(
    py: Python<'py>,
    a1: &Bound<'py, PyAny>,
    b1: &Bound<'py, PyAny>,
    r1: f64,
    a2: &Bound<'py, PyAny>,
    b2: &Bound<'py, PyAny>,
    r2: f64,
) -> PyResult<(f64, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
    let v = |o: &Bound<'py, PyAny>, n: &str| -> PyResult<Vec3> {
        let x = vec_arg(o, n, Some(3))?;
        Ok(Vec3::new(x[0], x[1], x[2]))
    };
    if !(r1 >= 0.0 && r2 >= 0.0) {
        return Err(PyValueError::new_err("radii must be >= 0"));
    }
    let c1 = Capsule::new(v(a1, "a1")?, v(b1, "b1")?, r1);
    let c2 = Capsule::new(v(a2, "a2")?, v(b2, "b2")?, r2);
    let (d, p1, p2) = capsule_distance_points(&c1, &c2);
    Ok((d, arr1(py, p1.as_slice()), arr1(py, p2.as_slice())))
}

/// Registers the planner API.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyReachPlanner>()?;
    m.add_function(wrap_pyfunction!(plan_reach, m)?)?;
    m.add_function(wrap_pyfunction!(capsule_distance, m)?)?;
    Ok(())
}
