//! The closed loop from Python and the command line: `memmo mpc`, `memmo.run_mpc` and the
//! MuJoCo plant as `memmo.MujocoPlant`.

use crate::convert::{arr1, arr2, vec_arg};
use memmo_control::{
    run_experiment, ControlError, Feedback, Latency, LoopOptions, MemoryLoopOptions, MemorySource, MujocoPlant, PlantConfig, Pole, Push, ScenarioKind,
    ScenarioOptions,
};
use memmo_dynamics as md;
use memmo_dynamics::Preset;
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyKeyError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use serde_json::{json, Value};
use std::path::PathBuf;

/// Arguments of `memmo mpc` (and the keywords of `memmo.run_mpc`).
#[derive(clap::Args, Debug, Clone)]
pub struct MpcArgs {
    /// The scenario: reach (thesis Exp. A), avoid (Sec. 7.4.2) or stand.
    pub scenario: String,
    /// Robot model (default: talos-wb22 for reach and stand, talos-arm6 for avoid).
    #[arg(long)]
    pub model: Option<String>,
    /// Low-level feedback at the plant rate: riccati (u0 + K0 dx + Kr dr), zoh (u0 held) or pd.
    #[arg(long, default_value = "riccati")]
    pub feedback: String,
    /// With --feedback pd: the joint gains KP,KD (N m/rad, N m s/rad).
    #[arg(long)]
    pub pd_gains: Option<String>,
    /// Latency of an MPC cycle: measured (its wall time), fixed:MS or none.
    #[arg(long, default_value = "measured")]
    pub latency: String,
    /// Simulated duration in seconds (default: 3 s; avoid: three periods).
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// FDDP iterations per MPC cycle.
    #[arg(long, default_value_t = 1)]
    pub iters: usize,
    /// Threads of the MPC's knot evaluations (0: 2 for whole-body models, 1 for the arm).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Shortest MPC period in seconds (0: cycles back to back).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub mpc_period: f64,
    /// Hand target X,Y,Z (world; the centre of a moving target).
    #[arg(long, allow_hyphen_values = true)]
    pub target: Option<String>,
    /// Target motion: static or sine:AXIS:AMPLITUDE:PERIOD (default: static for reach, the y
    /// sinusoid from -0.1 to 0.7 m for avoid).
    #[arg(long)]
    pub target_motion: Option<String>,
    /// Pole axis X,Y (world; the base frame for talos-arm6).
    #[arg(long, allow_hyphen_values = true)]
    pub pole: Option<String>,
    /// Where the avoid OCP's collision cost starts: surface (0.15 m of clearance between the forearm capsule and the pole; the closed loop's default) or axis (d_min = 0.15 m from the pole's axis, thesis Sec. 7.4.2, the libraries' default: on the plant the gripper, beyond the capsule, then touches the pole).
    #[arg(long)]
    pub collision_threshold: Option<String>,
    /// Period of the avoid target's sinusoid (s).
    #[arg(long, default_value_t = 4.0, allow_hyphen_values = true)]
    pub period: f64,
    /// A push T:FX,FY,FZ:DURATION on the base (repeatable).
    #[arg(long, allow_hyphen_values = true)]
    pub push: Vec<String>,
    /// Time (s) at which the hand task ends: its cost is then switched off from the last knot
    /// backwards, one knot per cycle.
    #[arg(long, allow_hyphen_values = true)]
    pub release: Option<f64>,
    /// The memory of motion in process, from a library file.
    #[arg(long, conflicts_with_all = ["memory_server", "no_memory"])]
    pub memory: Option<PathBuf>,
    /// The memory of motion of a running memory-server (HOST:PORT).
    #[arg(long, conflicts_with = "no_memory")]
    pub memory_server: Option<String>,
    /// No memory (the default).
    #[arg(long)]
    pub no_memory: bool,
    /// Period of the memory queries in simulated time (s).
    #[arg(long, default_value_t = 0.1, allow_hyphen_values = true)]
    pub memory_period: f64,
    /// Latency of a memory answer: measured, fixed:MS or none.
    #[arg(long, default_value = "measured")]
    pub memory_latency: String,
    /// Neighbours the memory refines.
    #[arg(long, default_value_t = 1)]
    pub memory_k: usize,
    /// FDDP iterations of the memory's refinement.
    #[arg(long, default_value_t = 2)]
    pub refine_iters: usize,
    /// Plant step, output folder and what is printed.
    #[command(flatten)]
    pub output: OutputArgs,
}

