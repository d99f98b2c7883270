//! The walking library (`memmo build-library --scenario walk`, issue 12 section 4): tasks keyed
//! by what a walking MPC is asked, `theta = (step length, step direction, step height)`, each
//! solved offline to convergence with the walking OCP of its first MPC window
//! ([`memmo_mpc::ocp::walk_task`]) from the static warm start, stored in the library format
//! (`ocp` = `"walk"`).
//!
//! Tasks are drawn uniformly in a key box from the seed (a smaller N is a prefix of a larger
//! one), solved in parallel (rayon, one solver thread each) in chunks; every chunk is a shard
//! renamed into place when complete, so a killed build resumes with the missing chunks only
//! and the merged library is the same as an uninterrupted build's. The merge goes through the
//! reaching builder's check (`<out>.merging`, verified, then renamed over the output), and
//! a `<out>.merging` left by a killed merge is removed by the next run.

use crate::error::{BuildError, Result};
use crate::tasks::Targets;
use memmo_datasets::{
    scan_shard_dir, shard_path, Expectation, Generator, LibraryMeta, LibraryWriter,
    TrajectoryRecord,
};
use memmo_dynamics::{Model, Preset, RobotFiles};
use memmo_mpc::ocp::walk_task;
use memmo_mpc::SolverFDDP;
use rayon::prelude::*;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Default key box: step length 0.05-0.20 m (gaits 1 and 2 of Table 5.3; with gait 1's timings
/// the first window of a 22 cm step from standing no longer converges within 100 iterations),
/// direction -0.3-0.3 rad, height 0-0.10 m.
pub const WALK_BOX: ([f64; 3], [f64; 3]) = ([0.05, -0.3, 0.0], [0.20, 0.3, 0.10]);

/// Options of a walking library build.
#[derive(Clone, Debug)]
pub struct WalkLibraryOptions {
    /// Model preset (`talos-legs14` or `talos-wb22`).
    pub model: String,
    /// Number of tasks.
    pub n: usize,
    /// Seed of the task draw.
    pub seed: u64,
    /// Output library.
    pub out: PathBuf,
    /// Task keys (default [`WALK_BOX`]).
    pub targets: Targets,
    /// Running knots of the window (150).
    pub horizon: usize,
    /// Standing knots before the first double support (20, as `memmo walk`).
    pub standing_knots: usize,
    /// FDDP iteration cap of the offline solve (300).
    pub maxiter: usize,
    /// Baumgarte gains of the contacts (`[100, 20]`: those of `memmo walk`).
    pub contact_gains: [f64; 2],
    /// Parallel solves.
    pub workers: usize,
    /// Tasks per shard.
    pub chunk: usize,
    /// Shard folder (default `<out>.shards`).
    pub shard_dir: Option<PathBuf>,
    /// Progress bar.
    pub progress: bool,
    /// Robot files.
    pub robot_files: Option<RobotFiles>,
}

impl WalkLibraryOptions {
    /// Defaults for a model and an output.
    pub fn new(model: &str, out: impl Into<PathBuf>) -> Self {
        Self {
            model: model.into(),
            n: 100,
            seed: 0,
            out: out.into(),
            targets: Targets::Uniform {
                lo: WALK_BOX.0,
                hi: WALK_BOX.1,
            },
            horizon: 150,
            standing_knots: 20,
            maxiter: 300,
            contact_gains: [100.0, 20.0],
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            chunk: 5,
            shard_dir: None,
            progress: true,
            robot_files: None,
        }
    }
}

/// What a walking library build did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct WalkLibrarySummary {
    /// Tasks of the library.
    pub n: usize,
    /// Converged tasks (the trajectories the memory uses).
    pub converged: usize,
    /// Tasks solved in this run (the others were in shards of a killed run).
    pub ran: usize,
    /// Mean FDDP iterations of the converged solves of this run.
    pub mean_iterations: f64,
    /// Wall time (s).
    pub wall_s: f64,
}

