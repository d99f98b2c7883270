//! The builder: samples the tasks, runs them in worker processes (each with its own Python
//! interpreter), journals every result as it arrives, flushes shards, resumes after a kill
//! without redoing finished tasks, merges the final library and summarises.
//!
//! Files of a run (next to the output, `<out>.shards/`): `run.json` (what defines the run),
//! `shard-NNNNNN.parquet` (complete shards, datasets crate), `journal.bin` (frames received
//! since the last shard; a frame cut by a kill is ignored).

use crate::codec::{decode, decode_all, Frame, TaskResult};
use crate::error::{io, BuildError, Result};
use crate::optimize::Optimizer;
use crate::region::ReachRegion;
use crate::tasks::{Targets, Task};
use crate::worker::{task_line, WorkerConfig};
use memmo_datasets::{Expectation, Generator, LibraryMeta, LibraryWriter, TrajectoryRecord};
use memmo_dynamics::{Preset, RobotFiles};
use memmo_planner::CollisionGeometry;
use memmo_scenario::{AvoidScenario, CollisionThreshold, Obstacle, Pole, PoleRange, TaskFrame};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Instant;

/// Generator name written in the metadata.
pub const GENERATOR: &str = "memmo-library-builder";

/// Hook that fills the `cost` column; by default ([`BuildOptions::cost_hook`] `None`) the
/// column holds the cost of (xs, us) under the library's `avoid` OCP for the task's target.
pub type AvoidCostHook = Box<dyn Fn(&TrajectoryRecord) -> Option<f64> + Send>;

type CostFill<'a> = dyn Fn(&TrajectoryRecord) -> Option<f64> + 'a;

/// Options of a build.
pub struct BuildOptions {
    /// Model preset (`talos-arm6` or `talos-wb22`).
    pub model: String,
    /// Scenario (only `avoid`).
    pub scenario: String,
    /// Pole axis (x, y), base frame.
    pub pole: [f64; 2],
    /// The range each task draws its pole axis from (`pole` is then unused): the task key
    /// becomes `(target, pole x, pole y)` and one library serves every pole in the range.
    pub pole_range: Option<PoleRange>,
    /// Where the library's collision cost starts (its `ocp_params`: the cost column, the
    /// memory's refinement and the grid use it): `d_min` from the pole's axis (default) or
    /// from its surface.
    pub collision_threshold: CollisionThreshold,
    /// Number of successful trajectories (uniform targets: tasks are drawn until `n` succeed
    /// or `max_attempts` were made); a grid plans each of its targets once instead.
    pub n: usize,
    /// Most tasks drawn for `n` successes (`None`: `3 n`); below `n` is an error.
    pub max_attempts: Option<usize>,
    /// Run seed.
    pub seed: u64,
    /// Worker processes.
    pub workers: usize,
    /// Output library.
    pub out: PathBuf,
    /// Targets.
    pub targets: Targets,
    /// Planner time budget per task (s), `None` for the model's default (arm6 2 s, wb22 10 s).
    pub time_limit: Option<f64>,
    /// Path simplification.
    pub simplify: String,
    /// The planner's collision model (default: the URDF meshes, through Coal).
    pub collision: CollisionGeometry,
    /// Start configuration `q` of every path (`nq` values); `None`: half_sitting. The task
    /// frame stays the half_sitting base whatever the start.
    pub start: Option<Vec<f64>>,
    /// Interpreter of the workers (`sys.executable`).
    pub python: PathBuf,
    /// Worker module (`python -m <module>`).
    pub worker_module: String,
    /// Extra environment of the workers (the Ray bridge's address, see [`crate::ray`]).
    pub worker_env: Vec<(String, String)>,
    /// Tasks in flight per worker: 2 hide a process's round trip; a bridge to a cluster
    /// takes many and submits as many as the cluster has CPUs.
    pub inflight: usize,
    /// Shard folder (default `<out>.shards`).
    pub shard_dir: Option<PathBuf>,
    /// Show the progress bar.
    pub progress: bool,
    /// Keep the shard folder after the merge.
    pub keep_shards: bool,
    /// Records per shard.
    pub shard_rows: usize,
    /// Robot files (for the metadata and the workers).
    pub robot_files: Option<RobotFiles>,
    /// A cost hook replacing the default (the library's `avoid` OCP).
    pub cost_hook: Option<AvoidCostHook>,
    /// Print the summary to stdout.
    pub print_summary: bool,
    /// Polled while waiting for the workers: true interrupts the build (Ctrl-C).
    pub interrupt: Option<Box<dyn Fn() -> bool + Send>>,
    /// Solve every planned trajectory to convergence with the library's OCP and store the
    /// result next to the plan ([`crate::optimize`]; default on).
    pub optimize: bool,
    /// Iteration cap of that optimisation.
    pub optimize_max_iter: usize,
}

impl BuildOptions {
    /// Defaults for a model and an output.
    pub fn new(model: &str, out: impl Into<PathBuf>, python: impl Into<PathBuf>) -> Self {
        BuildOptions {
            model: model.into(),
            scenario: "avoid".into(),
            pole: [0.6, 0.3],
            pole_range: None,
            collision_threshold: CollisionThreshold::Axis,
            n: 1000,
            max_attempts: None,
            seed: 0,
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            out: out.into(),
            targets: Targets::default(),
            time_limit: None,
            simplify: "rope".into(),
            collision: CollisionGeometry::default(),
            start: None,
            python: python.into(),
            worker_module: "memmo.worker".into(),
            worker_env: Vec::new(),
            inflight: 2,
            shard_dir: None,
            progress: true,
            keep_shards: false,
            shard_rows: 100,
            robot_files: None,
            cost_hook: None,
            print_summary: true,
            interrupt: None,
            optimize: true,
            optimize_max_iter: crate::optimize::DEFAULT_MAX_ITER,
        }
    }
}

/// What defines a run (compared on resume).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Model.
    pub model: String,
    /// Model fingerprint.
    pub model_hash: String,
    /// Scenario.
    pub scenario: String,
    /// Pole.
    pub pole: [f64; 2],
    /// The range of the tasks' poles (absent in run folders of earlier versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pole_range: Option<PoleRange>,
    /// The collision threshold of the library's OCP (run folders and libraries of earlier
    /// versions were built with the surface one).
    #[serde(default = "CollisionThreshold::unrecorded")]
    pub collision_threshold: CollisionThreshold,
    /// Successful trajectories asked for (uniform targets) or the grid's size.
    pub n: usize,
    /// Whether `n` counts successful trajectories (false: a grid, or a run folder of an
    /// earlier version, where `n` counted tasks).
    #[serde(default)]
    pub trajectories: bool,
    /// Seed.
    pub seed: u64,
    /// Targets.
    pub targets: Targets,
    /// Time limit.
    pub time_limit: Option<f64>,
    /// Simplification.
    pub simplify: String,
    /// The planner's collision model (run folders of earlier versions: capsules).
    #[serde(default = "unrecorded_collision")]
    pub collision: String,
    /// Start configuration (`None`: half_sitting).
    #[serde(default)]
    pub start: Option<Vec<f64>>,
    /// Generator version.
    pub version: String,
    /// The optimisation's iteration cap, `None`: not optimised (absent from runs before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimize: Option<usize>,
}

/// The collision model of run folders and worker configurations that do not record one: the
/// capsules, the only model before the mesh one.
pub fn unrecorded_collision() -> String {
    CollisionGeometry::Capsules.to_string()
}

/// The library metadata's words for the planner's collision model.
fn collision_description(spec: &RunSpec) -> String {
    let what = match spec.collision.parse() {
        Ok(CollisionGeometry::Meshes) => {
            "the URDF collision meshes (Coal 3 BVH, capsule and convex-hull broad phase)"
        }
        Ok(CollisionGeometry::Hulls) => {
            "the convex hulls of the URDF collision meshes (Coal 3, conservative)"
        }
        _ => "capsules fitted to the URDF collision meshes (conservative)",
    };
    format!("{what} + forearm capsule r 0.05, against the pole capsule")
}

/// Most attempts a build may be asked for.
pub const MAX_ATTEMPTS: usize = 10_000_000;

/// The end-of-run summary.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BuildSummary {
    /// Output file.
    pub out: String,
    /// Successful trajectories asked for (a grid: its number of targets).
    pub n: usize,
    /// Whether `n` counts successful trajectories (uniform targets) rather than tasks (grid).
    pub trajectories: bool,
    /// Attempts in the library (its rows: successes and failures).
    pub attempts: usize,
    /// The attempt budget.
    pub max_attempts: usize,
    /// Successful attempts (the trajectories the memory uses).
    pub ok: usize,
    /// Failed attempts by reason (status up to ':' or '@', `dense_invalid:<why>` and
    /// `rejected:<why>` kept), the rejected targets included.
    pub failed: BTreeMap<String, usize>,
    /// Targets rejected before planning (inside the pole or a fixed body), among `failed`.
    pub rejected: usize,
    /// Attempts of the library made by this invocation.
    pub ran: usize,
    /// Attempts of the library found done (resume).
    pub resumed: usize,
    /// Wall time of this invocation (s).
    pub wall_s: f64,
    /// Successful trajectories of this invocation per second of wall time.
    pub trajectories_per_s: f64,
    /// Mean task time in a worker (s).
    pub mean_task_s: f64,
    /// Tasks that did not get their exact OMPL RNG slot.
    pub inexact_rng: usize,
    /// Workers used.
    pub workers: usize,
    /// Successful rows whose optimisation converged and passed the check (`opt_status` ok).
    pub optimized: usize,
    /// Successful rows whose optimisation failed, by reason (`not_converged`, `collision`,
    /// `self_collision`, `com`, `error`); they keep their planned trajectory.
    pub optimization_failed: BTreeMap<String, usize>,
    /// Mean FDDP iterations of the optimisations (NaN: none).
    pub mean_opt_iterations: f64,
}

