//! The worker side: a loop that reads task lines from the builder and answers with frames.
//! The planner itself lives in the worker's Python process (see `memmo.worker`).

use crate::codec::{encode, TaskResult};
use crate::error::{io, BuildError, Result};
use crate::tasks::Task;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};

/// What a worker needs to build its planner (the first line it reads, as JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerConfig {
    /// Model preset.
    pub model: String,
    /// Scenario (`avoid`).
    pub scenario: String,
    /// Pole axis (x, y), base frame (a task line may move it for its task).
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
    /// The planner's collision model: meshes, hulls or capsules (absent: capsules, the only
    /// model before the mesh one).
    #[serde(default = "crate::build::unrecorded_collision")]
    pub collision: String,
}

/// Plans one task.
pub trait TaskRunner {
    /// Runs task `id` (its target, and its pole when the task draws one); failures are results
    /// with a status, never errors.
    fn run(&mut self, id: u64, task: Task) -> TaskResult;
    /// Polled before each task: true stops the loop (e.g. Ctrl-C).
    fn should_stop(&mut self) -> bool {
        false
    }
}

/// One task line: `task <id> <x> <y> <z>`, then `<pole x> <pole y>` when the task draws its pole.
pub fn task_line(id: u64, task: &Task) -> String {
    let mut line = format!("task {id}");
    for v in task.key() {
        line.push_str(&format!(" {v:e}"));
    }
    line.push('\n');
    line
}

fn parse_task(line: &str) -> Result<(u64, Task)> {
    let bad = || BuildError::Worker(format!("bad task line '{}'", line.trim()));
    let mut it = line.split_whitespace();
    if it.next() != Some("task") {
        return Err(bad());
    }
    let id: u64 = it.next().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
    let v: Vec<f64> = it
        .map(|s| s.parse().map_err(|_| bad()))
        .collect::<Result<_>>()?;
    Ok((id, Task::from_key(&v).ok_or_else(bad)?))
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
        let (id, task) = parse_task(&line)?;
        if runner.should_stop() {
            return Err(BuildError::Interrupted);
        }
        let r = runner.run(id, task);
        output
            .write_all(&encode(&r))
            .map_err(|e| io("worker stdout", e))?;
        output.flush().map_err(|e| io("worker stdout", e))?;
        n += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_lines_round_trip_with_and_without_a_pole() {
        for task in [
            Task::at([0.6, 0.25, -0.1]),
            Task {
                target: [0.61, 0.2, 0.05],
                pole: Some([0.55, 0.31]),
            },
        ] {
            assert_eq!(parse_task(&task_line(17, &task)).unwrap(), (17, task));
        }
        for bad in [
            "task 1 0.1 0.2",
            "task 1 0.1 0.2 0.3 0.4",
            "task x 0 0 0",
            "job 1 0 0 0",
            "task 1 0 0 zero",
        ] {
            assert!(parse_task(bad).is_err(), "{bad}");
        }
    }
}