/// The options `memmo mpc` and `memmo walk` share: the plant step, the output and what is printed.
#[derive(clap::Args, Debug, Clone)]
pub struct OutputArgs {
    /// Plant time step (s).
    #[arg(long, default_value_t = 0.0005, allow_hyphen_values = true)]
    pub plant_dt: f64,
    /// Output folder (log.parquet, cycles.parquet, memory.parquet, summary.json, PNG figures).
    #[arg(long)]
    pub out: PathBuf,
    /// Do not draw the figures.
    #[arg(long)]
    pub no_plot: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Print progress to stderr every simulated second.
    #[arg(long)]
    pub progress: bool,
    /// Keep a finished run of the same options in --out instead of running it again.
    #[arg(long)]
    pub skip_existing: bool,
}

pub(crate) fn err(e: ControlError) -> String {
    e.to_string()
}

pub(crate) fn floats(s: &str, n: usize, what: &str) -> Result<Vec<f64>, String> {
    let v = crate::library::parse_floats(s).map_err(|e| format!("{what}: {e}"))?;
    if v.len() != n {
        return Err(format!("{what}: expected {n} comma-separated numbers, got '{s}'"));
    }
    Ok(v)
}

/// The options of an `MpcArgs`, checked.
fn options(a: &MpcArgs) -> Result<(ScenarioOptions, LoopOptions), String> {
    let kind: ScenarioKind = a.scenario.parse().map_err(err)?;
    if kind == ScenarioKind::Walk {
        return Err("walking runs through `memmo walk` (memmo.run_walk)".into());
    }
    let model = a.model.clone().unwrap_or_else(|| if kind == ScenarioKind::Avoid { "talos-arm6" } else { "talos-wb22" }.to_string());
    let preset: Preset = model.parse().map_err(|e: md::DynamicsError| e.to_string())?;
    let mut so = ScenarioOptions { kind, preset, period: a.period, motion: a.target_motion.clone(), ..ScenarioOptions::default() };
    if let Some(t) = &a.target {
        let v = floats(t, 3, "--target")?;
        so.target = Some([v[0], v[1], v[2]]);
    }
    if let Some(p) = &a.pole {
        if kind != ScenarioKind::Avoid {
            return Err("--pole: only the avoid scenario has a pole".into());
        }
        let v = floats(p, 2, "--pole")?;
        so.pole = [v[0], v[1]];
    }
    if let Some(t) = &a.collision_threshold {
        if kind != ScenarioKind::Avoid {
            return Err("--collision-threshold: only the avoid scenario has a pole".into());
        }
        so.collision_threshold = crate::library::parse_threshold(t).map_err(|e| format!("--collision-threshold: {e}"))?;
    }
    let mut feedback: Feedback = a.feedback.parse().map_err(err)?;
    if let Some(g) = &a.pd_gains {
        let v = floats(g, 2, "--pd-gains")?;
        match feedback {
            Feedback::Pd { .. } => feedback = Feedback::Pd { kp: v[0], kd: v[1] },
            _ => return Err("--pd-gains needs --feedback pd".into()),
        }
    }
    let duration = a.duration.unwrap_or(if kind == ScenarioKind::Avoid { 3.0 * a.period } else { 3.0 });
    let pushes = a.push.iter().map(|p| p.parse::<Push>()).collect::<Result<Vec<_>, _>>().map_err(err)?;
    let memory = match (&a.memory, &a.memory_server) {
        (Some(lib), _) => Some(MemorySource::Library(lib.clone())),
        (None, Some(addr)) => Some(MemorySource::Server(addr.clone())),
        _ => None,
    };
    if memory.is_some() && kind != ScenarioKind::Avoid {
        return Err("the memory of motion serves the avoid scenario (its libraries hold avoid trajectories)".into());
    }
    let memory = match memory {
        Some(src) => {
            let mut m = MemoryLoopOptions::new(src);
            m.period = a.memory_period;
            m.latency = a.memory_latency.parse().map_err(|e: ControlError| format!("--memory-latency: {e}"))?;
            m.k = a.memory_k;
            m.refine_iters = a.refine_iters;
            Some(m)
        }
        None => None,
    };
    let lo = LoopOptions {
        duration,
        feedback,
        latency: a.latency.parse::<Latency>().map_err(err)?,
        iters: a.iters,
        threads: a.threads,
        mpc_period: a.mpc_period,
        pushes,
        release_at: a.release,
        memory,
        progress: a.output.progress,
        ..LoopOptions::default()
    };
    if !(a.output.plant_dt.is_finite() && a.output.plant_dt > 0.0) {
        return Err(format!("--plant-dt must be positive, got {}", a.output.plant_dt));
    }
    Ok((so, lo))
}