impl BuildSummary {
    /// The human-readable summary.
    pub fn text(&self) -> String {
        let mut s = format!(
            "library {}: {} trajectories ({} asked for) in {} attempts (at most {}), {} run now ({} resumed), {} workers\n",
            self.out, self.ok, self.n, self.attempts, self.max_attempts, self.ran, self.resumed, self.workers
        );
        if self.rejected > 0 {
            s.push_str(&format!(
                "  rejected before planning (target inside the pole or the body): {}\n",
                self.rejected
            ));
        }
        if self.failed.is_empty() {
            s.push_str("  failures: none\n");
        } else {
            let parts: Vec<String> = self
                .failed
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            s.push_str(&format!("  failures: {}\n", parts.join(", ")));
        }
        if self.optimized > 0 || !self.optimization_failed.is_empty() {
            let failed: Vec<String> = self
                .optimization_failed
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            s.push_str(&format!(
                "  optimised to convergence: {} of {} (mean {:.1} FDDP iterations); kept planned: {}\n",
                self.optimized,
                self.ok,
                self.mean_opt_iterations,
                if failed.is_empty() {
                    "none".to_string()
                } else {
                    failed.join(", ")
                }
            ));
        }
        s.push_str(&format!(
            "  wall {:.2} s, mean task {:.1} ms, {:.2} trajectories/s\n",
            self.wall_s,
            self.mean_task_s * 1e3,
            self.trajectories_per_s
        ));
        s
    }
}

impl BuildSummary {
    /// An error when the attempts ran out before `n` trajectories succeeded (the library holds
    /// what did, its run folder is kept to resume with more attempts).
    pub fn check_complete(&self) -> Result<()> {
        if self.trajectories && self.ok < self.n {
            return Err(BuildError::Exhausted(format!(
                "only {} of the {} trajectories asked for succeeded in {} attempts (--max-attempts {}); {} holds them with the failed attempts; run again with a larger --max-attempts to go on",
                self.ok, self.n, self.attempts, self.max_attempts, self.out
            )));
        }
        Ok(())
    }
}

fn reason(status: &str) -> String {
    if status == "ok" {
        return "ok".into();
    }
    let head = status.split('@').next().unwrap_or(status);
    if head.starts_with("dense_invalid")
        || head.starts_with("error")
        || head.starts_with("rejected")
    {
        // keep one level of detail: dense_invalid:collision, error:ompl
        let mut it = head.splitn(3, ':');
        let a = it.next().unwrap_or("");
        match it.next() {
            Some(b) => format!("{a}:{b}"),
            None => a.into(),
        }
    } else {
        head.split(':').next().unwrap_or(head).into()
    }
}

/// The pole of a build, in the task frame (the base at the initial state): `opts.pole`, or the
/// centre of the range the tasks draw their poles from.
fn pole(opts: &BuildOptions) -> Pole {
    let [x, y] = opts.pole_range.map_or(opts.pole, |r| r.centre());
    Pole {
        x,
        y,
        ..Pole::default()
    }
}

/// Obstacle description of the metadata (the scenario crate's form).
fn obstacle(opts: &BuildOptions) -> serde_json::Value {
    let frame = if opts.model == "talos-wb22" {
        TaskFrame::BaseAtStart
    } else {
        TaskFrame::Base
    };
    match &opts.pole_range {
        Some(r) => Obstacle::pole_in_range(pole(opts), *r, frame),
        None => Obstacle::pole(pole(opts), frame),
    }
    .to_json()
}

/// What makes two builds the same library (the run description without the generator
/// version, so an upgrade does not orphan complete libraries).
fn run_identity(spec: &RunSpec) -> serde_json::Value {
    let mut v = serde_json::to_value(spec).unwrap_or(serde_json::Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("version");
    }
    v
}

/// Metadata of a build.
pub fn library_meta(opts: &BuildOptions, spec: &RunSpec, nx: usize, nu: usize) -> LibraryMeta {
    let key_dim = if opts.pole_range.is_some() { 5 } else { 3 };
    let mut m = LibraryMeta::new(opts.model.clone(), nx, nu, key_dim);
    m.model_hash = spec.model_hash.clone();
    m.ocp = opts.scenario.clone();
    // the avoid OCP of SPEC section 7, as the refiner and the cost column read it back
    let mut params = AvoidScenario::for_free_flyer(opts.model == "talos-wb22");
    params.collision_threshold = opts.collision_threshold;
    m.ocp_params = params.to_json();
    m.obstacle = obstacle(opts);
    m.generator = Generator {
        name: GENERATOR.into(),
        version: env!("CARGO_PKG_VERSION").into(),
    };
    m.seed = opts.seed;
    let mut put = |k: &str, v: serde_json::Value| {
        m.extra.insert(k.into(), v.to_string());
    };
    put(
        "targets",
        serde_json::to_value(&spec.targets).unwrap_or(serde_json::Value::Null),
    );
    put("n", json!(spec.n));
    put("run", run_identity(spec));
    put(
        "start",
        spec.start
            .as_ref()
            .map_or(json!("half_sitting"), |q| json!(q)),
    );
    put(
        "planner",
        json!({"name": "RRTConnect", "space": if opts.model == "talos-wb22" { "ProjectedStateSpace(R^28)" } else { "RealVectorStateSpace(6)" },
        "time_limit_s": spec.time_limit, "simplify": spec.simplify, "goals": 3}),
    );
    put(
        "collision",
        json!({"model": collision_description(spec), "geometry": spec.collision, "pole_margin": 0.01}),
    );
    let theta =
        "target position of gripper_left_joint in the base frame (half-sitting base for wb22)";
    put(
        "theta",
        if opts.pole_range.is_some() {
            json!(format!(
                "{theta}, then the task's pole axis (x, y) in the same frame"
            ))
        } else {
            json!(theta)
        },
    );
    put("state", json!("x = [q (pinocchio, quaternion xyzw for the free flyer), v]; v_0 = 0, v_t = difference(q_{t-1}, q_t)/dt"));
    put("us", json!("quasi-static: arm6 g(q_t); wb22 actuated rows of g(q_t) - Jc^T lambda (min-norm sole wrenches, LOCAL)"));
    if let Some(max_iter) = spec.optimize {
        put(
            "optimization",
            json!({"solver": "FDDP", "ocp": "ocp_params (the row's own target and pole)", "warm_start": "the planned xs, us (infeasible start)",
                   "max_iter": max_iter, "converged": "feasible and stop < th_stop (1e-9)",
                   "check": "the planner's validity test (collision model above) on every optimised state",
                   "columns": "opt_status, xs_opt, us_opt, cost_opt, opt_iterations, opt_time_s, opt_min_clearance"}),
        );
    }
    m
}

fn preset_of(model: &str) -> Result<Preset> {
    match model {
        "talos-arm6" => Ok(Preset::TalosArm6),
        "talos-wb22" => Ok(Preset::TalosWb22),
        other => Err(BuildError::InvalidArgument(format!(
            "unknown model '{other}' (use talos-arm6 or talos-wb22)"
        ))),
    }
}

/// Default shard folder of an output.
pub fn default_shard_dir(out: &Path) -> PathBuf {
    let mut name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".shards");
    out.with_file_name(name)
}

struct WorkerProc {
    child: Child,
    stdin: Option<ChildStdin>,
    inflight: VecDeque<u64>,
    alive: bool,
}

enum Event {
    Result(usize, Box<TaskResult>, Vec<u8>),
    Exit(usize, String),
}

fn spawn_worker(
    opts: &BuildOptions,
    cfg: &WorkerConfig,
    wid: usize,
    tx: mpsc::Sender<Event>,
) -> Result<WorkerProc> {
    let mut cmd = Command::new(&opts.python);
    cmd.arg("-m")
        .arg(&opts.worker_module)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    for v in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"] {
        cmd.env(v, "1");
    }
    cmd.envs(opts.worker_env.iter().map(|(k, v)| (k, v)));
    if let Some(f) = &opts.robot_files {
        if let Some(robots) = f.urdf.ancestors().nth(3) {
            cmd.env("MEMMO_ROBOT_DATA", robots);
        }
    }
    let mut child = cmd.spawn().map_err(|e| {
        BuildError::Worker(format!(
            "cannot start {} -m {}: {e}",
            opts.python.display(),
            opts.worker_module
        ))
    })?;
    let mut stdin = child
        .stdin
        .take()
        .ok_or_else(|| BuildError::Worker("no stdin".into()))?;
    let mut stdout = child
        .stdout
        .take()
        .ok_or_else(|| BuildError::Worker("no stdout".into()))?;
    let line = serde_json::to_string(cfg).map_err(|e| BuildError::Worker(e.to_string()))? + "\n";
    stdin
        .write_all(line.as_bytes())
        .map_err(|e| io("worker stdin", e))?;
    std::thread::spawn(move || {
        let mut buf: Vec<u8> = Vec::new();
        let mut chunk = vec![0u8; 1 << 16];
        loop {
            match stdout.read(&mut chunk) {
                Ok(0) | Err(_) => {
                    let why = if buf.is_empty() {
                        "exited".to_string()
                    } else {
                        format!("exited with {} undecoded bytes", buf.len())
                    };
                    let _ = tx.send(Event::Exit(wid, why));
                    return;
                }
                Ok(k) => buf.extend_from_slice(&chunk[..k]),
            }
            loop {
                match decode(&buf) {
                    Frame::Ok(r, n) => {
                        let bytes: Vec<u8> = buf.drain(..n).collect();
                        if tx.send(Event::Result(wid, r, bytes)).is_err() {
                            return;
                        }
                    }
                    Frame::Incomplete => break,
                    Frame::Corrupt => {
                        let _ = tx.send(Event::Exit(wid, "sent a corrupt frame".into()));
                        return;
                    }
                }
            }
        }
    });
    Ok(WorkerProc {
        child,
        stdin: Some(stdin),
        inflight: VecDeque::new(),
        alive: true,
    })
}

