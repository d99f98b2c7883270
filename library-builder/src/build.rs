//! The builder: samples the tasks, runs them in worker processes (each with its own Python
//! interpreter), journals every result as it arrives, flushes shards, resumes after a kill
//! without redoing finished tasks, merges the final library and summarises.
//!
//! Files of a run (next to the output, `<out>.shards/`): `run.json` (what defines the run),
//! `shard-NNNNNN.parquet` (complete shards, datasets crate), `journal.bin` (frames received
//! since the last shard; a frame cut by a kill is ignored).

use crate::codec::{decode, decode_all, Frame, TaskResult};
use crate::error::{io, BuildError, Result};
use crate::tasks::Targets;
use crate::worker::{task_line, WorkerConfig};
use memmo_datasets::{Expectation, Generator, LibraryMeta, LibraryWriter, TrajectoryRecord};
use memmo_dynamics::{Preset, RobotFiles};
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
    /// Number of tasks (uniform targets).
    pub n: usize,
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
    /// Start configuration `q` of every path (`nq` values); `None`: half_sitting. The task
    /// frame stays the half_sitting base whatever the start.
    pub start: Option<Vec<f64>>,
    /// Interpreter of the workers (`sys.executable`).
    pub python: PathBuf,
    /// Worker module (`python -m <module>`).
    pub worker_module: String,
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
}

