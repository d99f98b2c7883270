//! Library building from Python and the command line: `memmo.build_library`, the
//! `memmo build-library` subcommand, and the worker entry point used by `python -m memmo.worker`.

use crate::planner::{parse_preset, plan_err, problem_options, talos_files};
use memmo_datasets::TrajectoryRecord;
use memmo_library_builder::{
    build, build_walk_library, BuildOptions, BuildSummary, Targets, Task, TaskResult, TaskRunner, WalkLibraryOptions, WalkLibrarySummary, WorkerConfig,
};
use memmo_planner::ompl::{init_ompl_rng, OmplPlanner};
use memmo_planner::{CollisionGeometry, Problem};
use memmo_scenario::{CollisionThreshold, PoleRange};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `memmo build-library`.
#[derive(clap::Args, Debug)]
pub struct BuildLibraryArgs {
    /// Model: talos-arm6 or talos-wb22.
    #[arg(long)]
    pub model: String,
    /// Scenario: avoid (planned reaching trajectories) or walk (walking OCP windows keyed by step length, direction, height; --box over those keys).
    #[arg(long, default_value = "avoid")]
    pub scenario: String,
    /// Pole axis position X,Y (base frame).
    #[arg(long, default_value = "0.6,0.3", value_parser = parse_pair)]
    pub pole: (f64, f64),
    /// Each task draws its own pole axis in XMIN:XMAX,YMIN:YMAX (base frame; --pole is then unused): the task key becomes (target, pole x, pole y) and one library serves every pole position in the range.
    #[arg(long, value_name = "XMIN:XMAX,YMIN:YMAX", allow_hyphen_values = true)]
    pub pole_range: Option<String>,
    /// Where the library OCP's collision cost starts: axis (d_min = 0.15 m from the pole's axis, thesis Sec. 7.4.2) or surface (d_min of clearance between the forearm capsule and the pole, 0.22 m from the axis).
    #[arg(long, default_value = "axis", value_parser = parse_threshold)]
    pub collision_threshold: CollisionThreshold,
    /// Number of successful trajectories (uniform targets in the box, drawn until N succeed); with --grid every grid target is planned once; walk: number of tasks.
    #[arg(long, default_value_t = 1000)]
    pub n: usize,
    /// Most targets drawn for the N trajectories (default 3 N); the failed attempts stay in the library with their reasons.
    #[arg(long)]
    pub max_attempts: Option<usize>,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker processes (default: the number of cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Output library (Parquet).
    #[arg(long)]
    pub out: PathBuf,
    /// Targets on a grid instead: NX,NY,NZ points over the box.
    #[arg(long, value_parser = parse_counts)]
    pub grid: Option<[usize; 3]>,
    /// Target box LO_X,LO_Y,LO_Z,HI_X,HI_Y,HI_Z (default 0.55,0.05,-0.25,0.75,0.55,0.25).
    #[arg(long = "box", value_parser = parse_box)]
    pub target_box: Option<[f64; 6]>,
    /// Planner time budget per task in seconds (default: arm6 2, wb22 10).
    #[arg(long)]
    pub time_limit: Option<f64>,
    /// Path simplification: rope, partial, full or none.
    #[arg(long, default_value = "rope")]
    pub simplify: String,
    /// The planner's collision model: meshes (the URDF collision meshes through Coal, as the Pinocchio + Coal baseline), hulls (their convex hulls through Coal) or capsules (one conservative capsule per mesh, the fast model).
    #[arg(long, default_value = "meshes", value_parser = parse_collision)]
    pub collision: CollisionGeometry,
    /// Start configuration of every path: the model's nq joint values Q1,Q2,... (default: half_sitting).
    // spelled out so that clap parses one comma list instead of repeated values
    #[arg(long, value_parser = parse_floats, allow_hyphen_values = true)]
    pub start: Option<::std::vec::Vec<f64>>,
    /// Shard folder (default: OUT.shards).
    #[arg(long)]
    pub shard_dir: Option<PathBuf>,
    /// Keep the shard folder after the merge.
    #[arg(long)]
    pub keep_shards: bool,
    /// No progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Plan the tasks as Ray tasks: without ADDRESS on a local Ray instance, else on the cluster at ADDRESS (HOST:PORT, ray://HOST:PORT or auto); --workers then bounds the tasks at once (default: the cluster's CPUs).
    #[arg(long, value_name = "ADDRESS", num_args = 0..=1, default_missing_value = "")]
    pub ray: Option<String>,
    /// Solve every planned trajectory to convergence offline with the library's OCP and store it next to the plan (the default; the memory then returns the optimised one).
    #[arg(long, overrides_with = "no_optimize")]
    pub optimize: bool,
    /// Store the planned trajectories only.
    #[arg(long, overrides_with = "optimize")]
    pub no_optimize: bool,
    /// Iteration cap of the offline optimisation (a row that has not converged by then keeps its plan).
    #[arg(long, default_value_t = memmo_library_builder::optimize::DEFAULT_MAX_ITER)]
    pub optimize_max_iter: usize,
}

pub(crate) fn parse_threshold(s: &str) -> Result<CollisionThreshold, String> {
    s.parse().map_err(|e: memmo_scenario::ScenarioError| e.to_string())
}

/// The planner's collision model by name (meshes, hulls or capsules).
pub(crate) fn parse_collision(s: &str) -> Result<CollisionGeometry, String> {
    s.parse().map_err(|e: memmo_planner::PlannerError| e.to_string())
}

/// `XMIN:XMAX,YMIN:YMAX` as a checked range (the CLI's message names the option).
fn pole_range(s: &str) -> Result<PoleRange, String> {
    PoleRange::parse(s).map_err(|e| format!("--pole-range: {e}"))
}

/// `pole_range=`: a string as the CLI's, or `((xmin, xmax), (ymin, ymax))`.
fn pole_range_arg(v: &Bound<'_, PyAny>) -> PyResult<PoleRange> {
    let r = match v.extract::<String>() {
        Ok(s) => PoleRange::parse(&s),
        Err(_) => {
            let ((x0, x1), (y0, y1)): ((f64, f64), (f64, f64)) =
                v.extract().map_err(|_| PyValueError::new_err("pole_range: expected ((xmin, xmax), (ymin, ymax)) or 'XMIN:XMAX,YMIN:YMAX'"))?;
            let r = PoleRange { x: [x0, x1], y: [y0, y1] };
            r.check().map(|_| r)
        }
    };
    r.map_err(|e| PyValueError::new_err(format!("pole_range: {e}")))
}

pub(crate) fn parse_floats(s: &str) -> Result<Vec<f64>, String> {
    s.split(',').map(|p| p.trim().parse::<f64>().map_err(|_| format!("'{p}' is not a number"))).collect::<Result<Vec<f64>, String>>().and_then(|v| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(v)
        } else {
            Err("non-finite value".into())
        }
    })
}