fn send_task(w: &mut WorkerProc, id: u64, task: &Task) -> bool {
    let sent = w.stdin.as_mut().is_some_and(|s| {
        s.write_all(task_line(id, task).as_bytes())
            .and_then(|_| s.flush())
            .is_ok()
    });
    if sent {
        w.inflight.push_back(id);
    }
    sent
}

struct Journal {
    path: PathBuf,
    file: std::fs::File,
    pending: Vec<TrajectoryRecord>,
    fault: Fault,
    appends: u64,
    flushes: u64,
}

impl Journal {
    fn open(path: PathBuf, fault: Fault) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| io(path.display(), e))?;
        Ok(Journal {
            path,
            file,
            pending: Vec::new(),
            fault,
            appends: 0,
            flushes: 0,
        })
    }
    fn append(&mut self, bytes: &[u8], rec: TrajectoryRecord) -> Result<()> {
        self.appends += 1;
        if self.fault.hits(FaultPoint::EnospcJournal, self.appends) {
            // what a full disk does to an append: part of the frame lands, then ENOSPC
            let _ = self.file.write_all(&bytes[..bytes.len() / 2]);
            return Err(enospc(&self.path));
        }
        self.file
            .write_all(bytes)
            .map_err(|e| io(self.path.display(), e))?;
        self.pending.push(rec);
        Ok(())
    }
    fn flush_shard(
        &mut self,
        dir: &Path,
        meta: &LibraryMeta,
        next: &mut u64,
        cost: &CostFill<'_>,
        optimizer: Option<&Optimizer>,
    ) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        if let Some(o) = optimizer {
            // the journal holds the plans: a kill before the shard is written redoes this
            use rayon::prelude::*;
            self.pending
                .par_iter_mut()
                .filter(|r| r.is_ok() && r.optimization.is_none())
                .for_each(|r| r.optimization = o.optimize(r));
        }
        for r in self
            .pending
            .iter_mut()
            .filter(|r| r.is_ok() && r.cost.is_none())
        {
            r.cost = cost(r);
        }
        self.pending.sort_by_key(|r| r.id);
        let path = memmo_datasets::shard_path(dir, *next);
        *next += 1;
        self.flushes += 1;
        if self.fault.hits(FaultPoint::EnospcShard, self.flushes) {
            // a full disk mid-shard: the writer's temporary stays, cut short
            let mut tmp = path.clone().into_os_string();
            tmp.push(".tmp");
            let _ = std::fs::write(PathBuf::from(tmp), b"PAR1\0\0");
            return Err(enospc(&path));
        }
        let mut w = LibraryWriter::create(&path, meta)?;
        w.write(&self.pending)?;
        w.finish()?;
        // the shard is in place, the journal still holds its rows: a kill here loses
        // nothing and duplicates nothing (resume skips journal rows found in shards)
        self.fault.abort_at(FaultPoint::ShardRenamed, self.flushes);
        self.file
            .set_len(0)
            .map_err(|e| io(self.path.display(), e))?;
        self.pending.clear();
        Ok(())
    }
}

fn next_shard_index(dir: &Path) -> Result<u64> {
    let files = own_shard_files(dir)?;
    let mut next = 0;
    for f in files {
        if let Some(k) = f
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("shard-"))
            .and_then(|n| n.split('.').next())
            .and_then(|n| n.parse::<u64>().ok())
        {
            next = next.max(k + 1);
        }
    }
    Ok(next)
}

/// Files the builder owns in a run folder; nothing else there is read, deleted or renamed.
const MARKER: &str = ".memmo-library-builder";
const LOCK: &str = "builder.lock";
const RUN: &str = "run.json";
const JOURNAL: &str = "journal.bin";

/// Whether `path` is a shard of the builder: `shard-NNNNNN.parquet` or the writer's
/// `shard-NNNNNN.parquet.tmp`.
fn is_own_shard(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    let Some(rest) = name.strip_prefix("shard-") else {
        return false;
    };
    let digits = rest
        .strip_suffix(".parquet")
        .or_else(|| rest.strip_suffix(".parquet.tmp"));
    digits.is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

/// The builder's shard files in `dir`, sorted (other Parquet files are left alone).
fn own_shard_files(dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(memmo_datasets::list_shard_files(dir)?
        .into_iter()
        .filter(|p| is_own_shard(p))
        .collect())
}

/// Fault injection for the crash tests, from `MEMMO_BUILDER_FAULT` (read by [`build`] only;
/// unset, nothing is injected): `POINT[:K]` fires the K-th time (default 1) the build passes
/// POINT:
/// - `shard-renamed`: abort after a shard was renamed into place, before the journal is
///   truncated;
/// - `merge-written`: abort after the merged library is written, before it is checked and
///   renamed over the output;
/// - `merge-corrupt`: the merged library loses its last row before it is checked (a merge
///   gone wrong: the check must refuse it and leave the output as it was);
/// - `output-renamed`: abort after the output is replaced, before the run folder is removed;
/// - `run-locked`: abort once the run folder is locked and a leftover `<out>.merging` removed,
///   before anything is planned or merged;
/// - `enospc-journal`: a journal append writes half its frame and fails with ENOSPC;
/// - `enospc-shard`: a shard leaves a partial temporary and fails with ENOSPC.
///
/// ENOSPC is simulated at the write site because a small filesystem needs a mount, which a
/// test may not be allowed to do; the files are left as a full disk leaves them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum FaultPoint {
    ShardRenamed,
    MergeWritten,
    MergeCorrupt,
    OutputRenamed,
    RunLocked,
    EnospcJournal,
    EnospcShard,
}

/// The variable holding the fault to inject (see [`FaultPoint`]).
pub const FAULT_ENV: &str = "MEMMO_BUILDER_FAULT";

#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Fault(Option<(FaultPoint, u64)>);

impl Fault {
    pub(crate) fn from_env() -> Result<Self> {
        match std::env::var(FAULT_ENV) {
            Ok(v) if !v.is_empty() => Self::parse(&v),
            _ => Ok(Fault(None)),
        }
    }

    fn parse(v: &str) -> Result<Self> {
        let bad = || BuildError::InvalidArgument(format!("{FAULT_ENV}: unknown fault '{v}'"));
        if v.split(',').all(|f| f.starts_with("grid-")) {
            return Ok(Fault(None)); // the grid's faults (see `grid`)
        }
        let (name, k) = match v.split_once(':') {
            Some((a, b)) => (
                a,
                b.parse::<u64>().ok().filter(|k| *k >= 1).ok_or_else(bad)?,
            ),
            None => (v, 1),
        };
        let point = match name {
            "shard-renamed" => FaultPoint::ShardRenamed,
            "merge-written" => FaultPoint::MergeWritten,
            "merge-corrupt" => FaultPoint::MergeCorrupt,
            "output-renamed" => FaultPoint::OutputRenamed,
            "run-locked" => FaultPoint::RunLocked,
            "enospc-journal" => FaultPoint::EnospcJournal,
            "enospc-shard" => FaultPoint::EnospcShard,
            _ => return Err(bad()),
        };
        Ok(Fault(Some((point, k))))
    }

    /// Whether the fault fires at `point`, passed for the `count`-th time.
    pub(crate) fn hits(&self, point: FaultPoint, count: u64) -> bool {
        self.0 == Some((point, count))
    }

    /// Dies at `point` (passed for the `count`-th time) as a kill would: no unwinding, no
    /// destructors, nothing flushed.
    pub(crate) fn abort_at(&self, point: FaultPoint, count: u64) {
        if self.hits(point, count) {
            eprintln!("{FAULT_ENV}: aborting at {point:?}");
            std::process::abort();
        }
    }
}

fn enospc(path: &Path) -> BuildError {
    io(
        path.display(),
        std::io::Error::from_raw_os_error(libc::ENOSPC),
    )
}