impl BuildOptions {
    /// Defaults for a model and an output.
    pub fn new(model: &str, out: impl Into<PathBuf>, python: impl Into<PathBuf>) -> Self {
        BuildOptions {
            model: model.into(),
            scenario: "avoid".into(),
            pole: [0.6, 0.3],
            n: 1000,
            seed: 0,
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            out: out.into(),
            targets: Targets::default(),
            time_limit: None,
            simplify: "rope".into(),
            start: None,
            python: python.into(),
            worker_module: "memmo.worker".into(),
            shard_dir: None,
            progress: true,
            keep_shards: false,
            shard_rows: 100,
            robot_files: None,
            cost_hook: None,
            print_summary: true,
            interrupt: None,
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
    /// Number of tasks.
    pub n: usize,
    /// Seed.
    pub seed: u64,
    /// Targets.
    pub targets: Targets,
    /// Time limit.
    pub time_limit: Option<f64>,
    /// Simplification.
    pub simplify: String,
    /// Start configuration (`None`: half_sitting).
    #[serde(default)]
    pub start: Option<Vec<f64>>,
    /// Generator version.
    pub version: String,
}

/// The end-of-run summary.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BuildSummary {
    /// Output file.
    pub out: String,
    /// Tasks in the library.
    pub n: usize,
    /// Successful tasks.
    pub ok: usize,
    /// Failed tasks by reason (status up to ':' or '@', `dense_invalid:<why>` kept).
    pub failed: BTreeMap<String, usize>,
    /// Tasks run by this invocation.
    pub ran: usize,
    /// Tasks found done (resume).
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
}

impl BuildSummary {
    /// The human-readable summary.
    pub fn text(&self) -> String {
        let mut s = format!(
            "library {}: {}/{} ok, {} run now ({} resumed), {} workers\n",
            self.out, self.ok, self.n, self.ran, self.resumed, self.workers
        );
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
        s.push_str(&format!(
            "  wall {:.2} s, mean task {:.1} ms, {:.2} trajectories/s\n",
            self.wall_s,
            self.mean_task_s * 1e3,
            self.trajectories_per_s
        ));
        s
    }
}

fn reason(status: &str) -> String {
    if status == "ok" {
        return "ok".into();
    }
    let head = status.split('@').next().unwrap_or(status);
    if head.starts_with("dense_invalid") || head.starts_with("error") {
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

/// Obstacle description of the metadata.
fn obstacle(pole: [f64; 2], model: &str) -> serde_json::Value {
    json!({"type": "pole", "x": pole[0], "y": pole[1], "z": 0.0, "radius": 0.02, "length": 2.0, "axis": "z",
           "frame": if model == "talos-wb22" { "base at half_sitting" } else { "base" }})
}

/// The `avoid` OCP parameters (SPEC section 7).
fn avoid_params(model: &str) -> serde_json::Value {
    let mut p = json!({
        "T": 100, "dt": 0.01, "xreg": 0.02, "ureg": 0.01, "hand": [5.0, 50.0], "limits": 1000.0,
        "collision": [10000.0, 10000.0], "d_min": 0.15, "capsule": {"from": "arm_left_4_joint", "to": "gripper_left_joint", "radius": 0.05},
        "hand_frame": "gripper_left_joint", "hand_activation": "quad_flat_log", "alpha": 0.04
    });
    if model == "talos-wb22" {
        p["com"] = json!(500.0);
        p["contacts"] = json!(["left_sole_link", "right_sole_link"]);
    }
    p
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
    let mut m = LibraryMeta::new(opts.model.clone(), nx, nu, 3);
    m.model_hash = spec.model_hash.clone();
    m.ocp = opts.scenario.clone();
    m.ocp_params = avoid_params(&opts.model);
    m.obstacle = obstacle(opts.pole, &opts.model);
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
        json!({"model": "capsules fitted to the URDF collision meshes (conservative) + forearm capsule r 0.05", "pole_margin": 0.01}),
    );
    put(
        "theta",
        json!(
            "target position of gripper_left_joint in the base frame (half-sitting base for wb22)"
        ),
    );
    put("state", json!("x = [q (pinocchio, quaternion xyzw for the free flyer), v]; v_0 = 0, v_t = difference(q_{t-1}, q_t)/dt"));
    put("us", json!("quasi-static: arm6 g(q_t); wb22 actuated rows of g(q_t) - Jc^T lambda (min-norm sole wrenches, LOCAL)"));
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

fn send_task(w: &mut WorkerProc, id: u64, theta: &[f64; 3]) -> bool {
    match w.stdin.as_mut() {
        Some(s) => {
            if s.write_all(task_line(id, theta).as_bytes())
                .and_then(|_| s.flush())
                .is_ok()
            {
                w.inflight.push_back(id);
                true
            } else {
                false
            }
        }
        None => false,
    }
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
    ) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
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
/// - `output-renamed`: abort after the output is replaced, before the run folder is removed;
/// - `enospc-journal`: a journal append writes half its frame and fails with ENOSPC;
/// - `enospc-shard`: a shard leaves a partial temporary and fails with ENOSPC.
///
/// ENOSPC is simulated at the write site because a small filesystem needs a mount, which a
/// test may not be allowed to do; the files are left as a full disk leaves them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FaultPoint {
    ShardRenamed,
    MergeWritten,
    OutputRenamed,
    EnospcJournal,
    EnospcShard,
}

/// The variable holding the fault to inject (see [`FaultPoint`]).
pub const FAULT_ENV: &str = "MEMMO_BUILDER_FAULT";

#[derive(Clone, Copy, Debug, Default)]
struct Fault(Option<(FaultPoint, u64)>);

impl Fault {
    fn from_env() -> Result<Self> {
        match std::env::var(FAULT_ENV) {
            Ok(v) if !v.is_empty() => Self::parse(&v),
            _ => Ok(Fault(None)),
        }
    }

    fn parse(v: &str) -> Result<Self> {
        let bad = || BuildError::InvalidArgument(format!("{FAULT_ENV}: unknown fault '{v}'"));
        if v.starts_with("grid-diverge:") {
            return Ok(Fault(None)); // the grid's fault (see `grid`)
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
            "output-renamed" => FaultPoint::OutputRenamed,
            "enospc-journal" => FaultPoint::EnospcJournal,
            "enospc-shard" => FaultPoint::EnospcShard,
            _ => return Err(bad()),
        };
        Ok(Fault(Some((point, k))))
    }

    /// Whether the fault fires at `point`, passed for the `count`-th time.
    fn hits(&self, point: FaultPoint, count: u64) -> bool {
        self.0 == Some((point, count))
    }

    /// Dies at `point` (passed for the `count`-th time) as a kill would: no unwinding, no
    /// destructors, nothing flushed.
    fn abort_at(&self, point: FaultPoint, count: u64) {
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
pub(crate) fn take_run_folder(dir: &Path, out: &Path) -> Result<RunLock> {
    check_shard_dir(dir, out)?;
    std::fs::create_dir_all(dir).map_err(|e| io(dir.display(), e))?;
    let lock = RunLock::acquire(dir)?;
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

/// The output, if it is already the complete library of this run; an error if it is the
/// complete library of another run (never overwritten).
fn complete_output(
    out: &Path,
    spec: &RunSpec,
    expect: &Expectation,
    n: usize,
) -> Result<Option<memmo_datasets::Library>> {
    if !out.is_file() {
        return Ok(None);
    }
    let Ok(lib) = memmo_datasets::Library::open(out, Some(expect)) else {
        return Ok(None);
    };
    let ids: BTreeSet<u64> = lib.records.iter().map(|r| r.id).collect();
    // libraries written before the run was recorded: model, seed and size only
    let same_run = lib.meta.extra_json("run").map_or(
        lib.meta.seed == spec.seed && lib.meta.model_hash == spec.model_hash,
        |r| r == run_identity(spec),
    );
    let complete = ids.len() == n && ids.iter().all(|&i| (i as usize) < n);
    if complete && !same_run {
        return Err(BuildError::RunMismatch(format!(
            "{} is a complete library of another run (model, pole, targets, seed, start or planner options differ); delete it or choose another --out",
            out.display()
        )));
    }
    Ok(complete.then_some(lib))
}

/// Merges the run's shards into a file next to the output, checks it (readable, tasks
/// `0..n` once each) and only then renames it over the output.
fn merge_checked(
    dir: &Path,
    out: &Path,
    meta: &LibraryMeta,
    expect: &Expectation,
    n: usize,
    fault: &Fault,
) -> Result<memmo_datasets::Library> {
    let scan = memmo_datasets::scan_shards(&own_shard_files(dir)?, Some(expect), true)?;
    let tmp = merge_path(out);
    memmo_datasets::merge_shards(&scan.paths(), &tmp, Some(meta))?;
    fault.abort_at(FaultPoint::MergeWritten, 1);
    let lib = match memmo_datasets::Library::open(&tmp, Some(expect)) {
        Ok(lib) if has_all_tasks(&lib, n) => lib,
        Ok(lib) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(BuildError::Worker(format!(
                "the merged library has {} rows, expected tasks 0..{n} once each; {} is left as it was",
                lib.records.len(),
                out.display()
            )));
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e.into());
        }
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
    theta: &[f64; 3],
    x0: &[f64],
) -> (TrajectoryRecord, bool) {
    let same_theta = rec.theta.len() == 3
        && rec
            .theta
            .iter()
            .zip(theta)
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
                theta.to_vec(),
                x0.to_vec(),
                format!("error:invalid_record:{why}"),
            );
            (failed, false)
        }
    }
}

/// Builds (or resumes) a library.
pub fn build(opts: BuildOptions) -> Result<BuildSummary> {
    let t_start = Instant::now();
    let preset = preset_of(&opts.model)?;
    if opts.scenario != "avoid" {
        return Err(BuildError::InvalidArgument(format!(
            "unknown scenario '{}' (only 'avoid')",
            opts.scenario
        )));
    }
    if opts.workers == 0 {
        return Err(BuildError::InvalidArgument("--workers must be >= 1".into()));
    }
    if !opts.pole.iter().all(|v| v.is_finite()) {
        return Err(BuildError::InvalidArgument(
            "pole position must be finite".into(),
        ));
    }
    if let Some(t) = opts.time_limit {
        if !(t > 0.0 && t.is_finite()) {
            return Err(BuildError::InvalidArgument(format!(
                "time limit must be positive, got {t}"
            )));
        }
    }
    let n = opts.targets.count(opts.n);
    if n == 0 {
        return Err(BuildError::InvalidArgument(
            "no tasks (--n must be >= 1)".into(),
        ));
    }
    if opts.out.file_name().is_none() || opts.out.is_dir() {
        return Err(BuildError::InvalidArgument(format!(
            "{}: not a file path",
            opts.out.display()
        )));
    }
    let thetas = opts.targets.generate(n, opts.seed)?;
    let files = match &opts.robot_files {
        Some(f) => f.clone(),
        None => RobotFiles::find_talos()?,
    };
    let model = memmo_dynamics::load_preset(preset, Some(&files))?;
    let nx = model.nq + model.nv;
    let nu = if model.has_free_flyer() {
        model.nv - 6
    } else {
        model.nv
    };
    let mut po = memmo_planner::ProblemOptions::for_preset(preset);
    po.start = opts.start.clone();
    let spec = RunSpec {
        model: opts.model.clone(),
        model_hash: format!("{:016x}", model.fingerprint()),
        scenario: opts.scenario.clone(),
        pole: opts.pole,
        n,
        seed: opts.seed,
        targets: opts.targets.clone(),
        time_limit: opts.time_limit,
        simplify: opts.simplify.clone(),
        start: opts.start.clone(),
        version: env!("CARGO_PKG_VERSION").into(),
    };
    // the problem must build (collision model, half_sitting valid with this pole) before any
    // worker starts: a bad option is an error, not N failed tasks
    if !["rope", "partial", "full", "none"].contains(&opts.simplify.as_str()) {
        return Err(BuildError::InvalidArgument(format!(
            "simplify must be rope, partial, full or none, got '{}'",
            opts.simplify
        )));
    }
    po.pole = Some(memmo_planner::Pole {
        x: opts.pole[0],
        y: opts.pole[1],
        ..Default::default()
    });
    if let Some(t) = opts.time_limit {
        po.time_limit = t;
    }
    po.simplify = opts.simplify.clone();
    let problem = memmo_planner::Problem::new(preset, Some(&files), po)
        .map_err(|e| BuildError::InvalidArgument(e.to_string()))?;
    // every record starts at the (normalised) start configuration, at rest
    let mut x0: Vec<f64> = problem.q_start.iter().copied().collect();
    x0.extend(std::iter::repeat_n(0.0, model.nv));
    let start = opts
        .start
        .as_ref()
        .map(|_| problem.q_start.as_slice().to_vec());
    drop(problem);
    let meta = library_meta(&opts, &spec, nx, nu);
    let expect = Expectation::matching(&meta);
    // The cost column: the caller's hook, else the library's own OCP (memory crate), filled
    // when records are sharded (also for records recovered from the journal on resume).
    let evaluator =
        memmo_memory::CostEvaluator::new(meta.clone(), Some(std::sync::Arc::new(model.clone())));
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
        if let Some(lib) = complete_output(&opts.out, &spec, &expect, n)? {
            return Ok(done_summary(&opts, &out_str, &lib, n, t_start));
        }
    }