pub(crate) fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let v = parse_floats(s)?;
    if v.len() != 2 {
        return Err(format!("expected X,Y, got '{s}'"));
    }
    Ok((v[0], v[1]))
}

fn parse_box(s: &str) -> Result<[f64; 6], String> {
    let v = parse_floats(s)?;
    v.try_into().map_err(|_| format!("expected 6 numbers, got '{s}'"))
}

fn parse_counts(s: &str) -> Result<[usize; 3], String> {
    let v: Vec<usize> = s.split(',').map(|p| p.trim().parse::<usize>().map_err(|_| format!("'{p}' is not a count"))).collect::<Result<_, _>>()?;
    let a: [usize; 3] = v.try_into().map_err(|_| format!("expected NX,NY,NZ, got '{s}'"))?;
    if a.contains(&0) {
        return Err("grid counts must be >= 1".into());
    }
    Ok(a)
}

fn python_exe(py: Python<'_>) -> PyResult<PathBuf> {
    let exe: String = py.import("sys")?.getattr("executable")?.extract()?;
    Ok(PathBuf::from(exe))
}

fn targets(grid: Option<[usize; 3]>, bx: Option<[f64; 6]>) -> Targets {
    targets_in(grid, bx, memmo_library_builder::DEFAULT_BOX)
}

