//! The walking MPC in closed loop from Python and the command line: `memmo walk` and
//! `memmo.run_walk` (thesis Ch. 5, Alg. 2, on the MuJoCo plant).

use crate::control::{cli_text, err, floats, py_summary, run_spec, OutputArgs, RunSpec};
use memmo_control::{Feedback, Latency, LoopOptions, Push, ScenarioKind, ScenarioOptions, WalkOptions};
use memmo_dynamics as md;
use memmo_dynamics::Preset;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use serde_json::{json, Value};
use std::path::PathBuf;

/// Figures of a walking run.
pub const WALK_FIGURES: [&str; 4] = ["feet.png", "cop.png", "timing.png", "forces.png"];

/// Arguments of `memmo walk` (and the keywords of `memmo.run_walk`).
#[derive(clap::Args, Debug, Clone)]
pub struct WalkArgs {
    /// Gait of Table 5.3: 1 (10 cm steps, SS 1.1 s, DS 0.3 s), 2 (20 cm, 1.5 s, 0.75 s) or
    /// stairstep (30 cm, 3 s, 2 s: up a box and down again).
    #[arg(long, default_value = "1")]
    pub gait: String,
    /// Number of footsteps (stairstep: always 4, two up and two down).
    #[arg(long, default_value_t = 6)]
    pub steps: usize,
    /// Step length overriding the gait's (m).
    #[arg(long, allow_hyphen_values = true)]
    pub step_length: Option<f64>,
    /// Height of the stairstep's box, or the rise of the stairs after the first (m).
    #[arg(long, default_value_t = 0.10, allow_hyphen_values = true)]
    pub step_height: f64,
    /// Trajectory-free walking (thesis Sec. 6.2.1, the push-recovery OCP: no foot references,
    /// DS 0.2 s / SS 0.8 s, a CoM goal); --gait and --step-length are then not used.
    #[arg(long)]
    pub trajectory_free: bool,
    /// The CoM goal DX,DY of trajectory-free walking, from the initial CoM (m).
    #[arg(long, allow_hyphen_values = true, requires = "trajectory_free")]
    pub com_goal: Option<String>,
    /// Stairs (thesis Sec. 6.2.2): N stairs in front of the robot, climbed with the stairs OCP
    /// on the contacts the MIP contact planner (HiGHS) puts on the treads.
    #[arg(long)]
    pub stairs: Option<usize>,
    /// Rise of the first stair (m; the thesis' 6 cm; the others rise --step-height).
    #[arg(long, default_value_t = 0.06, allow_hyphen_values = true)]
    pub first_step_height: f64,
    /// Tread depth of the stairs (m).
    #[arg(long, default_value_t = 0.30, allow_hyphen_values = true)]
    pub step_depth: f64,
    /// The stairs' sigmoid high-fly clearance: `thesis` (|z - s(x)|, (6.12)) or `one-sided`
    /// (max(z - s(x), 0): a foot under the sigmoid pays the full horizontal-speed penalty).
    #[arg(long, default_value = "thesis")]
    pub high_fly: String,
    /// The stairs' sigmoid half-height abscissa relative to the next contact (m; thesis -0.16).
    #[arg(long, default_value_t = -0.16, allow_hyphen_values = true)]
    pub sigmoid_x_offset: f64,
    /// A walking library (`memmo build-library --scenario walk`): its nearest trajectory is offered
    /// as the warm start of the first solve (taken when its cost is lower; gait 1 only).
    #[arg(long)]
    pub memory: Option<PathBuf>,
    /// Robot model: talos-legs14 or talos-wb22.
    #[arg(long, default_value = "talos-legs14")]
    pub model: String,
    /// Low-level feedback at the plant rate: riccati, zoh or pd.
    #[arg(long, default_value = "riccati")]
    pub feedback: String,
    /// Latency of an MPC cycle: measured, fixed:MS or none.
    #[arg(long, default_value = "measured")]
    pub latency: String,
    /// Simulated duration in seconds (default: the walk's schedule and 1 s of standing).
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// FDDP iterations per MPC cycle.
    #[arg(long, default_value_t = 1)]
    pub iters: usize,
    /// Threads of the MPC's knot evaluations (0: 2).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Baumgarte gains KP,KD of the contact model (default 100,20; the OCP's open-loop default
    /// is 0,50).
    #[arg(long, allow_hyphen_values = true)]
    pub contact_gains: Option<String>,
    /// A push T:FX,FY,FZ:DURATION on the base (repeatable).
    #[arg(long, allow_hyphen_values = true)]
    pub push: Vec<String>,
    /// Plant step, output folder and what is printed.
    #[command(flatten)]
    pub output: OutputArgs,
}

