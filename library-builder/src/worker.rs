//! The worker side: a loop that reads task lines from the builder and answers with frames.
//! The planner itself lives in the worker's Python process (see `memmo.worker`).

use crate::codec::{encode, TaskResult};
use crate::error::{io, BuildError, Result};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};

/// What a worker needs to build its planner (the first line it reads, as JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerConfig {
    /// Model preset.
    pub model: String,
    /// Scenario (`avoid`).
    pub scenario: String,
    /// Pole axis (x, y), base frame.
    pub pole: [f64; 2],
    /// Planner time budget per task (s); `None` for the model's default.
    pub time_limit: Option<f64>,
    /// Path simplification.
    pub simplify: String,
    /// Run seed.
    pub seed: u64,
    /// Largest task id of the run.
    pub max_task: u64,
    /// Start configuration `q`; `None` (or absent): half_sitting.
    #[serde(default)]
    pub start: Option<Vec<f64>>,
}

/// Plans one task.
pub trait TaskRunner {
    /// Runs task `id` with target `theta`; failures are results with a status, never errors.
    fn run(&mut self, id: u64, theta: [f64; 3]) -> TaskResult;
    /// Polled before each task: true stops the loop (e.g. Ctrl-C).
    fn should_stop(&mut self) -> bool {
        false
    }
}

/// One task line: `task <id> <x> <y> <z>`.
pub fn task_line(id: u64, theta: &[f64; 3]) -> String {
    format!("task {id} {:e} {:e} {:e}\n", theta[0], theta[1], theta[2])
}

fn parse_task(line: &str) -> Result<(u64, [f64; 3])> {
    let bad = || BuildError::Worker(format!("bad task line '{}'", line.trim()));
    let mut it = line.split_whitespace();
    if it.next() != Some("task") {
        return Err(bad());
    }
    let id: u64 = it.next().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
    let mut t = [0.0; 3];
    for v in t.iter_mut() {
        *v = it.next().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
    }
    Ok((id, t))
}

/// Reads task lines until EOF (or `exit`), runs them and writes one frame per task (flushed).
/// Returns the number of tasks run.
pub fn worker_loop(
    input: &mut dyn BufRead,
    output: &mut dyn Write,
    runner: &mut dyn TaskRunner,
) -> Result<usize> {
    let mut n = 0;
    let mut line = String::new();
    loop {
        line.clear();
        let k = input
            .read_line(&mut line)
            .map_err(|e| io("worker stdin", e))?;
        if k == 0 || line.trim() == "exit" {
            return Ok(n);
        }
        if line.trim().is_empty() {
            continue;
        }
        let (id, theta) = parse_task(&line)?;
        if runner.should_stop() {
            return Err(BuildError::Interrupted);
        }
        let r = runner.run(id, theta);
        output
            .write_all(&encode(&r))
            .map_err(|e| io("worker stdout", e))?;
        output.flush().map_err(|e| io("worker stdout", e))?;
        n += 1;
    }
}