fn targets_in(grid: Option<[usize; 3]>, bx: Option<[f64; 6]>, default: ([f64; 3], [f64; 3])) -> Targets {
    let (lo, hi) = match bx {
        Some(b) => ([b[0], b[1], b[2]], [b[3], b[4], b[5]]),
        None => default,
    };
    match grid {
        Some(counts) => Targets::Grid { lo, hi, counts },
        None => Targets::Uniform { lo, hi },
    }
}

/// A walking library (`--scenario walk`): the keys are (step length, direction, height), each
/// task solved offline with the walking OCP; no planner, no worker process.
#[allow(clippy::too_many_arguments)]
fn walk_options(
    py: Python<'_>,
    model: &str,
    out: PathBuf,
    n: usize,
    seed: u64,
    workers: Option<usize>,
    grid: Option<[usize; 3]>,
    bx: Option<[f64; 6]>,
    shard_dir: Option<PathBuf>,
    progress: bool,
) -> Result<WalkLibraryOptions, String> {
    let mut o = WalkLibraryOptions::new(model, out);
    o.n = n;
    o.seed = seed;
    if let Some(w) = workers {
        o.workers = w;
    }
    o.targets = targets_in(grid, bx, memmo_library_builder::WALK_BOX);
    o.shard_dir = shard_dir;
    o.progress = progress;
    o.robot_files = Some(talos_files(py).map_err(|e| e.to_string())?);
    Ok(o)
}

fn walk_text(s: &WalkLibrarySummary, out: &std::path::Path) -> String {
    format!(
        "{}: {} walking tasks, {} converged ({} solved now, mean {:.1} FDDP iterations), {:.1} s",
        out.display(),
        s.n,
        s.converged,
        s.ran,
        s.mean_iterations,
        s.wall_s
    )
}

/// Runs `memmo build-library`; returns the text to print.
pub fn run_cli(py: Python<'_>, a: BuildLibraryArgs) -> Result<String, String> {
    if a.scenario == "walk" {
        if a.max_attempts.is_some() {
            return Err("--max-attempts is for the planned scenarios: a walking library solves each of its --n tasks once".into());
        }
        if a.ray.is_some() {
            return Err("--ray is for the planned scenarios: a walking library solves its tasks in this process".into());
        }
        if a.pole_range.is_some() {
            return Err("--pole-range is for the avoid scenario: a walking library has no pole".into());
        }
        if a.collision_threshold != CollisionThreshold::Axis {
            return Err("--collision-threshold is for the avoid scenario: a walking library has no pole".into());
        }
        if a.optimize {
            return Err("--optimize is for the planned scenarios: a walking library's windows are solved by their OCP already".into());
        }
        let o = walk_options(py, &a.model, a.out.clone(), a.n, a.seed, a.workers, a.grid, a.target_box, a.shard_dir.clone(), !a.no_progress)?;
        let s = py.detach(|| build_walk_library(&o)).map_err(|e| e.to_string())?;
        return Ok(if a.json { serde_json::to_string(&s).unwrap_or_default() } else { walk_text(&s, &a.out) });
    }
    let python = python_exe(py).map_err(|e| e.to_string())?;
    let files = talos_files(py).map_err(|e| e.to_string())?;
    let mut o = BuildOptions::new(&a.model, &a.out, python);
    o.scenario = a.scenario;
    o.pole = [a.pole.0, a.pole.1];
    o.pole_range = a.pole_range.as_deref().map(pole_range).transpose()?;
    o.collision_threshold = a.collision_threshold;
    o.optimize = !a.no_optimize;
    o.optimize_max_iter = a.optimize_max_iter;
    o.n = a.n;
    o.max_attempts = a.max_attempts;
    o.seed = a.seed;
    if let Some(w) = a.workers {
        o.workers = w;
    }
    o.targets = targets(a.grid, a.target_box);
    o.time_limit = a.time_limit;
    o.simplify = a.simplify;
    o.collision = a.collision;
    o.start = a.start;
    o.shard_dir = a.shard_dir;
    o.keep_shards = a.keep_shards;
    o.progress = !a.no_progress;
    o.robot_files = Some(files);
    o.print_summary = false;
    o.interrupt = Some(Box::new(|| Python::attach(|py| py.check_signals().is_err())));
    if let Some(address) = &a.ray {
        memmo_library_builder::ray::use_ray(&mut o, Some(address.as_str()).filter(|s| !s.is_empty()), a.workers).map_err(|e| e.to_string())?;
    }
    let json = a.json;
    let s = py.detach(|| build(o)).map_err(|e| e.to_string())?;
    Ok(if json { serde_json::to_string(&s).unwrap_or_default() } else { s.text() })
}