fn gait_name(g: &str) -> Result<&'static str, String> {
    match g {
        "1" | "gait1" => Ok("gait1"),
        "2" | "gait2" => Ok("gait2"),
        "stairstep" => Ok("stairstep"),
        _ => Err(format!("unknown gait '{g}' (1, 2 or stairstep)")),
    }
}

/// The options of a `WalkArgs`, checked.
fn options(a: &WalkArgs) -> Result<(ScenarioOptions, LoopOptions), String> {
    let preset: Preset = a.model.parse().map_err(|e: md::DynamicsError| e.to_string())?;
    let trajectory_free = if a.trajectory_free {
        let g = match &a.com_goal {
            Some(g) => floats(g, 2, "--com-goal")?,
            None => vec![1.0, 0.0],
        };
        Some([g[0], g[1]])
    } else {
        None
    };
    let mut walk = WalkOptions {
        trajectory_free,
        gait: gait_name(&a.gait)?.into(),
        steps: a.steps,
        step_length: a.step_length,
        step_height: a.step_height,
        ..WalkOptions::default()
    };
    if let Some(n) = a.stairs {
        if a.trajectory_free {
            return Err("--stairs and --trajectory-free are two formulations: give one".into());
        }
        let one_sided_high_fly = match a.high_fly.as_str() {
            "thesis" => false,
            "one-sided" => true,
            o => return Err(format!("unknown --high-fly '{o}' (thesis or one-sided)")),
        };
        let st = memmo_control::scenario::StairsOptions {
            n,
            height: a.step_height,
            first_height: a.first_step_height,
            depth: a.step_depth,
            one_sided_high_fly,
            sigmoid_x_offset: a.sigmoid_x_offset,
        };
        walk.stairs = Some(st);
    }
    if let Some(g) = &a.contact_gains {
        let v = floats(g, 2, "--contact-gains")?;
        walk.contact_gains = Some([v[0], v[1]]);
    }
    let duration = match a.duration {
        Some(d) => d,
        None => walk.default_duration().map_err(err)?,
    };
    walk.memory = a.memory.clone();
    let so = ScenarioOptions { kind: ScenarioKind::Walk, preset, walk, ..ScenarioOptions::default() };
    let feedback: Feedback = a.feedback.parse().map_err(err)?;
    let pushes = a.push.iter().map(|p| p.parse::<Push>()).collect::<Result<Vec<_>, _>>().map_err(err)?;
    if !(a.output.plant_dt.is_finite() && a.output.plant_dt > 0.0) {
        return Err(format!("--plant-dt must be positive, got {}", a.output.plant_dt));
    }
    let lo = LoopOptions {
        duration,
        feedback,
        latency: a.latency.parse::<Latency>().map_err(err)?,
        iters: a.iters,
        threads: a.threads,
        pushes,
        progress: a.output.progress,
        ..LoopOptions::default()
    };
    Ok((so, lo))
}

/// The stairs' contacts from the MIP planner (`memmo.contact_planner`), over the treads the
/// scenario puts in the plant: from the feet at `half_sitting` to the landing, right foot first.
fn plan_stairs(py: Python<'_>, so: &mut ScenarioOptions) -> Result<(), String> {
    let Some(st) = so.walk.stairs else { return Ok(()) };
    st.check().map_err(err)?;
    let model = md::load_preset(so.preset, None).map_err(|e| e.to_string())?;
    let f0 = memmo_control::scenario::half_sitting_feet(&model, &["left_sole_link".into(), "right_sole_link".into()]).map_err(err)?;
    let (l, r) = (f0[0].translation, f0[1].translation);
    let x_start = st.first_tread_x(0.5 * (l.x + r.x));
    let planner = py.import("memmo.contact_planner").map_err(|e| format!("contact planner: {e}"))?;
    let surfaces = planner.call_method1("staircase", (st.n, st.height, st.first_height, st.depth, x_start)).map_err(|e| format!("contact planner: {e}"))?;
    let top = x_start + st.n as f64 * st.depth;
    let feet = pyo3::types::PyDict::new(py);
    feet.set_item("left", (l.x, l.y, l.z)).map_err(|e| e.to_string())?;
    feet.set_item("right", (r.x, r.y, r.z)).map_err(|e| e.to_string())?;
    // one contact per stair and two on the landing (the thesis' sequence has one per stair)
    let n_contacts = st.n + 2;
    let plan = planner
        .call_method1("plan_contacts", (feet, "right", (top + 0.3, 0.5 * (l.y + r.y)), surfaces, n_contacts))
        .map_err(|e| format!("contact planner: {}", e.value(py)))?;
    let mut steps = Vec::new();
    for c in plan.try_iter().map_err(|e| e.to_string())? {
        let c = c.map_err(|e| e.to_string())?;
        let f: String = c.get_item("foot").and_then(|v| v.extract()).map_err(|e| e.to_string())?;
        let p: (f64, f64, f64) = c.get_item("position").and_then(|v| v.extract()).map_err(|e| e.to_string())?;
        steps.push((usize::from(f == "right"), [p.0, p.1, p.2]));
    }
    so.walk.footsteps = Some(steps);
    Ok(())
}