/// An exclusive `flock` on `<run folder>/builder.lock`, released by the kernel when the
/// builder exits however it exits (so a killed builder leaves no stale lock).
pub(crate) struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    fn acquire(dir: &Path) -> Result<RunLock> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::MetadataExt;
        let path = dir.join(LOCK);
        // a holder that finishes deletes the file: a lock taken on the deleted file would
        // protect nothing, so it is taken again on the new one
        for _ in 0..16 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| io(path.display(), e))?;
            // SAFETY: flock on a descriptor owned by `file`, which outlives the call.
            let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
            if rc != 0 {
                let e = std::io::Error::last_os_error();
                if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                    return Err(io(path.display(), e));
                }
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let pid = holder.trim();
                let who = if pid.is_empty() {
                    "pid unknown".to_string()
                } else {
                    format!("pid {pid}")
                };
                return Err(BuildError::Locked(format!(
                    "{} is in use by another builder ({who}); let it finish or stop it",
                    dir.display()
                )));
            }
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
                _ => false,
            };
            if !same {
                continue;
            }
            file.set_len(0)
                .and_then(|_| file.write_all(format!("{}\n", std::process::id()).as_bytes()))
                .map_err(|e| io(path.display(), e))?;
            return Ok(RunLock { _file: file });
        }
        Err(BuildError::Locked(format!(
            "{}: the run lock keeps being replaced by another builder",
            dir.display()
        )))
    }
}

/// `p` made absolute with its existing part resolved (symlinks, `..`), so that two spellings
/// of one folder compare equal.
fn resolved(p: &Path) -> PathBuf {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut tail: Vec<std::ffi::OsString> = Vec::new();
    let mut head = abs.as_path();
    loop {
        if let Ok(c) = head.canonicalize() {
            let mut out = c;
            for t in tail.iter().rev() {
                out.push(t);
            }
            return out;
        }
        match (head.parent(), head.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_os_string());
                head = parent;
            }
            _ => return abs,
        }
    }
}

/// Refuses a shard folder the builder cannot own: one holding the output (it is removed
/// after the merge), or a non-empty folder that is not a run folder of the builder (its
/// Parquet files would be taken for damaged shards).
fn check_shard_dir(dir: &Path, out: &Path) -> Result<()> {
    if resolved(out).starts_with(resolved(dir)) {
        return Err(BuildError::InvalidArgument(format!(
            "the shard folder {} holds the output {}; it is removed after the merge, choose a folder of its own",
            dir.display(),
            out.display()
        )));
    }
    if !dir.exists() {
        return Ok(());
    }
    if !dir.is_dir() {
        return Err(BuildError::InvalidArgument(format!(
            "the shard folder {} is not a folder",
            dir.display()
        )));
    }
    // run.json without the marker: a run folder of an earlier version, checked later; the
    // lock alone: a builder that has just taken a new folder (the lock then says who)
    if [MARKER, RUN, LOCK].iter().any(|f| dir.join(f).is_file()) {
        return Ok(());
    }
    let mut entries = std::fs::read_dir(dir).map_err(|e| io(dir.display(), e))?;
    if entries.next().is_none() {
        return Ok(());
    }
    Err(BuildError::InvalidArgument(format!(
        "the shard folder {} is not empty and is not a run folder of the library builder; choose a new or empty folder",
        dir.display()
    )))
}

/// Takes a run folder for a builder that keeps no journal (the walking library, whose shards
/// are its whole state): refuses a folder it cannot own, creates it, locks it and marks it. The
/// lock lasts as long as the returned value.
pub(crate) fn take_run_folder(dir: &Path, out: &Path, fault: &Fault) -> Result<RunLock> {
    check_shard_dir(dir, out)?;
    std::fs::create_dir_all(dir).map_err(|e| io(dir.display(), e))?;
    let lock = RunLock::acquire(dir)?;
    remove_stale_merge(out)?;
    fault.abort_at(FaultPoint::RunLocked, 1);
    let marker = dir.join(MARKER);
    if !marker.is_file() {
        std::fs::write(
            &marker,
            "run folder of memmo-library-builder: shards of an unfinished build\n",
        )
        .map_err(|e| io(marker.display(), e))?;
    }
    Ok(lock)
}

/// Removes the builder's files from its run folder, then the folder if nothing else is in
/// it (best effort: a leftover folder costs nothing, the output is complete).
pub(crate) fn remove_own_files(dir: &Path) {
    for p in own_shard_files(dir).unwrap_or_default() {
        let _ = std::fs::remove_file(p);
    }
    for name in [JOURNAL, RUN, MARKER, LOCK] {
        let _ = std::fs::remove_file(dir.join(name));
    }
    let _ = std::fs::remove_dir(dir);
}

/// Where the merged library is written and checked before it replaces the output: next to
/// the output, so that the rename stays on one filesystem.
fn merge_path(out: &Path) -> PathBuf {
    let mut name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".merging");
    out.with_file_name(name)
}

/// Whether a library holds exactly the tasks `0..n`, once each.
fn has_all_tasks(lib: &memmo_datasets::Library, n: usize) -> bool {
    lib.records.len() == n
        && lib
            .records
            .iter()
            .enumerate()
            .all(|(i, r)| r.id == i as u64)
}

/// Removes a `<out>.merging` left by a builder killed during its merge (the builder's own
/// file: written only by a builder holding the run folder's lock, which the caller holds).
pub(crate) fn remove_stale_merge(out: &Path) -> Result<()> {
    let tmp = merge_path(out);
    match std::fs::symlink_metadata(&tmp) {
        Ok(m) if m.is_file() || m.file_type().is_symlink() => {
            std::fs::remove_file(&tmp).map_err(|e| io(tmp.display(), e))
        }
        Ok(_) => Err(BuildError::InvalidArgument(format!(
            "{} is in the way of the merge and is not a file; remove it",
            tmp.display()
        ))),
        Err(_) => Ok(()),
    }
}

/// The output, if it is already the complete library of this run; an error if it is the
/// complete library of another run (never overwritten).
fn complete_output(
    out: &Path,
    spec: &RunSpec,
    expect: &Expectation,
    plan: Plan,
) -> Result<Option<memmo_datasets::Library>> {
    if !out.is_file() {
        return Ok(None);
    }
    let Ok(lib) = memmo_datasets::Library::open(out, Some(expect)) else {
        return Ok(None);
    };
    let mut sched = Schedule::new(plan);
    for r in &lib.records {
        sched.mark(r.id, r.is_ok());
    }
    // libraries written before the run was recorded: model, seed and size only
    let same_run = lib.meta.extra_json("run").map_or(
        lib.meta.seed == spec.seed && lib.meta.model_hash == spec.model_hash,
        |r| r == run_identity(spec),
    );
    // complete: tasks 0..rows once each, rows the run's decision (its N-th success or
    // every attempt)
    let complete =
        has_all_tasks(&lib, lib.records.len()) && sched.finished() == Some(lib.records.len());
    if complete && !same_run {
        return Err(BuildError::RunMismatch(format!(
            "{} is a complete library of another run (model, pole, targets, seed, start, planner options, --collision-threshold or --optimize differ); delete it or choose another --out",
            out.display()
        )));
    }
    Ok(complete.then_some(lib))
}

/// Merges `shards` into `<out>.merging`, keeps the tasks `0..rows` (a run can hold a few
/// attempts past its last row, planned in parallel), checks the file (readable with the
/// library's schema and metadata, tasks `0..rows` once each) and only then renames it over the
/// output. A failed check removes the merged file and leaves the output as it was, in a
/// one-line error. Both builders (reaching and walking) merge through here.
pub(crate) fn merge_checked(
    shards: &[PathBuf],
    out: &Path,
    meta: &LibraryMeta,
    expect: &Expectation,
    rows: usize,
    fault: &Fault,
) -> Result<memmo_datasets::Library> {
    let tmp = merge_path(out);
    let refused = |why: String| {
        let _ = std::fs::remove_file(&tmp);
        let why: String = why
            .chars()
            .map(|c| if c.is_control() { ' ' } else { c })
            .collect();
        BuildError::MergeCheck(format!(
            "the merged library {} failed its check ({}); {} is left as it was",
            tmp.display(),
            why.trim(),
            out.display()
        ))
    };
    memmo_datasets::merge_shards(shards, &tmp, Some(meta))?;
    let mut lib =
        memmo_datasets::Library::open(&tmp, Some(expect)).map_err(|e| refused(e.to_string()))?;
    if lib.records.iter().any(|r| r.id >= rows as u64) {
        lib.records.retain(|r| r.id < rows as u64);
        lib.write(&tmp)?;
    }
    if fault.hits(FaultPoint::MergeCorrupt, 1) {
        lib.records.pop();
        lib.write(&tmp)?;
    }
    fault.abort_at(FaultPoint::MergeWritten, 1);
    let lib = match memmo_datasets::Library::open(&tmp, Some(expect)) {
        Ok(lib) if has_all_tasks(&lib, rows) => lib,
        Ok(lib) => {
            return Err(refused(format!(
                "{} rows, expected tasks 0..{rows} once each",
                lib.records.len()
            )))
        }
        Err(e) => return Err(refused(e.to_string())),
    };
    std::fs::rename(&tmp, out).map_err(|e| io(out.display(), e))?;
    fault.abort_at(FaultPoint::OutputRenamed, 1);
    Ok(lib)
}