/// The options that define a run (what `--skip-existing` compares).
fn options_json(a: &MpcArgs) -> Value {
    json!({
        "scenario": a.scenario, "model": a.model, "feedback": a.feedback, "pd_gains": a.pd_gains, "latency": a.latency,
        "duration": a.duration, "iters": a.iters, "threads": a.threads, "mpc_period": a.mpc_period, "target": a.target,
        "target_motion": a.target_motion, "pole": a.pole, "collision_threshold": a.collision_threshold, "period": a.period, "push": a.push, "release": a.release,
        "memory": a.memory.as_ref().map(|p| p.display().to_string()), "memory_server": a.memory_server,
        "memory_period": a.memory_period, "memory_latency": a.memory_latency, "memory_k": a.memory_k,
        "refine_iters": a.refine_iters, "plant_dt": a.output.plant_dt,
    })
}

/// The summary of a finished run of the same options in `out`, if its figures are there too.
pub(crate) fn existing(out: &std::path::Path, options: &Value, figures: Option<&[&str]>) -> Option<Value> {
    let text = std::fs::read_to_string(out.join("summary.json")).ok()?;
    let v: Value = serde_json::from_str(&text).ok()?;
    let done = v.get("completed").and_then(Value::as_bool) == Some(true);
    let same = v.get("options") == Some(options);
    let figures = figures.is_none_or(|f| f.iter().all(|f| out.join(f).is_file()));
    (done && same && figures).then_some(v)
}