fn options_json(a: &WalkArgs) -> Value {
    json!({
        "stairs": a.stairs, "memory": a.memory.as_ref().map(|p| p.display().to_string()), "first_step_height": a.first_step_height, "step_depth": a.step_depth, "high_fly": a.high_fly, "sigmoid_x_offset": a.sigmoid_x_offset,
        "scenario": "walk", "trajectory_free": a.trajectory_free, "com_goal": a.com_goal, "gait": a.gait, "steps": a.steps, "step_length": a.step_length, "step_height": a.step_height,
        "model": a.model, "feedback": a.feedback, "latency": a.latency, "duration": a.duration, "iters": a.iters,
        "threads": a.threads, "contact_gains": a.contact_gains, "push": a.push, "plant_dt": a.output.plant_dt,
    })
}

fn run(py: Python<'_>, a: &WalkArgs) -> Result<(Value, Option<String>), String> {
    let (mut scenario, mut options) = options(a)?;
    plan_stairs(py, &mut scenario)?;
    if a.duration.is_none() {
        options.duration = scenario.walk.default_duration().map_err(err)?;
    }
    let plot: Option<(&str, &[&str])> = (!a.output.no_plot).then_some(("plot_walk", &WALK_FIGURES));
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

/// Runs `memmo walk`; the text to print, or the one-line error (after writing the log of a run
/// that stopped early).
pub fn run_walk_cli(py: Python<'_>, a: WalkArgs) -> Result<String, String> {
    cli_text(run(py, &a), &a.output)
}

/// `run_walk(out, gait="1", steps=6, model="talos-legs14", ...)`: a walking run in closed loop
/// (the keywords of `memmo walk`); returns the summary dict. A run that stops early raises
/// `RuntimeError` after writing its files.
#[pyfunction]
#[pyo3(signature = (out, gait="1".to_string(), steps=6, trajectory_free=false, com_goal=None, stairs=None, first_step_height=0.06, step_depth=0.30, high_fly="thesis".to_string(), sigmoid_x_offset=-0.16, memory=None, step_length=None, step_height=0.10, model="talos-legs14".to_string(), feedback="riccati".to_string(),
    latency="measured".to_string(), duration=None, iters=1, threads=0, contact_gains=None, push=Vec::new(), plant_dt=0.0005, plot=true, progress=false,
    skip_existing=false))]
#[allow(clippy::too_many_arguments)]
fn run_walk<'py>(
    py: Python<'py>,
    out: PathBuf,
    gait: String,
    steps: usize,
    trajectory_free: bool,
    com_goal: Option<(f64, f64)>,
    stairs: Option<usize>,
    first_step_height: f64,
    step_depth: f64,
    high_fly: String,
    sigmoid_x_offset: f64,
    memory: Option<PathBuf>,
    step_length: Option<f64>,
    step_height: f64,
    model: String,
    feedback: String,
    latency: String,
    duration: Option<f64>,
    iters: usize,
    threads: usize,
    contact_gains: Option<(f64, f64)>,
    push: Vec<String>,
    plant_dt: f64,
    plot: bool,
    progress: bool,
    skip_existing: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if com_goal.is_some() && !trajectory_free {
        return Err(PyValueError::new_err("com_goal needs trajectory_free=True"));
    }
    let a = WalkArgs {
        gait,
        steps,
        trajectory_free,
        com_goal: com_goal.map(|(x, y)| format!("{x},{y}")),
        stairs,
        first_step_height,
        step_depth,
        high_fly,
        sigmoid_x_offset,
        memory,
        step_length,
        step_height,
        model,
        feedback,
        latency,
        duration,
        iters,
        threads,
        contact_gains: contact_gains.map(|(p, d)| format!("{p},{d}")),
        push,
        output: OutputArgs { plant_dt, out, no_plot: !plot, json: true, progress, skip_existing },
    };
    py_summary(py, run(py, &a), &a.output)
}

/// Registers the functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_walk, m)?)?;
    Ok(())
}