    // the run folder: create and lock it, then check it belongs to this run
    std::fs::create_dir_all(&dir).map_err(|e| io(dir.display(), e))?;
    let _lock = RunLock::acquire(&dir)?;
    if !dir.join(RUN).is_file() {
        // a builder that held the folder may have completed the output meanwhile
        if let Some(lib) = complete_output(&opts.out, &spec, &expect, n)? {
            remove_own_files(&dir);
            return Ok(done_summary(&opts, &out_str, &lib, n, t_start));
        }
    }
    claim_run_dir(&dir, &spec)?;
    // resume: complete shards, then the journal
    let scan = memmo_datasets::scan_shards(&own_shard_files(&dir)?, Some(&expect), true)?;
    let mut done: BTreeSet<u64> = scan.done_ids();
    let mut next_shard = next_shard_index(&dir)?;
    let journal_path = dir.join(JOURNAL);
    let mut journal = Journal::open(journal_path.clone(), fault)?;
    if let Ok(bytes) = std::fs::read(&journal_path) {
        let (recs, _) = decode_all(&bytes);
        for r in recs {
            let id = r.record.id;
            if (id as usize) < n && done.insert(id) {
                // journals of earlier versions hold unchecked records
                let (rec, _) = checked_record(r.record, &meta, &thetas[id as usize], &x0);
                journal.pending.push(rec);
            }
        }
        // rewrite: shard what the journal held (also drops a torn last frame)
        journal.flush_shard(&dir, &meta, &mut next_shard, fill)?;
        journal
            .file
            .set_len(0)
            .map_err(|e| io(journal_path.display(), e))?;
    }
    let resumed = done.len();
    let mut todo: VecDeque<u64> = (0..n as u64).filter(|i| !done.contains(i)).collect();
    let total_todo = todo.len();

    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_position(resumed as u64);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut results: Vec<TaskResult> = Vec::new();
    let mut n_fail = 0usize;
    let mut n_ok_new = 0usize;
    if total_todo > 0 {
        let cfg = WorkerConfig {
            model: opts.model.clone(),
            scenario: opts.scenario.clone(),
            pole: opts.pole,
            time_limit: opts.time_limit,
            simplify: opts.simplify.clone(),
            seed: opts.seed,
            max_task: n as u64 - 1,
            start: start.clone(),
        };
        let (tx, rx) = mpsc::channel();
        let nw = opts.workers.min(total_todo);
        let mut workers: Vec<WorkerProc> = Vec::with_capacity(nw);
        for w in 0..nw {
            workers.push(spawn_worker(&opts, &cfg, w, tx.clone())?);
        }
        // workers started since the last result: bounded, so that workers that cannot run
        // (or die at once) end the build with an error instead of a respawn loop
        let mut stalls = 0usize;
        let max_stalls = 3 * opts.workers + 10;
        // two tasks in flight per worker hide the round trip
        for _ in 0..2 {
            for w in workers.iter_mut() {
                feed(w, &mut todo, &thetas);
            }
        }
        let mut remaining = total_todo;
        while remaining > 0 {
            let ev = match rx.recv_timeout(std::time::Duration::from_millis(100)) {
                Ok(ev) => ev,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if opts.interrupt.as_ref().is_some_and(|f| f()) {
                        stop_workers(&mut workers);
                        bar.abandon();
                        return Err(BuildError::Interrupted);
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(BuildError::Worker("all workers are gone".into()))
                }
            };
            match ev {
                Event::Result(wid, r, bytes) => {
                    stalls = 0;
                    let w = &mut workers[wid];
                    let Some(pos) = w.inflight.iter().position(|&i| i == r.record.id) else {
                        return Err(BuildError::Worker(format!(
                            "worker {wid} answered task {} it was not given",
                            r.record.id
                        )));
                    };
                    w.inflight.remove(pos);
                    if !feed(w, &mut todo, &thetas) && w.inflight.is_empty() {
                        w.stdin = None; // EOF: the worker exits
                    }
                    let id = r.record.id as usize;
                    let TaskResult {
                        record,
                        t_task,
                        rng_exact,
                        base_residual,
                    } = *r;
                    let (record, valid) = checked_record(record, &meta, &thetas[id], &x0);
                    let r = TaskResult {
                        record,
                        t_task,
                        rng_exact,
                        base_residual,
                    };
                    if valid {
                        journal.append(&bytes, r.record.clone())?;
                    } else {
                        journal.append(&crate::codec::encode(&r), r.record.clone())?;
                    }
                    if journal.pending.len() >= opts.shard_rows.max(1) {
                        journal.flush_shard(&dir, &meta, &mut next_shard, fill)?;
                    }
                    if r.record.is_ok() {
                        n_ok_new += 1;
                    } else {
                        n_fail += 1;
                    }
                    remaining -= 1;
                    bar.inc(1);
                    bar.set_message(format!(
                        "ok {} failed {}",
                        n_ok_new + scan_ok(&scan),
                        n_fail
                    ));
                    results.push(r);
                }
                Event::Exit(wid, why) => {
                    let w = &mut workers[wid];
                    w.alive = false;
                    let status = w.child.wait().ok();
                    if !w.inflight.is_empty() {
                        if status.is_some_and(interrupted) {
                            // Ctrl-C / kill: stop here, the journal keeps what is done
                            stop_workers(&mut workers);
                            bar.abandon();
                            return Err(BuildError::Interrupted);
                        }
                        // a worker died with tasks in flight: the first one is the culprit
                        let lost: Vec<u64> = w.inflight.drain(..).collect();
                        let culprit = lost[0];
                        let rec = TrajectoryRecord::failed(
                            culprit,
                            thetas[culprit as usize].to_vec(),
                            x0.clone(),
                            format!("error:worker_died:{why}"),
                        );
                        let tr = TaskResult {
                            record: rec.clone(),
                            t_task: 0.0,
                            rng_exact: false,
                            base_residual: 0.0,
                        };
                        journal.append(&crate::codec::encode(&tr), rec)?;
                        results.push(tr);
                        n_fail += 1;
                        remaining -= 1;
                        bar.inc(1);
                        for id in lost.into_iter().skip(1).rev() {
                            todo.push_front(id);
                        }
                    }
                    // tasks nobody holds (requeued, or not sent because the pipe broke)
                    // need a worker: without one the build would wait forever
                    let none_alive = workers.iter().all(|w| !w.alive);
                    if remaining > 0 && (!todo.is_empty() || none_alive) {
                        stalls += 1;
                        if stalls > max_stalls {
                            stop_workers(&mut workers);
                            bar.abandon();
                            return Err(BuildError::Worker(format!(
                                "workers keep exiting without results ({why}; {stalls} restarts); {remaining} tasks left, run the same command again to resume"
                            )));
                        }
                        let mut nw = spawn_worker(&opts, &cfg, wid, tx.clone())?;
                        for _ in 0..2 {
                            feed(&mut nw, &mut todo, &thetas);
                        }
                        if nw.inflight.is_empty() {
                            nw.stdin = None;
                        }
                        workers[wid] = nw;
                    }
                }
            }
        }
        for w in workers.iter_mut() {
            w.stdin = None;
        }
        for w in workers.iter_mut() {
            if w.alive {
                let _ = w.child.wait();
            }
        }
        journal.flush_shard(&dir, &meta, &mut next_shard, fill)?;
    }
    bar.finish_and_clear();
    let lib = merge_checked(&dir, &opts.out, &meta, &expect, n, &fault)?;
    if !opts.keep_shards {
        remove_own_files(&dir);
    }
    let mut s = summarise(
        &out_str,
        lib.records.iter(),
        total_todo,
        n,
        &results,
        opts.workers.min(total_todo.max(1)),
    );
    s.resumed = resumed;
    s.wall_s = t_start.elapsed().as_secs_f64();
    s.trajectories_per_s = if s.wall_s > 0.0 {
        results.iter().filter(|r| r.record.is_ok()).count() as f64 / s.wall_s
    } else {
        0.0
    };
    if opts.print_summary {
        print!("{}", s.text());
    }
    Ok(s)
}