/// How a closed-loop run is carried out and kept.
pub(crate) struct RunSpec<'a> {
    pub scenario: ScenarioOptions,
    pub options: LoopOptions,
    pub plant_dt: f64,
    pub out: PathBuf,
    /// The options recorded in `summary.json` (compared by `--skip-existing`).
    pub recorded: Value,
    pub skip_existing: bool,
    /// The `memmo.plots` function and the figures it draws (None: no figures).
    pub plot: Option<(&'a str, &'a [&'a str])>,
}

/// Runs an experiment: `(summary JSON, error)`; the error of a run that stopped early comes
/// with its summary (the files are written up to that point).
pub(crate) fn run_spec(py: Python<'_>, r: RunSpec<'_>) -> Result<(Value, Option<String>), String> {
    if r.skip_existing {
        if let Some(v) = existing(&r.out, &r.recorded, r.plot.map(|p| p.1)) {
            return Ok((v, None));
        }
    }
    let out = r.out.clone();
    let outcome = py.detach(|| run_experiment(&r.scenario, &r.options, Some(r.plant_dt), Some(&out))).map_err(err)?;
    let mut summary = serde_json::to_value(&outcome.summary).map_err(|e| e.to_string())?;
    summary["options"] = r.recorded;
    let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(out.join("summary.json"), text + "\n").map_err(|e| format!("{}: {e}", out.join("summary.json").display()))?;
    if let Some((f, _)) = r.plot {
        if !outcome.summary.simulated_s.is_nan() && outcome.summary.simulated_s > 0.0 {
            py.import("memmo.plots").and_then(|m| m.call_method1(f, (out.clone(),))).map_err(|e| format!("figures: {e}"))?;
        }
    }
    Ok((summary, outcome.error.map(|e| e.to_string())))
}

fn run(py: Python<'_>, a: &MpcArgs) -> Result<(Value, Option<String>), String> {
    let (scenario, options) = options(a)?;
    let plot: Option<(&str, &[&str])> = (!a.output.no_plot).then_some(("plot_mpc", &["joints.png", "tracking.png", "cost.png"]));
    run_spec(
        py,
        RunSpec {
            scenario,
            options,
            plant_dt: a.output.plant_dt,
            out: a.output.out.clone(),
            recorded: options_json(a),
            skip_existing: a.output.skip_existing,
            plot,
        },
    )
}

fn fmt(v: &Value) -> String {
    match v {
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if n.is_u64() || n.is_i64() {
                format!("{n}")
            } else if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) {
                format!("{x:.4e}")
            } else {
                format!("{x:.4}")
            }
        }
        Value::Null => "-".into(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The summary as the aligned `key value` lines `memmo mpc` prints.
pub fn summary_lines(v: &Value) -> String {
    const KEYS: [&str; 33] = [
        "scenario",
        "model",
        "feedback",
        "latency",
        "simulated_s",
        "fell",
        "hand_rms_error_m",
        "hand_final_error_m",
        "torque_oscillation",
        "torque_clipped_fraction",
        "mpc_rate_hz",
        "solve_ms_p50",
        "solve_ms_p99",
        "real_time_factor",
        "plant_share",
        "base_drop_m",
        "foot_slip_m",
        "stuck_fraction",
        "min_clearance_m",
        "arm_pole_contacts",
        "memory_queries",
        "memory_accepted",
        "memory_latency_ms_p50",
        "memory",
        "initial_iterations",
        "initial_solve_s",
        "steps_completed",
        "steps_planned",
        "cop_inside_fraction",
        "friction_cone_violation_fraction",
        "max_foot_slip_m",
        "com_final_error_m",
        "com_travel_m",
    ];
    let mut out = String::new();
    for k in KEYS {
        if let Some(x) = v.get(k) {
            if !x.is_null() {
                out.push_str(&format!("{k:<24} {}\n", fmt(x)));
            }
        }
    }
    if let Some(Value::Array(notes)) = v.get("notes") {
        for n in notes {
            out.push_str(&format!("note: {}\n", n.as_str().unwrap_or_default()));
        }
    }
    out
}

/// Runs `memmo mpc`; the text to print, or the one-line error (after writing the log of a run
/// that stopped early).
pub fn run_mpc_cli(py: Python<'_>, a: MpcArgs) -> Result<String, String> {
    cli_text(run(py, &a), &a.output)
}

/// What a run command prints: its summary (JSON or lines), or the one-line error of a run that
/// stopped early, after its files were written.
pub(crate) fn cli_text(run: Result<(Value, Option<String>), String>, output: &OutputArgs) -> Result<String, String> {
    let (summary, error) = run?;
    if let Some(e) = error {
        return Err(format!("{e} (log written to {})", output.out.display()));
    }
    Ok(if output.json { summary.to_string() } else { summary_lines(&summary) })
}

/// The summary dict of a run for Python, or the exception of a run that stopped early.
pub(crate) fn py_summary<'py>(py: Python<'py>, run: Result<(Value, Option<String>), String>, output: &OutputArgs) -> PyResult<Bound<'py, PyAny>> {
    let (summary, error) = run.map_err(PyValueError::new_err)?;
    if let Some(e) = error {
        return Err(PyRuntimeError::new_err(format!("{e} (log written to {})", output.out.display())));
    }
    crate::convert::json_to_py(py, &summary)
}