fn summary_dict<'py>(py: Python<'py>, s: &BuildSummary) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("out", &s.out)?;
    d.set_item("n", s.n)?;
    d.set_item("attempts", s.attempts)?;
    d.set_item("max_attempts", s.max_attempts)?;
    d.set_item("ok", s.ok)?;
    d.set_item("failed", s.failed.clone())?;
    d.set_item("rejected", s.rejected)?;
    d.set_item("ran", s.ran)?;
    d.set_item("resumed", s.resumed)?;
    d.set_item("wall_s", s.wall_s)?;
    d.set_item("trajectories_per_s", s.trajectories_per_s)?;
    d.set_item("mean_task_s", s.mean_task_s)?;
    d.set_item("inexact_rng", s.inexact_rng)?;
    d.set_item("workers", s.workers)?;
    d.set_item("optimized", s.optimized)?;
    d.set_item("optimization_failed", s.optimization_failed.clone())?;
    d.set_item("mean_opt_iterations", s.mean_opt_iterations)?;
    Ok(d)
}

/// `build_library(model, out, n=1000, seed=0, workers=None, pole=(0.6, 0.3), scenario="avoid",
/// grid=None, box=None, time_limit=None, simplify="rope", start=None, shard_dir=None,
/// keep_shards=False, progress=False, max_attempts=None, pole_range=None,
/// collision_threshold="axis", optimize=True, optimize_max_iter=500, collision="meshes")`: builds (or resumes)
/// a library of `n` successful trajectories (at most `max_attempts` targets drawn, default
/// 3 n); returns the summary dict. `start`: the configuration q every path starts from
/// (default half_sitting). `pole_range`: `((xmin, xmax), (ymin, ymax))` or
/// `"XMIN:XMAX,YMIN:YMAX"`, each task drawing its pole axis there (task keys
/// `(target, pole x, pole y)`). `collision_threshold`: `"axis"` (the library OCP's collision
/// cost starts 0.15 m from the pole's axis) or `"surface"` (0.15 m of clearance).
/// `optimize`: each plan is also solved to convergence offline with the library's OCP (at most
/// `optimize_max_iter` FDDP iterations) and stored next to it (`xs_opt`, `us_opt`).
#[pyfunction]
#[pyo3(signature = (model, out, n=1000, seed=0, workers=None, pole=(0.6, 0.3), scenario="avoid".to_string(), grid=None, r#box=None, time_limit=None, simplify="rope".to_string(), start=None, shard_dir=None, keep_shards=false, progress=false, max_attempts=None, pole_range=None, collision_threshold="axis".to_string(), optimize=true, optimize_max_iter=memmo_library_builder::optimize::DEFAULT_MAX_ITER, collision="meshes".to_string()))]
#[allow(clippy::too_many_arguments)]
fn build_library<'py>(
    py: Python<'py>,
    model: &str,
    out: PathBuf,
    n: usize,
    seed: u64,
    workers: Option<usize>,
    pole: (f64, f64),
    scenario: String,
    grid: Option<[usize; 3]>,
    r#box: Option<[f64; 6]>,
    time_limit: Option<f64>,
    simplify: String,
    start: Option<Vec<f64>>,
    shard_dir: Option<PathBuf>,
    keep_shards: bool,
    progress: bool,
    max_attempts: Option<usize>,
    pole_range: Option<&Bound<'py, PyAny>>,
    collision_threshold: String,
    optimize: bool,
    optimize_max_iter: usize,
    collision: String,
) -> PyResult<Bound<'py, PyDict>> {
    parse_preset(model)?;
    let collision = parse_collision(&collision).map_err(|e| PyValueError::new_err(format!("collision: {e}")))?;
    let pole_range = pole_range.map(pole_range_arg).transpose()?;
    let collision_threshold = parse_threshold(&collision_threshold).map_err(|e| PyValueError::new_err(format!("collision_threshold: {e}")))?;
    if scenario == "walk" {
        if pole_range.is_some() {
            return Err(PyValueError::new_err("pole_range is for the avoid scenario: a walking library has no pole"));
        }
        if collision_threshold != CollisionThreshold::Axis {
            return Err(PyValueError::new_err("collision_threshold is for the avoid scenario: a walking library has no pole"));
        }
        let o = walk_options(py, model, out, n, seed, workers, grid, r#box, shard_dir, progress).map_err(PyValueError::new_err)?;
        let s = py.detach(|| build_walk_library(&o)).map_err(|e| match e {
            memmo_library_builder::BuildError::InvalidArgument(m) => PyValueError::new_err(m),
            other if other.is_user_input() => PyValueError::new_err(other.to_string()),
            other => PyRuntimeError::new_err(other.to_string()),
        })?;
        let d = PyDict::new(py);
        d.set_item("n", s.n)?;
        d.set_item("converged", s.converged)?;
        d.set_item("ran", s.ran)?;
        d.set_item("mean_iterations", s.mean_iterations)?;
        d.set_item("wall_s", s.wall_s)?;
        return Ok(d);
    }
    let mut o = BuildOptions::new(model, out, python_exe(py)?);
    o.scenario = scenario;
    o.pole = [pole.0, pole.1];
    o.pole_range = pole_range;
    o.collision_threshold = collision_threshold;
    o.optimize = optimize;
    o.optimize_max_iter = optimize_max_iter;
    o.n = n;
    o.max_attempts = max_attempts;
    o.seed = seed;
    if let Some(w) = workers {
        o.workers = w;
    }
    o.targets = targets(grid, r#box);
    o.time_limit = time_limit;
    o.simplify = simplify;
    o.collision = collision;
    o.start = start;
    o.shard_dir = shard_dir;
    o.keep_shards = keep_shards;
    o.progress = progress;
    o.robot_files = Some(talos_files(py)?);
    o.print_summary = false;
    let s = py.detach(|| build(o)).map_err(|e| match e {
        memmo_library_builder::BuildError::InvalidArgument(m) => PyValueError::new_err(m),
        other if other.is_user_input() => PyValueError::new_err(other.to_string()),
        other => PyRuntimeError::new_err(other.to_string()),
    })?;
    summary_dict(py, &s)
}

pub(crate) struct Runner<'py> {
    pub(crate) py: Python<'py>,
    pub(crate) planner: OmplPlanner,
    pub(crate) x0: Vec<f64>,
}