/// Sends the next task to a worker; false when there is none (or the pipe broke, the task
/// then goes back to the queue).
fn feed(w: &mut WorkerProc, todo: &mut VecDeque<u64>, thetas: &[[f64; 3]]) -> bool {
    let Some(id) = todo.pop_front() else {
        return false;
    };
    if send_task(w, id, &thetas[id as usize]) {
        true
    } else {
        todo.push_front(id);
        false
    }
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
    n: usize,
    t_start: Instant,
) -> BuildSummary {
    let mut s = summarise(out, lib.records.iter(), 0, n, &[], opts.workers);
    s.wall_s = t_start.elapsed().as_secs_f64();
    if opts.print_summary {
        print!("{}", s.text());
    }
    s
}

/// A worker stopped by SIGINT, SIGTERM or SIGKILL (or exit code 130): the run is being
/// interrupted, the task it held did not fail.
fn interrupted(st: std::process::ExitStatus) -> bool {
    use std::os::unix::process::ExitStatusExt;
    matches!(st.signal(), Some(2) | Some(9) | Some(15)) || st.code() == Some(130)
}

fn scan_ok(scan: &memmo_datasets::ShardScan) -> usize {
    scan.shards.iter().map(|s| s.n_ok).sum()
}

fn summarise<'a>(
    out: &str,
    recs: impl Iterator<Item = &'a TrajectoryRecord>,
    ran: usize,
    n: usize,
    results: &[TaskResult],
    workers: usize,
) -> BuildSummary {
    let mut s = BuildSummary {
        out: out.into(),
        n,
        ran,
        workers,
        ..Default::default()
    };
    for r in recs {
        if r.is_ok() {
            s.ok += 1;
        } else {
            *s.failed.entry(reason(&r.status)).or_default() += 1;
        }
    }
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
        assert_eq!(reason("error:ompl:bad thing"), "error:ompl");
        assert_eq!(
            default_shard_dir(Path::new("/a/b.parquet")),
            PathBuf::from("/a/b.parquet.shards")
        );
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