/// `run_mpc(scenario, model=None, feedback="riccati", latency="measured", duration=None, out,
/// ...)`: a closed-loop experiment (the keywords of `memmo mpc`); returns the summary dict. A run
/// that stops early (a diverged simulation) raises `RuntimeError` after writing its files.
#[pyfunction]
#[pyo3(signature = (scenario, out, model=None, feedback="riccati".to_string(), pd_gains=None, latency="measured".to_string(), duration=None, iters=1, threads=0,
    mpc_period=0.0, target=None, target_motion=None, pole=None, collision_threshold=None, period=4.0, push=Vec::new(), release=None, memory=None, memory_server=None,
    memory_period=0.1, memory_latency="measured".to_string(), memory_k=1, refine_iters=2, plant_dt=0.0005, plot=true, progress=false, skip_existing=false))]
#[allow(clippy::too_many_arguments)]
fn run_mpc<'py>(
    py: Python<'py>,
    scenario: String,
    out: PathBuf,
    model: Option<String>,
    feedback: String,
    pd_gains: Option<(f64, f64)>,
    latency: String,
    duration: Option<f64>,
    iters: usize,
    threads: usize,
    mpc_period: f64,
    target: Option<Vec<f64>>,
    target_motion: Option<String>,
    pole: Option<(f64, f64)>,
    collision_threshold: Option<String>,
    period: f64,
    push: Vec<String>,
    release: Option<f64>,
    memory: Option<PathBuf>,
    memory_server: Option<String>,
    memory_period: f64,
    memory_latency: String,
    memory_k: usize,
    refine_iters: usize,
    plant_dt: f64,
    plot: bool,
    progress: bool,
    skip_existing: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let join = |v: &[f64]| v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(",");
    if memory.is_some() && memory_server.is_some() {
        return Err(PyValueError::new_err("give memory or memory_server, not both"));
    }
    let a = MpcArgs {
        scenario,
        model,
        feedback,
        pd_gains: pd_gains.map(|(p, d)| format!("{p},{d}")),
        latency,
        duration,
        iters,
        threads,
        mpc_period,
        target: target.map(|t| join(&t)),
        target_motion,
        pole: pole.map(|(x, y)| format!("{x},{y}")),
        collision_threshold,
        period,
        push,
        release,
        memory,
        memory_server,
        no_memory: false,
        memory_period,
        memory_latency,
        memory_k,
        refine_iters,
        output: OutputArgs { plant_dt, out, no_plot: !plot, json: true, progress, skip_existing },
    };
    py_summary(py, run(py, &a), &a.output)
}