impl TaskRunner for Runner<'_> {
    fn should_stop(&mut self) -> bool {
        self.py.check_signals().is_err()
    }

    fn run(&mut self, id: u64, task: Task) -> TaskResult {
        let (theta, key) = (task.target, task.key());
        let failed = |status: String| TaskResult {
            record: TrajectoryRecord::failed(id, key.clone(), self.x0.clone(), status),
            t_task: 0.0,
            rng_exact: false,
            base_residual: 0.0,
        };
        match self.planner.plan_with_pole(self.py, id, theta, task.pole) {
            Ok(o) => {
                let mut rec = match &o.trajectory {
                    Some(t) if o.status.is_ok() => {
                        let mut r = TrajectoryRecord::ok(id, key.clone(), self.x0.clone(), t.xs.clone(), t.us.clone());
                        r.min_clearance = Some(t.min_clearance);
                        r
                    }
                    _ => TrajectoryRecord::failed(id, key.clone(), self.x0.clone(), o.status.to_string()),
                };
                if o.stats.n_goals > 0 {
                    rec.planner_time_s = Some(o.stats.planner_time);
                    rec.tree_nodes = o.stats.tree_nodes;
                    rec.path_length = o.stats.path_length.filter(|v| v.is_finite());
                }
                TaskResult { record: rec, t_task: o.stats.t_task, rng_exact: o.stats.rng_exact, base_residual: o.stats.base_residual }
            }
            Err(e) => failed(format!("error:{}", e.to_string().lines().next().unwrap_or("").replace(['@', '\n'], " "))),
        }
    }
}

