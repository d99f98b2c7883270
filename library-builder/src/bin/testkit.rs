//! Test support for the builder's integration tests (not a user tool):
//!
//! - `memmo-builder-testkit -m MODE`: a fake planner worker speaking the worker protocol
//!   (the builder starts `<python> -m <module>`, so tests pass this binary as the
//!   interpreter and MODE as the module). Its records are a pure function of the task, so
//!   libraries are comparable across worker counts, kills and resumes. MODE is `fake`
//!   (every fifth task fails), `poison:ID` (task ID answered with a record of the wrong
//!   shape), `close-after-two` (takes two tasks, closes its stdin, answers them and exits:
//!   the builder's next sends fail), `exit-at-once` (exits after the config line) or `hang`
//!   (takes tasks, never answers, exits at EOF).
//! - `memmo-builder-testkit build OUT N WORKERS SHARD_ROWS MODE [SHARD_DIR]`: runs
//!   [`memmo_library_builder::build`] with those workers, as a child process that a test
//!   can kill (or crash with `MEMMO_BUILDER_FAULT`); exit 0 on success, 1 with the error.
//!   Not optimised unless `MEMMO_TESTKIT_OPT_ITERS=K` (then with an iteration cap of K).
//! - `memmo-builder-testkit grid LIBRARY OUT`: a two-target grid (y 0.2 and 0.4, cap 5
//!   iterations, one thread) for the failed-cell tests.
//! - `memmo-builder-testkit walk OUT N`: a walking library of N tasks (talos-legs14, one
//!   worker, one task per shard), as a child process a fault can kill.

use memmo_datasets::TrajectoryRecord;
use memmo_dynamics::{Preset, RobotFiles};
use memmo_library_builder::codec::encode;
use memmo_library_builder::{BuildOptions, TaskResult, WorkerConfig};
use std::io::{BufRead, BufReader, Write};
use std::os::fd::FromRawFd;
use std::path::PathBuf;
use std::process::ExitCode;

/// The fake planner's answer to task `id` at `theta` (shapes of the model's library).
fn record(id: u64, theta: [f64; 3], x0: &[f64], nu: usize) -> TrajectoryRecord {
    if id % 5 == 4 {
        return TrajectoryRecord::failed(id, theta.to_vec(), x0.to_vec(), "goal_in_collision");
    }
    let xs: Vec<Vec<f64>> = (0..=100)
        .map(|t| {
            x0.iter()
                .enumerate()
                .map(|(k, v)| v + 1e-3 * t as f64 * theta[k % 3] + 1e-6 * id as f64)
                .collect()
        })
        .collect();
    let us: Vec<Vec<f64>> = (0..100)
        .map(|t| {
            (0..nu)
                .map(|k| ((id + t as u64 + k as u64) as f64 * 0.37).sin())
                .collect()
        })
        .collect();
    let mut r = TrajectoryRecord::ok(id, theta.to_vec(), x0.to_vec(), xs, us);
    r.planner_time_s = Some(1e-3 * (id % 7) as f64);
    r.tree_nodes = Some(10 + id);
    r.path_length = Some(theta.iter().map(|v| v.abs()).sum());
    r.min_clearance = Some(0.05);
    r
}

fn parse_task(line: &str) -> Option<(u64, [f64; 3])> {
    let mut it = line.split_whitespace();
    if it.next()? != "task" {
        return None;
    }
    let id = it.next()?.parse().ok()?;
    let mut t = [0.0; 3];
    for v in t.iter_mut() {
        *v = it.next()?.parse().ok()?;
    }
    Some((id, t))
}