/// A solved walking task: `(xs, us, cost, iterations, converged)`.
pub type SolvedWalk = (Vec<Vec<f64>>, Vec<Vec<f64>>, f64, usize, bool);

/// The offline solve of one walking task: `(xs, us, cost, iterations, converged)`.
pub fn solve_walk_task(
    model: &Arc<Model>,
    theta: &[f64],
    horizon: usize,
    standing: usize,
    gains: [f64; 2],
    maxiter: usize,
    threads: usize,
) -> memmo_mpc::Result<SolvedWalk> {
    let mut p = walk_task(model.clone(), theta, horizon, standing, 4)?;
    p.contact_gains = gains;
    let loco = memmo_mpc::ocp::walk(&p)?;
    let ocp = loco.ocp;
    let mut problem = ocp.problem;
    problem.set_nthreads(threads.max(1))?;
    let mut solver = SolverFDDP::new(problem);
    let converged = solver.solve(Some(&ocp.xs), Some(&ocp.us), maxiter, false, None)?;
    let xs = solver.xs.iter().map(|x| x.as_slice().to_vec()).collect();
    let us = solver.us.iter().map(|u| u.as_slice().to_vec()).collect();
    Ok((xs, us, solver.cost, solver.iter, converged))
}

fn metadata(o: &WalkLibraryOptions, model: &Model, files: &RobotFiles) -> LibraryMeta {
    let nx = model.nq + model.nv;
    let mut m = LibraryMeta::new(o.model.clone(), nx, model.nv - 6, 3);
    m.model_hash = format!("{:016x}", model.fingerprint());
    m.ocp = "walk".into();
    m.ocp_params = json!({
        "gait": "gait1", "horizon": o.horizon, "standing_knots": o.standing_knots, "n_steps": 4, "maxiter": o.maxiter, "contact_gains": o.contact_gains,
        "theta": ["step_length_m", "step_direction_rad", "step_height_m"],
        "targets": serde_json::to_value(&o.targets).unwrap_or_default(),
    });
    m.dt = 0.01;
    m.horizon = o.horizon;
    m.obstacle = serde_json::Value::Null;
    m.generator = Generator {
        name: format!("{}-walk", crate::build::GENERATOR),
        version: env!("CARGO_PKG_VERSION").into(),
    };
    m.seed = o.seed;
    m.extra.insert("scenario".into(), "\"walk\"".into());
    m.extra.insert(
        "robot_urdf".into(),
        serde_json::to_string(&files.urdf.display().to_string()).unwrap_or_default(),
    );
    m
}