/// A record as it goes into the journal: checked against the library (dimensions, finite
/// values, its task's target); an invalid one becomes a failed row naming the reason, so a
/// bad record is never journalled to fail every later resume.
fn checked_record(
    rec: TrajectoryRecord,
    meta: &LibraryMeta,
    task: &Task,
    x0: &[f64],
) -> (TrajectoryRecord, bool) {
    let theta = task.key();
    let same_theta = rec.theta.len() == theta.len()
        && rec
            .theta
            .iter()
            .zip(&theta)
            .all(|(a, b)| a.to_bits() == b.to_bits());
    let why = if !same_theta {
        Some(format!("theta {:?} is not the task's {theta:?}", rec.theta))
    } else {
        rec.validate(meta).err().map(|e| e.to_string())
    };
    match why {
        None => (rec, true),
        Some(why) => {
            // one line, bounded: the status is a library column
            let mut why: String = why
                .chars()
                .map(|c| if c.is_control() { ' ' } else { c })
                .take(200)
                .collect();
            why = why.trim().to_string();
            let failed = TrajectoryRecord::failed(
                rec.id,
                theta,
                x0.to_vec(),
                format!("error:invalid_record:{why}"),
            );
            (failed, false)
        }
    }
}

/// Builds (or resumes) a library: the options are checked and the problem prepared before any
/// file is touched; then the run folder is locked, what an earlier run left is taken up, the
/// workers plan the remaining tasks, and the shards are merged into the output.
pub fn build(opts: BuildOptions) -> Result<BuildSummary> {
    let t_start = Instant::now();
    let (preset, plan) = check_options(&opts)?;
    let run = prepare(&opts, preset, plan)?;
    let optimizer = match run.spec.optimize {
        Some(max_iter) => Some(
            Optimizer::new(
                &run.meta,
                &run.x0,
                std::sync::Arc::new(run.model.clone()),
                run.problem.clone(),
                max_iter,
            )
            .map_err(|e| BuildError::InvalidArgument(format!("--optimize: {e}")))?,
        ),
        None => None,
    };
    // The cost column: the caller's hook, else the library's own OCP (memory crate), filled
    // when records are sharded (also for records recovered from the journal on resume).
    let evaluator = memmo_memory::CostEvaluator::new(
        run.meta.clone(),
        Some(std::sync::Arc::new(run.model.clone())),
    );
    let own_cost = |r: &TrajectoryRecord| evaluator.cost(r).ok().flatten();
    let fill: &CostFill<'_> = match &opts.cost_hook {
        Some(h) => h.as_ref(),
        None => &own_cost,
    };
    let dir = opts
        .shard_dir
        .clone()
        .unwrap_or_else(|| default_shard_dir(&opts.out));
    let out_str = opts.out.display().to_string();
    let fault = Fault::from_env()?;
    check_shard_dir(&dir, &opts.out)?;

    // an output that is already complete: nothing to do
    if !dir.exists() {
        if let Some(lib) = complete_output(&opts.out, &run.spec, &run.expect, plan)? {
            return done_summary(&opts, &out_str, &lib, plan, t_start);
        }
    }

    // the run folder: create and lock it, then check it belongs to this run
    std::fs::create_dir_all(&dir).map_err(|e| io(dir.display(), e))?;
    let _lock = RunLock::acquire(&dir)?;
    remove_stale_merge(&opts.out)?;
    fault.abort_at(FaultPoint::RunLocked, 1);
    if !dir.join(RUN).is_file() {
        // a builder that held the folder may have completed the output meanwhile
        if let Some(lib) = complete_output(&opts.out, &run.spec, &run.expect, plan)? {
            remove_own_files(&dir);
            return done_summary(&opts, &out_str, &lib, plan, t_start);
        }
    }
    claim_run_dir(&dir, &run.spec)?;
    let (mut sched, journal, next_shard) = resume(&dir, &run, fault, fill, optimizer.as_ref())?;
    let found: BTreeSet<u64> = sched.done.keys().copied().collect();

    let bar = progress_bar(opts.progress, plan);
    let show = |s: &Schedule| {
        let (ok, all) = s.counts();
        bar.set_position(if plan.wanted.is_some() { ok } else { all } as u64);
        bar.set_message(format!("ok {ok} in {all} attempts"));
    };
    show(&sched);
    // planned tasks of this invocation (rejected targets are not planned)
    let mut results: Vec<TaskResult> = Vec::new();
    let mut sink = Sink {
        journal,
        dir: &dir,
        meta: &run.meta,
        next_shard,
        fill,
        optimizer: optimizer.as_ref(),
        shard_rows: opts.shard_rows.max(1),
    };
    if sched.finished().is_none() {
        let (tx, rx) = mpsc::channel();
        let mut d = Dispatch {
            opts: &opts,
            cfg: worker_config(&opts, &run),
            run: &run,
            sched: &mut sched,
            sink: &mut sink,
            results: &mut results,
            workers: Vec::new(),
            tx,
            stalls: 0,
            show: &show,
            bar: &bar,
        };
        d.run(&rx)?;
        sink.flush()?;
    }
    bar.finish_and_clear();
    let finished = Finished {
        dir: &dir,
        out: &out_str,
        fault: &fault,
        sched: &sched,
        found: &found,
        t_start,
    };
    finish(&opts, &run, &finished, results)
}

/// Checks the options that need no file: the scenario, the worker count, the pole, the time
/// budget, N and the attempts (the [`Plan`]), the output path and the simplification.
fn check_options(opts: &BuildOptions) -> Result<(Preset, Plan)> {
    let preset = preset_of(&opts.model)?;
    let bad = |m: String| Err(BuildError::InvalidArgument(m));
    if opts.scenario != "avoid" {
        return bad(format!(
            "unknown scenario '{}' (only 'avoid')",
            opts.scenario
        ));
    }
    if opts.workers == 0 {
        return bad("--workers must be >= 1".into());
    }
    if opts.optimize && !(1..=memmo_memory::MAX_REFINE_ITERS).contains(&opts.optimize_max_iter) {
        return bad(format!(
            "--optimize-max-iter must be in 1..={}, got {}",
            memmo_memory::MAX_REFINE_ITERS,
            opts.optimize_max_iter
        ));
    }
    if !opts.pole.iter().all(|v| v.is_finite()) {
        return bad("pole position must be finite".into());
    }
    if let Some(r) = &opts.pole_range {
        r.check()
            .map_err(|e| BuildError::InvalidArgument(format!("--pole-range: {e}")))?;
    }
    if let Some(t) = opts.time_limit {
        if !(t > 0.0 && t.is_finite()) {
            return bad(format!("time limit must be positive, got {t}"));
        }
    }
    if !["rope", "partial", "full", "none"].contains(&opts.simplify.as_str()) {
        return bad(format!(
            "simplify must be rope, partial, full or none, got '{}'",
            opts.simplify
        ));
    }
    let n = opts.targets.count(opts.n);
    if n == 0 {
        return bad("no tasks (--n must be >= 1)".into());
    }
    let plan = match opts.targets {
        // a grid plans each of its targets once
        Targets::Grid { .. } => Plan {
            wanted: None,
            max_attempts: n,
        },
        Targets::Uniform { .. } => {
            let m = opts.max_attempts.unwrap_or(n.saturating_mul(3));
            if m < n {
                return bad(format!(
                    "--max-attempts {m} is below --n {n}: N trajectories take at least N attempts"
                ));
            }
            if m > MAX_ATTEMPTS {
                return bad(format!("--max-attempts {m} is above {MAX_ATTEMPTS}"));
            }
            Plan {
                wanted: Some(n),
                max_attempts: m,
            }
        }
    };
    if opts.out.file_name().is_none() || opts.out.is_dir() {
        return bad(format!("{}: not a file path", opts.out.display()));
    }
    Ok((preset, plan))
}

/// What a build works from once its options are checked.
struct Prepared {
    /// N and the attempts.
    plan: Plan,
    /// The tasks of every attempt, in id order.
    thetas: Vec<Task>,
    /// The robot.
    model: memmo_dynamics::Model,
    /// What makes two builds the same library.
    spec: RunSpec,
    /// Every record's initial state: the (normalised) start configuration, at rest.
    x0: Vec<f64>,
    /// The start configuration the workers plan from, when not half_sitting.
    start: Option<Vec<f64>>,
    /// Targets no plan can reach, rejected before planning.
    region: ReachRegion,
    /// The planning problem (its validity test checks the optimised trajectories).
    problem: std::sync::Arc<memmo_planner::Problem>,
    /// The library's metadata, and what its shards must match.
    meta: LibraryMeta,
    expect: Expectation,
}