/// A worker's planner and the start state of its records, from its configuration (also the
/// Ray tasks' runner, `crate::ray_task`).
pub(crate) fn worker_planner(py: Python<'_>, cfg: &WorkerConfig) -> PyResult<(OmplPlanner, Vec<f64>)> {
    let preset = parse_preset(&cfg.model)?;
    let mut opts = problem_options(preset, Some((cfg.pole[0], cfg.pole[1])), true, true, cfg.time_limit, &cfg.simplify, None, &cfg.collision)?;
    opts.start = cfg.start.clone();
    let files = talos_files(py)?;
    let ou = py.import("ompl.util")?;
    ou.call_method1("setLogLevel", (ou.getattr("LOG_ERROR")?,))?;
    init_ompl_rng(py, cfg.seed, cfg.max_task).map_err(plan_err)?;
    let problem = Arc::new(py.detach(|| Problem::new(preset, Some(&files), opts)).map_err(plan_err)?);
    let mut x0 = problem.q_start.as_slice().to_vec();
    x0.extend(std::iter::repeat_n(0.0, problem.model.nv));
    Ok((OmplPlanner::new(problem, cfg.seed), x0))
}

/// The worker loop (`python -m memmo.worker`): reads its configuration and then task lines on
/// stdin, writes one frame per task to the file descriptor `out_fd`. Returns the exit code.
#[pyfunction]
fn library_worker(py: Python<'_>, out_fd: i32) -> PyResult<i32> {
    use std::os::fd::FromRawFd;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let mut line = String::new();
    input.read_line(&mut line).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let cfg: WorkerConfig = serde_json::from_str(line.trim()).map_err(|e| PyValueError::new_err(format!("worker configuration: {e}")))?;
    let (planner, x0) = worker_planner(py, &cfg)?;
    let mut runner = Runner { py, planner, x0 };
    // SAFETY: the descriptor was duplicated for us by memmo.worker and is owned by this loop.
    let file = unsafe { std::fs::File::from_raw_fd(out_fd) };
    let mut out = std::io::BufWriter::new(file);
    let r = memmo_library_builder::worker_loop(&mut input, &mut out, &mut runner);
    let _ = out.flush();
    match r {
        Ok(_) => Ok(0),
        Err(memmo_library_builder::BuildError::Interrupted) => Ok(130),
        Err(e) => {
            eprintln!("memmo worker: {e}");
            Ok(1)
        }
    }
}

/// Registers the library API.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(build_library, m)?)?;
    m.add_function(wrap_pyfunction!(library_worker, m)?)?;
    Ok(())
}