/// Builds (or resumes) a walking library.
pub fn build_walk_library(o: &WalkLibraryOptions) -> Result<WalkLibrarySummary> {
    let t0 = Instant::now();
    let preset: Preset = o
        .model
        .parse()
        .map_err(|e: memmo_dynamics::DynamicsError| BuildError::InvalidArgument(e.to_string()))?;
    if !matches!(preset, Preset::TalosLegs14 | Preset::TalosWb22) {
        return Err(BuildError::InvalidArgument(format!(
            "the walk scenario runs on talos-legs14 or talos-wb22, not {}",
            o.model
        )));
    }
    let n = o.targets.count(o.n);
    if n == 0 || o.workers == 0 || o.chunk == 0 {
        return Err(BuildError::InvalidArgument(
            "--n, --workers and the chunk size must be >= 1".into(),
        ));
    }
    if o.out.file_name().is_none() || o.out.is_dir() {
        return Err(BuildError::InvalidArgument(format!(
            "{}: not a file path",
            o.out.display()
        )));
    }
    let thetas = o.targets.generate(n, o.seed)?;
    // a key box outside what walk_task accepts is one error, not N failed tasks
    for t in &thetas {
        memmo_mpc::ocp::check_walk_task(t)?;
    }
    let files = match &o.robot_files {
        Some(f) => f.clone(),
        None => RobotFiles::find_talos()?,
    };
    let model = Arc::new(memmo_dynamics::load_preset(preset, Some(&files))?);
    let meta = metadata(o, &model, &files);
    let dir = o.shard_dir.clone().unwrap_or_else(|| {
        let mut s = o.out.clone().into_os_string();
        s.push(".shards");
        PathBuf::from(s)
    });
    // the same run folder rules as the reaching builder: one builder at a time, own files only
    let fault = crate::build::Fault::from_env()?;
    let _lock = crate::build::take_run_folder(&dir, &o.out, &fault)?;
    let expect = Expectation {
        ocp: Some("walk".into()),
        ..Expectation::matching(&meta)
    };
    let scan = scan_shard_dir(&dir, Some(&expect), true)?;
    let done = scan.done_ids();
    let chunks: Vec<Vec<u64>> = (0..n as u64)
        .collect::<Vec<_>>()
        .chunks(o.chunk)
        .map(|c| c.to_vec())
        .filter(|c| !c.iter().all(|id| done.contains(id)))
        .collect();
    let todo: usize = chunks.iter().map(|c| c.len()).sum();
    let bar = if o.progress {
        let b = indicatif::ProgressBar::new(n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} walking tasks {elapsed_precise} eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_position((n - todo) as u64);
        Some(b)
    } else {
        None
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(o.workers)
        .build()
        .map_err(|e| BuildError::InvalidArgument(e.to_string()))?;
    let x0 = {
        let mut x = model
            .reference_configuration("half_sitting")?
            .as_slice()
            .to_vec();
        x.extend(std::iter::repeat_n(0.0, model.nv));
        x
    };
    let iterations = std::sync::Mutex::new(Vec::new());
    let results: Vec<Result<()>> = pool.install(|| {
        chunks
            .par_iter()
            .map(|chunk| {
                let mut records = Vec::with_capacity(chunk.len());
                for &id in chunk {
                    let theta = thetas[id as usize].to_vec();
                    let t = Instant::now();
                    let rec = match solve_walk_task(
                        &model,
                        &theta,
                        o.horizon,
                        o.standing_knots,
                        o.contact_gains,
                        o.maxiter,
                        1,
                    ) {
                        Ok((xs, us, cost, iters, true)) => {
                            let mut r = TrajectoryRecord::ok(id, theta, x0.clone(), xs, us);
                            r.cost = Some(cost);
                            r.planner_time_s = Some(t.elapsed().as_secs_f64());
                            iterations.lock().map(|mut v| v.push(iters as f64)).ok();
                            r
                        }
                        Ok((_, _, _, iters, false)) => TrajectoryRecord::failed(
                            id,
                            theta,
                            x0.clone(),
                            format!("not_converged:{iters}"),
                        ),
                        Err(e) => TrajectoryRecord::failed(
                            id,
                            theta,
                            x0.clone(),
                            format!("error:{}", e.to_string().replace('\n', " ")),
                        ),
                    };
                    records.push(rec);
                    if let Some(b) = &bar {
                        b.inc(1);
                    }
                }
                let path = shard_path(&dir, chunk[0]);
                let mut w = LibraryWriter::create(&path, &meta)?;
                w.write(&records)?;
                w.finish()?;
                Ok(())
            })
            .collect()
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    for r in results {
        r?;
    }
    // merged next to the output and checked (schema, tasks 0..n once each) before it
    // replaces the output, as the reaching builder's merge
    let scan = scan_shard_dir(&dir, Some(&expect), false)?;
    let lib = crate::build::merge_checked(&scan.paths(), &o.out, &meta, &expect, n, &fault)?;
    let iters = iterations.into_inner().unwrap_or_default();
    crate::build::remove_own_files(&dir);
    Ok(WalkLibrarySummary {
        n,
        converged: lib.n_ok(),
        ran: todo,
        mean_iterations: if iters.is_empty() {
            f64::NAN
        } else {
            iters.iter().sum::<f64>() / iters.len() as f64
        },
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Whether a library file holds walking tasks.
pub fn is_walk_library(path: &Path) -> bool {
    memmo_datasets::Library::read_meta(path)
        .map(|m| m.ocp == "walk")
        .unwrap_or(false)
}