/// Draws the tasks, loads the model and builds the planning problem once: it must build
/// (collision model, the start valid with this pole) before any worker starts, so that a bad
/// option is an error, not N failed tasks.
fn prepare(opts: &BuildOptions, preset: Preset, plan: Plan) -> Result<Prepared> {
    let thetas = crate::tasks::tasks(
        opts.targets.generate(plan.max_attempts, opts.seed)?,
        opts.pole_range.as_ref(),
        opts.seed,
    );
    let files = match &opts.robot_files {
        Some(f) => f.clone(),
        None => RobotFiles::find_talos()?,
    };
    let model = memmo_dynamics::load_preset(preset, Some(&files))?;
    let (nx, nu) = (
        model.nq + model.nv,
        if model.has_free_flyer() {
            model.nv - 6
        } else {
            model.nv
        },
    );
    let spec = RunSpec {
        model: opts.model.clone(),
        model_hash: format!("{:016x}", model.fingerprint()),
        scenario: opts.scenario.clone(),
        pole: opts.pole,
        pole_range: opts.pole_range,
        collision_threshold: opts.collision_threshold,
        n: opts.targets.count(opts.n),
        seed: opts.seed,
        targets: opts.targets.clone(),
        time_limit: opts.time_limit,
        simplify: opts.simplify.clone(),
        collision: opts.collision.to_string(),
        start: opts.start.clone(),
        trajectories: plan.wanted.is_some(),
        version: env!("CARGO_PKG_VERSION").into(),
        optimize: opts.optimize.then_some(opts.optimize_max_iter),
    };
    let mut po = memmo_planner::ProblemOptions::for_preset(preset);
    po.start = opts.start.clone();
    po.pole = Some(pole(opts));
    if let Some(t) = opts.time_limit {
        po.time_limit = t;
    }
    po.simplify = opts.simplify.clone();
    po.collision.geometry = opts.collision;
    let problem = memmo_planner::Problem::new(preset, Some(&files), po)?;
    let mut x0: Vec<f64> = problem.q_start.iter().copied().collect();
    x0.extend(std::iter::repeat_n(0.0, model.nv));
    let start = opts
        .start
        .as_ref()
        .map(|_| problem.q_start.as_slice().to_vec());
    let region = ReachRegion::new(&problem);
    let problem = std::sync::Arc::new(problem);
    let meta = library_meta(opts, &spec, nx, nu);
    let expect = Expectation::matching(&meta);
    Ok(Prepared {
        plan,
        thetas,
        model,
        spec,
        x0,
        start,
        region,
        problem,
        meta,
        expect,
    })
}

/// Takes up what an earlier run left in the run folder: the complete shards, then the journal
/// (its records are checked, sharded, and the journal emptied). Returns the schedule, the
/// journal and the next shard's index.
fn resume(
    dir: &Path,
    run: &Prepared,
    fault: Fault,
    fill: &CostFill<'_>,
    optimizer: Option<&Optimizer>,
) -> Result<(Schedule, Journal, u64)> {
    let scan = memmo_datasets::scan_shards(&own_shard_files(dir)?, Some(&run.expect), true)?;
    let mut sched = Schedule::new(run.plan);
    for p in scan.paths() {
        for r in memmo_datasets::Library::open(&p, Some(&run.expect))?.records {
            sched.mark(r.id, r.is_ok());
        }
    }
    let mut next_shard = next_shard_index(dir)?;
    let journal_path = dir.join(JOURNAL);
    let mut journal = Journal::open(journal_path.clone(), fault)?;
    if let Ok(bytes) = std::fs::read(&journal_path) {
        let (recs, _) = decode_all(&bytes);
        for r in recs {
            let id = r.record.id;
            if id < run.plan.max_attempts as u64 && !sched.done.contains_key(&id) {
                // journals of earlier versions hold unchecked records
                let (rec, _) =
                    checked_record(r.record, &run.meta, &run.thetas[id as usize], &run.x0);
                sched.mark(id, rec.is_ok());
                journal.pending.push(rec);
            }
        }
        // rewrite: shard what the journal held (also drops a torn last frame)
        journal.flush_shard(dir, &run.meta, &mut next_shard, fill, optimizer)?;
        journal
            .file
            .set_len(0)
            .map_err(|e| io(journal_path.display(), e))?;
    }
    Ok((sched, journal, next_shard))
}