fn plant_err(e: ControlError) -> PyErr {
    match e {
        ControlError::InvalidArgument(m) if m.starts_with("no body") => PyKeyError::new_err(m),
        ControlError::InvalidArgument(m) => PyValueError::new_err(m),
        ControlError::Dynamics(d) => crate::convert::dyn_err(d),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}

/// The MuJoCo plant of a memmo preset (the closed loop's simulated robot), in memmo's state
/// coordinates: `x = (q, v)` with Pinocchio's joint order, quaternion `xyzw` and base velocity in
/// the base frame.
#[pyclass(name = "MujocoPlant", module = "memmo", unsendable)]
pub struct PyMujocoPlant {
    inner: MujocoPlant,
    nx: usize,
}

#[pymethods]
impl PyMujocoPlant {
    /// `MujocoPlant(model, pole=None, floor=None, timestep=0.0005)`: the plant of a preset
    /// (`pole=(x, y)` adds the scenario's 2 cm pole: z -1..1 for the fixed-base arm, 0..2 for a
    /// free flyer; `floor` defaults to free-flyer models only).
    #[new]
    #[pyo3(signature = (model, pole=None, floor=None, timestep=0.0005))]
    fn new(py: Python<'_>, model: &str, pole: Option<(f64, f64)>, floor: Option<bool>, timestep: f64) -> PyResult<Self> {
        let preset: Preset = model.parse().map_err(crate::convert::dyn_err)?;
        py.detach(|| {
            let m = md::load_preset(preset, None).map_err(crate::convert::dyn_err)?;
            let (z0, z1) = if m.has_free_flyer() { (0.0, 2.0) } else { (-1.0, 1.0) };
            let config = PlantConfig { timestep, floor, pole: pole.map(|(x, y)| Pole::from_z_range(x, y, z0, z1, 0.02)), ..PlantConfig::default() };
            let nx = m.nq + m.nv;
            let inner = MujocoPlant::from_preset(&m, preset, None, &config).map_err(plant_err)?;
            Ok(Self { inner, nx })
        })
    }

    /// Writes the state (and updates the kinematics).
    fn set_state(&mut self, x: &Bound<'_, PyAny>) -> PyResult<()> {
        let x = vec_arg(x, "x", Some(self.nx))?;
        self.inner.set_state(&x).map_err(plant_err)
    }

    /// The state `x = (q, v)`.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, &self.inner.state())
    }

    /// Applies the torques (one per motor, memmo's joint order) for `n` steps.
    #[pyo3(signature = (tau, n=1))]
    fn step(&mut self, tau: &Bound<'_, PyAny>, n: usize) -> PyResult<()> {
        let tau = vec_arg(tau, "tau", Some(self.inner.nu()))?;
        self.inner.step(&tau, n).map_err(plant_err)
    }

    /// Recomputes the kinematics and dynamics of the current state.
    fn forward(&mut self) -> PyResult<()> {
        self.inner.forward().map_err(plant_err)
    }

    /// The joint-space inertia matrix (with armature) in memmo's coordinates.
    fn mass_matrix<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        arr2(py, &self.inner.mass_matrix())
    }

    /// The bias forces `C(q, v) v + g(q)` mapped to memmo's coordinates (the generalised
    /// gravity at zero velocity).
    fn bias_forces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, self.inner.bias_forces().as_slice())
    }

    /// Total mass of the moving bodies.
    fn total_mass(&self) -> f64 {
        self.inner.total_mass()
    }

    /// Centre of mass (world).
    fn center_of_mass<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, &self.inner.center_of_mass())
    }

    /// World position of a URDF link or joint frame.
    fn body_position<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let b = self.inner.body_id(name).map_err(plant_err)?;
        Ok(arr1(py, &self.inner.body_position(b)))
    }

    /// An external force and torque (world frame, at the body's centre of mass).
    #[pyo3(signature = (body, force, torque=None))]
    fn set_external_wrench(&mut self, body: &str, force: &Bound<'_, PyAny>, torque: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let f = vec_arg(force, "force", Some(3))?;
        let t = match torque {
            Some(t) => vec_arg(t, "torque", Some(3))?,
            None => vec![0.0; 3],
        };
        self.inner.set_external_wrench(body, [f[0], f[1], f[2]], [t[0], t[1], t[2]]).map_err(plant_err)
    }

    /// Contacts of the last step: `{"body_floor", "robot_pole", "sole_floor"}`.
    fn contacts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let c = self.inner.contacts();
        let d = pyo3::types::PyDict::new(py);
        d.set_item("body_floor", c.body_floor)?;
        d.set_item("robot_pole", c.robot_pole)?;
        d.set_item("sole_floor", c.sole_floor)?;
        Ok(d)
    }

    /// The compiled model as MJCF text.
    fn to_xml(&self) -> PyResult<String> {
        self.inner.to_xml().map_err(plant_err)
    }

    /// Simulated time.
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    /// Integration step.
    #[getter]
    fn timestep(&self) -> f64 {
        self.inner.timestep()
    }

    /// Number of motors.
    #[getter]
    fn nu(&self) -> usize {
        self.inner.nu()
    }

    /// State size.
    #[getter]
    fn nx(&self) -> usize {
        self.nx
    }

    /// Effort limits of the motors.
    #[getter]
    fn effort_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        arr1(py, self.inner.effort_limits())
    }

    fn __repr__(&self) -> String {
        format!("MujocoPlant({}, nu={}, dt={})", self.inner.memmo_model().name, self.inner.nu(), self.inner.timestep())
    }
}

/// Registers the classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMujocoPlant>()?;
    m.add_function(wrap_pyfunction!(run_mpc, m)?)?;
    Ok(())
}