fn worker(mode: &str) -> Result<(), String> {
    // SAFETY: fd 0 is this process's stdin, owned from here on (nothing else reads it), so
    // that `close-after-two` can close it.
    let mut input = Some(BufReader::new(unsafe { std::fs::File::from_raw_fd(0) }));
    let mut out = std::io::stdout().lock();
    let mut line = String::new();
    let reader = input.as_mut().ok_or("no stdin")?;
    reader.read_line(&mut line).map_err(|e| e.to_string())?;
    let cfg: WorkerConfig = serde_json::from_str(&line).map_err(|e| e.to_string())?;
    if mode == "exit-at-once" {
        return Ok(());
    }
    let preset: Preset = cfg.model.parse().map_err(|e| format!("{e}"))?;
    let files = RobotFiles::find_talos().map_err(|e| e.to_string())?;
    let model = memmo_dynamics::load_preset(preset, Some(&files)).map_err(|e| e.to_string())?;
    let nu = if model.has_free_flyer() {
        model.nv - 6
    } else {
        model.nv
    };
    let mut x0: Vec<f64> = memmo_dynamics::neutral(&model).iter().copied().collect();
    x0.extend(std::iter::repeat_n(0.0, model.nv));
    let poison: Option<u64> = mode.strip_prefix("poison:").and_then(|v| v.parse().ok());
    let mut held: Vec<(u64, [f64; 3])> = Vec::new();
    loop {
        line.clear();
        let Some(reader) = input.as_mut() else { break };
        let k = reader.read_line(&mut line).map_err(|e| e.to_string())?;
        if k == 0 || line.trim() == "exit" {
            break;
        }
        let (id, theta) = parse_task(&line).ok_or_else(|| format!("bad task line {line:?}"))?;
        match mode {
            "hang" => continue,
            "close-after-two" => {
                held.push((id, theta));
                if held.len() == 2 {
                    input = None; // closes fd 0: the builder's next send gets EPIPE
                }
                continue;
            }
            _ => {}
        }
        let mut r = record(id, theta, &x0, nu);
        if poison == Some(id) {
            if let Some(xs) = r.xs.as_mut() {
                xs.pop(); // one knot short: a record no library can hold
            }
        }
        answer(&mut out, r)?;
    }
    for (id, theta) in held {
        answer(&mut out, record(id, theta, &x0, nu))?;
    }
    Ok(())
}

fn answer(out: &mut dyn Write, record: TrajectoryRecord) -> Result<(), String> {
    let r = TaskResult {
        record,
        t_task: 1e-3,
        rng_exact: true,
        base_residual: 0.0,
    };
    out.write_all(&encode(&r))
        .and_then(|_| out.flush())
        .map_err(|e| e.to_string())
}

fn build(args: &[String]) -> Result<(), String> {
    let [out, n, workers, shard_rows, mode, rest @ ..] = args else {
        return Err("usage: build OUT N WORKERS SHARD_ROWS MODE [SHARD_DIR]".into());
    };
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut o = BuildOptions::new("talos-arm6", PathBuf::from(out), exe);
    o.worker_module = mode.clone();
    o.n = n.parse().map_err(|_| "bad N")?;
    o.workers = workers.parse().map_err(|_| "bad WORKERS")?;
    o.shard_rows = shard_rows.parse().map_err(|_| "bad SHARD_ROWS")?;
    o.seed = 11;
    o.shard_dir = rest.first().map(PathBuf::from);
    o.progress = false;
    o.print_summary = false;
    o.robot_files = Some(RobotFiles::find_talos().map_err(|e| e.to_string())?);
    // the fake plans are no reaching motions: optimised only when a test asks (a small cap)
    o.optimize = false;
    if let Ok(k) = std::env::var("MEMMO_TESTKIT_OPT_ITERS") {
        o.optimize = true;
        o.optimize_max_iter = k.parse().map_err(|_| "bad MEMMO_TESTKIT_OPT_ITERS")?;
    }
    memmo_library_builder::build(o).map_err(|e| e.to_string())?;
    Ok(())
}

fn grid(args: &[String]) -> Result<(), String> {
    let [library, out] = args else {
        return Err("usage: grid LIBRARY OUT".into());
    };
    let mut o = memmo_library_builder::GridOptions::new(library, out);
    o.y = memmo_library_builder::Axis::parse("0.2:0.4:2").map_err(|e| e.to_string())?;
    o.z = memmo_library_builder::Axis::parse("0.0").map_err(|e| e.to_string())?;
    o.max_iter = 5;
    o.threads = Some(1);
    memmo_library_builder::run_grid(&o).map_err(|e| e.to_string())?;
    Ok(())
}

fn walk(args: &[String]) -> Result<(), String> {
    let [out, n] = args else {
        return Err("usage: walk OUT N".into());
    };
    let mut o = memmo_library_builder::WalkLibraryOptions::new("talos-legs14", PathBuf::from(out));
    o.n = n.parse().map_err(|_| "bad N")?;
    o.workers = 1;
    o.chunk = 1;
    o.progress = false;
    memmo_library_builder::build_walk_library(&o).map_err(|e| e.to_string())?;
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let r = match args.first().map(String::as_str) {
        Some("-m") => worker(args.get(1).map_or("fake", String::as_str)),
        Some("build") => build(&args[1..]),
        Some("grid") => grid(&args[1..]),
        Some("walk") => walk(&args[1..]),
        _ => Err("usage: memmo-builder-testkit (-m MODE | build ...)".into()),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("memmo-builder-testkit: {e}");
            ExitCode::FAILURE
        }
    }
}