/// The progress bar: successful trajectories against N (attempts for a grid).
fn progress_bar(shown: bool, plan: Plan) -> indicatif::ProgressBar {
    if !shown {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(plan.wanted.unwrap_or(plan.max_attempts) as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b
}

/// What every worker of the run is started with.
fn worker_config(opts: &BuildOptions, run: &Prepared) -> WorkerConfig {
    WorkerConfig {
        model: opts.model.clone(),
        scenario: opts.scenario.clone(),
        pole: [pole(opts).x, pole(opts).y],
        time_limit: opts.time_limit,
        simplify: opts.simplify.clone(),
        seed: opts.seed,
        max_task: run.plan.max_attempts as u64 - 1,
        start: run.start.clone(),
        collision: opts.collision.to_string(),
    }
}

/// The task loop of a build: worker processes, each with `inflight` tasks, their results
/// journalled and sharded, dead workers' tasks charged or requeued and the workers respawned.
struct Dispatch<'a, 's> {
    opts: &'a BuildOptions,
    cfg: WorkerConfig,
    run: &'a Prepared,
    sched: &'a mut Schedule,
    sink: &'a mut Sink<'s>,
    results: &'a mut Vec<TaskResult>,
    workers: Vec<WorkerProc>,
    tx: mpsc::Sender<Event>,
    /// Workers started since the last result: bounded, so that workers that cannot run (or
    /// die at once) end the build with an error instead of a respawn loop.
    stalls: usize,
    show: &'a dyn Fn(&Schedule),
    bar: &'a indicatif::ProgressBar,
}

impl Dispatch<'_, '_> {
    /// Starts the workers and hands out tasks until the library is decided.
    fn run(&mut self, rx: &mpsc::Receiver<Event>) -> Result<()> {
        let plan = self.run.plan;
        let left = plan.max_attempts - self.sched.done.len();
        let nw = self
            .opts
            .workers
            .min(plan.wanted.unwrap_or(left).min(left))
            .max(1);
        for w in 0..nw {
            let p = spawn_worker(self.opts, &self.cfg, w, self.tx.clone())?;
            self.workers.push(p);
        }
        self.feed_all(None)?;
        while self.sched.finished().is_none() {
            match rx.recv_timeout(std::time::Duration::from_millis(100)) {
                Ok(Event::Result(wid, r, bytes)) => self.on_result(wid, *r, &bytes)?,
                Ok(Event::Exit(wid, why)) => {
                    if self.on_exit(wid, &why)? {
                        break;
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if self.opts.interrupt.as_ref().is_some_and(|f| f()) {
                        return Err(self.abort(BuildError::Interrupted));
                    }
                    if self.workers.iter().all(|w| w.inflight.is_empty()) {
                        // nothing in flight (every task handed out was rejected): hand out more
                        self.feed_all(None)?;
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(BuildError::Worker("all workers are gone".into()))
                }
            }
        }
        // the library is decided: tasks still in flight lie past its last row
        stop_workers(&mut self.workers);
        Ok(())
    }

    /// `inflight` tasks to every live worker (or to worker `only`).
    fn feed_all(&mut self, only: Option<usize>) -> Result<()> {
        let workers = match only {
            Some(i) => std::slice::from_mut(&mut self.workers[i]),
            None => &mut self.workers[..],
        };
        let r = self.run;
        feed_all(
            workers,
            self.sched,
            &r.thetas,
            &r.region,
            &r.x0,
            self.sink,
            self.opts.inflight,
        )?;
        (self.show)(self.sched);
        Ok(())
    }

    /// Stops the workers and the bar, for an error that ends the build.
    fn abort(&mut self, e: BuildError) -> BuildError {
        stop_workers(&mut self.workers);
        self.bar.abandon();
        e
    }

    /// A worker's result: checked, journalled, scheduled; the worker gets its next task, or
    /// EOF when there is none.
    fn on_result(&mut self, wid: usize, r: TaskResult, bytes: &[u8]) -> Result<()> {
        self.stalls = 0;
        let w = &mut self.workers[wid];
        let Some(pos) = w.inflight.iter().position(|&i| i == r.record.id) else {
            return Err(BuildError::Worker(format!(
                "worker {wid} answered task {} it was not given",
                r.record.id
            )));
        };
        w.inflight.remove(pos);
        let id = r.record.id as usize;
        let TaskResult {
            record,
            t_task,
            rng_exact,
            base_residual,
        } = r;
        let (record, valid) =
            checked_record(record, &self.run.meta, &self.run.thetas[id], &self.run.x0);
        let r = TaskResult {
            record,
            t_task,
            rng_exact,
            base_residual,
        };
        if valid {
            self.sink.record(bytes, r.record.clone())?;
        } else {
            self.sink
                .record(&crate::codec::encode(&r), r.record.clone())?;
        }
        self.sched.mark(id as u64, r.record.is_ok());
        self.results.push(r);
        let run = self.run;
        let w = &mut self.workers[wid];
        if !feed(w, self.sched, &run.thetas, &run.region, &run.x0, self.sink)?
            && w.inflight.is_empty()
        {
            w.stdin = None; // EOF: the worker exits
        }
        (self.show)(self.sched);
        Ok(())
    }

    /// A worker exited: its first task in flight is charged with the death (the others are
    /// requeued), and a new worker takes over while tasks remain. True when the library is
    /// decided.
    fn on_exit(&mut self, wid: usize, why: &str) -> Result<bool> {
        let status = {
            let w = &mut self.workers[wid];
            w.alive = false;
            w.child.wait().ok()
        };
        if status.and_then(|s| s.code()) == Some(crate::ray::FATAL_EXIT) {
            // it cannot work at all (a Ray bridge without its cluster): no task is to blame
            // and a respawn would fail the same way
            return Err(self.abort(BuildError::Worker(format!(
                "worker {wid} cannot run tasks (its message is above); what is done is kept, run the same command again to resume"
            ))));
        }
        if !self.workers[wid].inflight.is_empty() {
            if status.is_some_and(interrupted) {
                // Ctrl-C / kill: stop here, the journal keeps what is done
                return Err(self.abort(BuildError::Interrupted));
            }
            // a worker died with tasks in flight: the first one is the culprit
            let lost: Vec<u64> = self.workers[wid].inflight.drain(..).collect();
            let culprit = lost[0];
            let rec = TrajectoryRecord::failed(
                culprit,
                self.run.thetas[culprit as usize].key(),
                self.run.x0.clone(),
                format!("error:worker_died:{why}"),
            );
            let tr = TaskResult {
                record: rec.clone(),
                t_task: 0.0,
                rng_exact: false,
                base_residual: 0.0,
            };
            self.sink.record(&crate::codec::encode(&tr), rec)?;
            self.sched.mark(culprit, false);
            self.results.push(tr);
            for id in lost.into_iter().skip(1) {
                self.sched.requeued.insert(id);
            }
            (self.show)(self.sched);
        }
        if self.sched.finished().is_some() {
            return Ok(true);
        }
        // tasks nobody holds (requeued, or not sent because the pipe broke) need a worker:
        // without one the build would wait forever
        let none_alive = self.workers.iter().all(|w| !w.alive);
        if self.sched.has_next() || none_alive {
            self.stalls += 1;
            let max_stalls = 3 * self.opts.workers + 10;
            if self.stalls > max_stalls {
                let (ok, all) = self.sched.counts();
                let stalls = self.stalls;
                return Err(self.abort(BuildError::Worker(format!(
                    "workers keep exiting without results ({why}; {stalls} restarts); {ok} trajectories in {all} attempts so far, run the same command again to resume"
                ))));
            }
            self.workers[wid] = spawn_worker(self.opts, &self.cfg, wid, self.tx.clone())?;
            self.feed_all(Some(wid))?;
            let w = &mut self.workers[wid];
            if w.inflight.is_empty() {
                w.stdin = None;
            }
        }
        Ok(false)
    }
}

/// Where a run ended: its folder, output and fault injection, the schedule, the tasks found
/// done at the start, and when it started.
struct Finished<'a> {
    dir: &'a Path,
    out: &'a str,
    fault: &'a Fault,
    sched: &'a Schedule,
    found: &'a BTreeSet<u64>,
    t_start: Instant,
}

/// Merges the shards into the output (checked before it replaces anything), removes the run
/// folder unless the run is exhausted or asked to keep it, and summarises.
fn finish(
    opts: &BuildOptions,
    run: &Prepared,
    f: &Finished<'_>,
    mut results: Vec<TaskResult>,
) -> Result<BuildSummary> {
    let plan = run.plan;
    let rows = f.sched.finished().unwrap_or(plan.max_attempts);
    let shards = memmo_datasets::scan_shards(&own_shard_files(f.dir)?, Some(&run.expect), true)?;
    let final_meta = library_meta_done(&run.meta, plan, &run.thetas, &run.region, f.sched, rows);
    let lib = merge_checked(
        &shards.paths(),
        &opts.out,
        &final_meta,
        &run.expect,
        rows,
        f.fault,
    )?;
    let exhausted = plan.wanted.is_some_and(|w| lib.n_ok() < w);
    // an exhausted run keeps its folder: the same command with a larger --max-attempts
    // resumes from it
    if !opts.keep_shards && !exhausted {
        remove_own_files(f.dir);
    }
    let resumed = f.found.range(..rows as u64).count();
    results.retain(|r| (r.record.id as usize) < rows);
    let mut s = summarise(
        f.out,
        lib.records.iter(),
        rows - resumed,
        plan,
        &results,
        opts.workers,
    );
    s.resumed = resumed;
    s.wall_s = f.t_start.elapsed().as_secs_f64();
    s.trajectories_per_s = if s.wall_s > 0.0 {
        results.iter().filter(|r| r.record.is_ok()).count() as f64 / s.wall_s
    } else {
        0.0
    };
    if opts.print_summary {
        print!("{}", s.text());
    }
    s.check_complete()?;
    Ok(s)
}

/// What a run asks for: `wanted` successful trajectories (uniform targets; `None` for a grid,
/// whose every target is planned once) within `max_attempts` tasks.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Plan {
    wanted: Option<usize>,
    max_attempts: usize,
}

/// Which tasks are done and which to hand out next: tasks go out in id order; once `wanted`
/// successes are known, only the tasks below the last of them are still needed, and the
/// library ends there (the tasks `0..rows`), whatever the order results came back in: the same
/// rows for any worker count, timing or resume.
struct Schedule {
    plan: Plan,
    /// Done tasks: id -> success (written through [`Schedule::mark`]).
    done: BTreeMap<u64, bool>,
    /// The successful ones.
    oks: BTreeSet<u64>,
    /// The id of the `wanted`-th success among the done tasks (no task past it is needed).
    horizon: Option<u64>,
    /// Every task below is done; `prefix_ok` of them succeeded.
    prefix: u64,
    prefix_ok: usize,
    /// The library's rows, once decided.
    rows: Option<usize>,
    /// Tasks handed back (their worker died): handed out again first.
    requeued: BTreeSet<u64>,
    /// Every task below is done, in flight or requeued.
    cursor: u64,
}

impl Schedule {
    fn new(plan: Plan) -> Self {
        Schedule {
            plan,
            done: BTreeMap::new(),
            oks: BTreeSet::new(),
            horizon: None,
            prefix: 0,
            prefix_ok: 0,
            rows: None,
            requeued: BTreeSet::new(),
            cursor: 0,
        }
    }

    /// Records task `id` as done (a task already done keeps its first outcome).
    fn mark(&mut self, id: u64, ok: bool) {
        if self.done.contains_key(&id) {
            return;
        }
        self.done.insert(id, ok);
        if ok {
            self.oks.insert(id);
            if let Some(wanted) = self.plan.wanted {
                // one more success below the horizon moves it down to its predecessor
                self.horizon = match self.horizon {
                    None if self.oks.len() == wanted => self.oks.last().copied(),
                    Some(h) if id < h => self.oks.range(..h).next_back().copied(),
                    h => h,
                };
            }
        }
        let m = self.plan.max_attempts as u64;
        while self.rows.is_none() && self.prefix < m {
            let Some(&ok) = self.done.get(&self.prefix) else {
                break;
            };
            self.prefix += 1;
            if ok {
                self.prefix_ok += 1;
                if Some(self.prefix_ok) == self.plan.wanted {
                    self.rows = Some(self.prefix as usize);
                }
            }
        }
        if self.rows.is_none() && self.prefix == m {
            self.rows = Some(self.plan.max_attempts);
        }
    }

    /// The library's number of rows once it is decided: the tasks up to the `wanted`-th
    /// success, all done; or every attempt done.
    fn finished(&self) -> Option<usize> {
        self.rows
    }

    fn needed(&self, id: u64) -> bool {
        id < self.plan.max_attempts as u64 && self.horizon.is_none_or(|h| id < h)
    }

    /// Whether a task is waiting to be handed out.
    fn has_next(&self) -> bool {
        let mut c = self.cursor;
        while self.done.contains_key(&c) {
            c += 1;
        }
        self.requeued.first().is_some_and(|&id| self.needed(id)) || self.needed(c)
    }

    /// The next task to hand out.
    fn next(&mut self) -> Option<u64> {
        if let Some(&id) = self.requeued.first() {
            if self.needed(id) {
                self.requeued.pop_first();
                return Some(id);
            }
            self.requeued.clear(); // the smallest is past the horizon: all are
        }
        while self.done.contains_key(&self.cursor) {
            self.cursor += 1;
        }
        let id = self.cursor;
        self.needed(id).then(|| {
            self.cursor += 1;
            id
        })
    }

    /// (successes, attempts) done so far, within the library's rows once decided.
    fn counts(&self) -> (usize, usize) {
        match self.rows {
            Some(r) => (self.prefix_ok, r),
            None => (self.oks.len(), self.done.len()),
        }
    }
}

/// Where results go: the journal, and a shard every `shard_rows` records.
struct Sink<'a> {
    journal: Journal,
    dir: &'a Path,
    meta: &'a LibraryMeta,
    next_shard: u64,
    fill: &'a CostFill<'a>,
    optimizer: Option<&'a Optimizer>,
    shard_rows: usize,
}

impl Sink<'_> {
    /// Journals a record (its frame `bytes`), flushing a shard when one is full.
    fn record(&mut self, bytes: &[u8], rec: TrajectoryRecord) -> Result<()> {
        self.journal.append(bytes, rec)?;
        if self.journal.pending.len() >= self.shard_rows {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.journal.flush_shard(
            self.dir,
            self.meta,
            &mut self.next_shard,
            self.fill,
            self.optimizer,
        )
    }
}

/// Hands the next task to a worker; false when there is none (or the pipe broke, the task
/// then goes back to the queue). Targets that cannot be reached ([`ReachRegion`]) are not
/// sent: they are done at once, journalled as rejected.
fn feed(
    w: &mut WorkerProc,
    sched: &mut Schedule,
    thetas: &[Task],
    region: &ReachRegion,
    x0: &[f64],
    sink: &mut Sink<'_>,
) -> Result<bool> {
    loop {
        let Some(id) = sched.next() else {
            return Ok(false);
        };
        let task = &thetas[id as usize];
        if let Some(why) = region.reject(task) {
            sched.mark(id, false);
            let r = TaskResult {
                record: TrajectoryRecord::failed(
                    id,
                    task.key(),
                    x0.to_vec(),
                    format!("rejected:{why}"),
                ),
                t_task: 0.0,
                rng_exact: false,
                base_residual: 0.0,
            };
            sink.record(&crate::codec::encode(&r), r.record)?;
            continue;
        }
        if send_task(w, id, task) {
            return Ok(true);
        }
        sched.requeued.insert(id);
        return Ok(false);
    }
}

/// `inflight` tasks for every live worker (two hide a process's round trip).
fn feed_all(
    workers: &mut [WorkerProc],
    sched: &mut Schedule,
    thetas: &[Task],
    region: &ReachRegion,
    x0: &[f64],
    sink: &mut Sink<'_>,
    inflight: usize,
) -> Result<()> {
    for _ in 0..inflight.max(1) {
        for w in workers.iter_mut().filter(|w| w.alive) {
            feed(w, sched, thetas, region, x0, sink)?;
        }
    }
    Ok(())
}

fn stop_workers(workers: &mut [WorkerProc]) {
    for w in workers.iter_mut() {
        w.stdin = None;
        let _ = w.child.kill();
        let _ = w.child.wait();
    }
}

/// Checks the run folder's `run.json` against this run (or writes it) and marks the folder
/// as the builder's.
fn claim_run_dir(dir: &Path, spec: &RunSpec) -> Result<()> {
    let spec_path = dir.join(RUN);
    if spec_path.is_file() {
        let text = std::fs::read_to_string(&spec_path).map_err(|e| io(spec_path.display(), e))?;
        let old: RunSpec = serde_json::from_str(&text).map_err(|e| {
            BuildError::RunMismatch(format!(
                "{}: unreadable run description ({e}); delete the folder to start over",
                spec_path.display()
            ))
        })?;
        if &old != spec {
            return Err(BuildError::RunMismatch(format!(
                "{} holds a different run ({} seed {} n {}); delete it or choose another --out",
                dir.display(),
                old.model,
                old.seed,
                old.n
            )));
        }
    }
    let marker = dir.join(MARKER);
    if !marker.is_file() {
        std::fs::write(
            &marker,
            "run folder of memmo-library-builder: shards and journal of an unfinished build\n",
        )
        .map_err(|e| io(marker.display(), e))?;
    }
    if !spec_path.is_file() {
        let text = serde_json::to_string_pretty(spec).map_err(|e| BuildError::Io(e.to_string()))?;
        std::fs::write(&spec_path, text).map_err(|e| io(spec_path.display(), e))?;
    }
    Ok(())
}

/// The summary of a run whose output was already complete.
fn done_summary(
    opts: &BuildOptions,
    out: &str,
    lib: &memmo_datasets::Library,
    plan: Plan,
    t_start: Instant,
) -> Result<BuildSummary> {
    let mut s = summarise(out, lib.records.iter(), 0, plan, &[], opts.workers);
    s.resumed = s.attempts;
    s.wall_s = t_start.elapsed().as_secs_f64();
    if opts.print_summary {
        print!("{}", s.text());
    }
    s.check_complete()?;
    Ok(s)
}

/// The metadata of the merged library: the run's metadata and what the run came to.
fn library_meta_done(
    meta: &LibraryMeta,
    plan: Plan,
    thetas: &[Task],
    region: &ReachRegion,
    sched: &Schedule,
    rows: usize,
) -> LibraryMeta {
    let mut m = meta.clone();
    let (ok, attempts) = sched.counts();
    let mut rejected: BTreeMap<&str, usize> = BTreeMap::new();
    for t in &thetas[..rows] {
        if let Some(why) = region.reject(t) {
            *rejected.entry(why).or_default() += 1;
        }
    }
    let mut put = |k: &str, v: serde_json::Value| {
        m.extra.insert(k.into(), v.to_string());
    };
    put(
        "n_means",
        json!(if plan.wanted.is_some() {
            "successful trajectories"
        } else {
            "grid targets, each planned once"
        }),
    );
    put("max_attempts", json!(plan.max_attempts));
    put("attempts", json!(attempts));
    put("ok", json!(ok));
    put("rejected", json!(rejected));
    m
}

/// A worker stopped by SIGINT, SIGTERM or SIGKILL (or exit code 130): the run is being
/// interrupted, the task it held did not fail.
fn interrupted(st: std::process::ExitStatus) -> bool {
    use std::os::unix::process::ExitStatusExt;
    matches!(st.signal(), Some(2) | Some(9) | Some(15)) || st.code() == Some(130)
}

fn summarise<'a>(
    out: &str,
    recs: impl Iterator<Item = &'a TrajectoryRecord>,
    ran: usize,
    plan: Plan,
    results: &[TaskResult],
    workers: usize,
) -> BuildSummary {
    let mut s = BuildSummary {
        out: out.into(),
        n: plan.wanted.unwrap_or(plan.max_attempts),
        max_attempts: plan.max_attempts,
        trajectories: plan.wanted.is_some(),
        ran,
        workers,
        ..Default::default()
    };
    let (mut iters, mut solves) = (0u64, 0usize);
    for r in recs {
        s.attempts += 1;
        if r.is_ok() {
            s.ok += 1;
            if let Some(o) = &r.optimization {
                if o.is_ok() {
                    s.optimized += 1;
                } else {
                    let why = o.status.split([':', '@']).next().unwrap_or("").to_string();
                    *s.optimization_failed.entry(why).or_default() += 1;
                }
                if let Some(k) = o.iterations {
                    iters += k;
                    solves += 1;
                }
            }
        } else {
            let why = reason(&r.status);
            if why.starts_with("rejected:") {
                s.rejected += 1;
            }
            *s.failed.entry(why).or_default() += 1;
        }
    }
    s.mean_opt_iterations = if solves > 0 {
        iters as f64 / solves as f64
    } else {
        f64::NAN
    };
    if !results.is_empty() {
        s.mean_task_s = results.iter().map(|r| r.t_task).sum::<f64>() / results.len() as f64;
    }
    s.inexact_rng = results
        .iter()
        .filter(|r| r.record.is_ok() && !r.rng_exact)
        .count();
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn reasons() {
        assert_eq!(reason("ok"), "ok");
        assert_eq!(
            reason("dense_invalid:collision@37"),
            "dense_invalid:collision"
        );
        assert_eq!(reason("goal_in_collision"), "goal_in_collision");
        assert_eq!(reason("rejected:inside_pole"), "rejected:inside_pole");
        assert_eq!(reason("error:ompl:bad thing"), "error:ompl");
        assert_eq!(
            default_shard_dir(Path::new("/a/b.parquet")),
            PathBuf::from("/a/b.parquet.shards")
        );
    }

    #[test]
    fn the_schedule_decides_the_same_rows_in_any_order() {
        let plan = Plan {
            wanted: Some(3),
            max_attempts: 10,
        };
        let ok = |id: u64| id % 3 != 1; // 0 ok, 1 failed, 2 ok, 3 ok: four rows
        for order in [
            vec![0, 1, 2, 3, 4, 5],
            vec![5, 3, 4, 2, 0, 1],
            vec![3, 2, 0, 1],
        ] {
            let mut s = Schedule::new(plan);
            for &id in &order {
                assert!(s.finished().is_none() || id > 3, "{order:?}");
                s.mark(id, ok(id));
            }
            assert_eq!((s.finished(), s.counts()), (Some(4), (3, 4)), "{order:?}");
        }
        // tasks go out in id order, and none past the third known success
        let mut s = Schedule::new(plan);
        assert_eq!((s.next(), s.next(), s.next()), (Some(0), Some(1), Some(2)));
        for id in [0, 2] {
            s.mark(id, true);
        }
        s.requeued.insert(1);
        assert_eq!((s.next(), s.next(), s.next()), (Some(1), Some(3), Some(4)));
        s.mark(4, true);
        assert_eq!(s.horizon, Some(4));
        assert_eq!(s.next(), None);
        s.mark(3, true); // a success below the horizon moves it down
        assert_eq!(s.horizon, Some(3));
        s.mark(1, false);
        assert_eq!(s.finished(), Some(4));
        // attempts run out: every attempt is a row
        let mut s = Schedule::new(Plan {
            wanted: Some(3),
            max_attempts: 4,
        });
        for id in [3, 1, 0, 2] {
            s.mark(id, id == 2);
        }
        assert_eq!((s.finished(), s.counts()), (Some(4), (1, 4)));
    }

    #[test]
    fn fault_names_and_own_files() {
        assert!(Fault::parse("shard-renamed:2")
            .unwrap()
            .hits(FaultPoint::ShardRenamed, 2));
        assert!(Fault::parse("merge-written")
            .unwrap()
            .hits(FaultPoint::MergeWritten, 1));
        assert!(Fault::parse("grid-diverge:0").unwrap().0.is_none());
        for bad in ["shard-renamed:0", "typo", "enospc-journal:x"] {
            assert!(Fault::parse(bad).is_err(), "{bad}");
        }
        assert!(is_own_shard(Path::new("/d/shard-000003.parquet")));
        assert!(is_own_shard(Path::new("/d/shard-000003.parquet.tmp")));
        for other in [
            "/d/data.parquet",
            "/d/shard-.parquet",
            "/d/shard-12a.parquet",
        ] {
            assert!(!is_own_shard(Path::new(other)), "{other}");
        }
    }
}
