//! The walking MPC in closed loop from Python and the command line: `memmo walk` and
//! `memmo.run_walk` (thesis Ch. 5, Alg. 2, on the MuJoCo plant).

use crate::control::{err, floats, run_spec, summary_lines, RunSpec};
use memmo_control::{Feedback, Latency, LoopOptions, Push, ScenarioKind, ScenarioOptions, WalkOptions};
use memmo_dynamics as md;
use memmo_dynamics::Preset;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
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
    /// Height of the stairstep's box (m).
    #[arg(long, default_value_t = 0.10, allow_hyphen_values = true)]
    pub step_height: f64,
    /// Trajectory-free walking (thesis Sec. 6.2.1, the push-recovery OCP: no foot references,
    /// DS 0.2 s / SS 0.8 s, a CoM goal); --gait and --step-length are then not used.
    #[arg(long)]
    pub trajectory_free: bool,
    /// The CoM goal DX,DY of trajectory-free walking, from the initial CoM (m).
    #[arg(long, allow_hyphen_values = true, requires = "trajectory_free")]
    pub com_goal: Option<String>,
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
    /// Plant time step (s).
    #[arg(long, default_value_t = 0.0005, allow_hyphen_values = true)]
    pub plant_dt: f64,
    /// Output folder (log.parquet, cycles.parquet, summary.json, PNG figures).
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
    let mut walk = WalkOptions { trajectory_free, gait: gait_name(&a.gait)?.into(), steps: a.steps, step_length: a.step_length, step_height: a.step_height, ..WalkOptions::default() };
    if let Some(g) = &a.contact_gains {
        let v = floats(g, 2, "--contact-gains")?;
        walk.contact_gains = Some([v[0], v[1]]);
    }
    let duration = match a.duration {
        Some(d) => d,
        None => walk.default_duration().map_err(err)?,
    };
    let so = ScenarioOptions { kind: ScenarioKind::Walk, preset, walk, ..ScenarioOptions::default() };
    let feedback: Feedback = a.feedback.parse().map_err(err)?;
    let pushes = a.push.iter().map(|p| p.parse::<Push>()).collect::<Result<Vec<_>, _>>().map_err(err)?;
    if !(a.plant_dt.is_finite() && a.plant_dt > 0.0) {
        return Err(format!("--plant-dt must be positive, got {}", a.plant_dt));
    }
    let lo = LoopOptions {
        duration,
        feedback,
        latency: a.latency.parse::<Latency>().map_err(err)?,
        iters: a.iters,
        threads: a.threads,
        pushes,
        progress: a.progress,
        ..LoopOptions::default()
    };
    Ok((so, lo))
}

fn options_json(a: &WalkArgs) -> Value {
    json!({
        "scenario": "walk", "trajectory_free": a.trajectory_free, "com_goal": a.com_goal, "gait": a.gait, "steps": a.steps, "step_length": a.step_length, "step_height": a.step_height,
        "model": a.model, "feedback": a.feedback, "latency": a.latency, "duration": a.duration, "iters": a.iters,
        "threads": a.threads, "contact_gains": a.contact_gains, "push": a.push, "plant_dt": a.plant_dt,
    })
}

fn run(py: Python<'_>, a: &WalkArgs) -> Result<(Value, Option<String>), String> {
    let (scenario, options) = options(a)?;
    let plot: Option<(&str, &[&str])> = (!a.no_plot).then_some(("plot_walk", &WALK_FIGURES));
    run_spec(py, RunSpec { scenario, options, plant_dt: a.plant_dt, out: a.out.clone(), recorded: options_json(a), skip_existing: a.skip_existing, plot })
}

/// Runs `memmo walk`; the text to print, or the one-line error (after writing the log of a run
/// that stopped early).
pub fn run_walk_cli(py: Python<'_>, a: WalkArgs) -> Result<String, String> {
    let (summary, error) = run(py, &a)?;
    if let Some(e) = error {
        return Err(format!("{e} (log written to {})", a.out.display()));
    }
    Ok(if a.json { summary.to_string() } else { summary_lines(&summary) })
}

/// `run_walk(out, gait="1", steps=6, model="talos-legs14", ...)`: a walking run in closed loop
/// (the keywords of `memmo walk`); returns the summary dict. A run that stops early raises
/// `RuntimeError` after writing its files.
#[pyfunction]
#[pyo3(signature = (out, gait="1".to_string(), steps=6, trajectory_free=false, com_goal=None, step_length=None, step_height=0.10, model="talos-legs14".to_string(), feedback="riccati".to_string(),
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
        plant_dt,
        out,
        no_plot: !plot,
        json: true,
        progress,
        skip_existing,
    };
    let (summary, error) = run(py, &a).map_err(PyValueError::new_err)?;
    if let Some(e) = error {
        return Err(PyRuntimeError::new_err(format!("{e} (log written to {})", a.out.display())));
    }
    py.import("json")?.call_method1("loads", (summary.to_string(),))
}

/// Registers the functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_walk, m)?)?;
    Ok(())
}
