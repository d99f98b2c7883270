//! The convergence-grid experiment of thesis Fig. 7.3 (`memmo grid`): the `avoid` OCP solved
//! for every target of a grid behind the pole, from the static warm start (`x0` repeated,
//! gravity torque) and from the memory's warm start (the nearest library trajectory, `x0`
//! replaced), recording iterations to convergence (capped), convergence, final cost, final
//! hand-target distance and minimum clearance.
//!
//! Files in the output folder: `grid.csv` and `grid.parquet` (one row per target and
//! method), `summary.json`, and while running `run.json` + `journal.csv` (finished solves; a
//! killed run resumes from them). The CLI adds `grid.png`.

use crate::build::FAULT_ENV;
use crate::error::{io, BuildError, Result};
use arrow_array::{
    ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use memmo_memory::{Memory, MemoryError, MemoryOptions, Query, Refined, Refiner, StoredTrajectory};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeMap;
use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// FDDP iterations of the memory's refinement (thesis Sec. 7.3.2).
pub const MEMORY_REFINE_ITERS: usize = 2;

/// The two warm starts compared by the grid.
pub const METHODS: [&str; 2] = ["static", "memory"];

/// Values of one grid axis: `n` evenly spaced values from `lo` to `hi` (`n = 1`: `lo`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// First value.
    pub lo: f64,
    /// Last value.
    pub hi: f64,
    /// Number of values (>= 1).
    pub n: usize,
}

impl Axis {
    /// Parses `V` (one value) or `LO:HI:N`.
    pub fn parse(s: &str) -> Result<Self> {
        let bad =
            || BuildError::InvalidArgument(format!("bad grid axis '{s}': use a value or LO:HI:N"));
        let parts: Vec<&str> = s.split(':').collect();
        let num = |t: &str| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(bad)
        };
        let a = match parts.as_slice() {
            [v] => {
                let v = num(v)?;
                Axis { lo: v, hi: v, n: 1 }
            }
            [lo, hi, n] => {
                let n: usize = n.trim().parse().map_err(|_| bad())?;
                Axis {
                    lo: num(lo)?,
                    hi: num(hi)?,
                    n,
                }
            }
            _ => return Err(bad()),
        };
        a.check()?;
        Ok(a)
    }

    fn check(&self) -> Result<()> {
        if self.n == 0
            || self.n > 10_000
            || !self.lo.is_finite()
            || !self.hi.is_finite()
            || self.hi < self.lo
        {
            return Err(BuildError::InvalidArgument(format!(
                "bad grid axis {}:{}:{} (need LO <= HI, 1 <= N <= 10000)",
                self.lo, self.hi, self.n
            )));
        }
        Ok(())
    }

    /// The `i`-th value.
    pub fn value(&self, i: usize) -> f64 {
        if self.n == 1 {
            self.lo
        } else {
            self.lo + (self.hi - self.lo) * i as f64 / (self.n - 1) as f64
        }
    }
}

/// Options of a grid run.
#[derive(Clone, Debug)]
pub struct GridOptions {
    /// The library of the memory.
    pub library: PathBuf,
    /// Pole axis (x, y) in the task frame; `None`: the library's pole.
    pub pole: Option<[f64; 2]>,
    /// Target x values.
    pub x: Axis,
    /// Target y values.
    pub y: Axis,
    /// Target z values.
    pub z: Axis,
    /// Iteration cap (100).
    pub max_iter: usize,
    /// Final hand-target distance (m) under which a converged solve counts as a success.
    pub reach_tol: f64,
    /// Neighbours tried by the memory (the lowest refined cost wins; 1 as in the thesis).
    pub k: usize,
    /// For a library whose keys carry the pole: the weight of the pole coordinates in the K-D
    /// tree's metric against the target's (scaling `[1, 1, 1, w, w]`; `None`: 1).
    pub pole_weight: Option<f64>,
    /// Output folder.
    pub out: PathBuf,
    /// Threads (default: all cores).
    pub threads: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
    /// Which stored trajectory the memory warm-starts with (default: the optimised one where
    /// the library has one).
    pub trajectory: StoredTrajectory,
}

impl GridOptions {
    /// The thesis' grid (x 0.65, y 0.1..0.5, z -0.2..0.2, 21 x 21, cap 100).
    pub fn new(library: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self {
            library: library.into(),
            pole: None,
            pole_weight: None,
            x: Axis {
                lo: 0.65,
                hi: 0.65,
                n: 1,
            },
            y: Axis {
                lo: 0.1,
                hi: 0.5,
                n: 21,
            },
            z: Axis {
                lo: -0.2,
                hi: 0.2,
                n: 21,
            },
            max_iter: 100,
            reach_tol: 0.05,
            k: 1,
            out: out.into(),
            threads: None,
            progress: false,
            trajectory: StoredTrajectory::Optimized,
        }
    }
}

/// One solve of the grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridRow {
    /// Target index (x fastest, then y, then z).
    pub target: usize,
    /// `static` or `memory`.
    pub method: String,
    /// Target (task frame).
    pub x: f64,
    /// Target y.
    pub y: f64,
    /// Target z.
    pub z: f64,
    /// Iterations to convergence (the cap when not converged).
    pub iterations: usize,
    /// FDDP converged within the cap.
    pub converged: bool,
    /// The thesis' criterion: converged within the cap, without collision.
    pub success: bool,
    /// Success with the final hand within `reach_tol` of the target.
    pub reached: bool,
    /// Final cost.
    pub cost: f64,
    /// Final hand-target distance (m).
    pub hand_distance: f64,
    /// Minimum signed clearance forearm-pole along the solution (m).
    pub min_clearance: f64,
    /// Whether the target is on the side of the pole opposite the initial hand position.
    pub far_side: bool,
    /// Library task used as warm start (memory only).
    pub neighbour: Option<u64>,
    /// Its key distance to the target (memory only).
    pub neighbour_distance: Option<f64>,
    /// Wall time of the solve (s).
    pub time_s: f64,
    /// Final hand position (task frame).
    pub hand: [f64; 3],
    /// The solution went around the pole: collision-free, with the final hand across the pole
    /// axis (along y) from the initial hand; on the far side, false means stuck in front of it.
    pub around: bool,
    /// Why the solve failed (diverged, solver error); the cell then counts as not converged
    /// with the cap as iterations and NaN measures.
    #[serde(default)]
    pub error: Option<String>,
}

/// Aggregates of one method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// Targets.
    pub n: usize,
    /// Fraction of successes (converged within the cap, no collision).
    pub success_rate: f64,
    /// Fraction of converged solves.
    pub converged_rate: f64,
    /// Mean iterations (capped solves count as the cap).
    pub mean_iterations: f64,
    /// Mean iterations on the near side.
    pub near_side_mean_iterations: f64,
    /// Mean iterations on the far side.
    pub far_side_mean_iterations: f64,
    /// Fraction of successes on the near side of the pole.
    pub near_side_success_rate: f64,
    /// Fraction of successes on the far side of the pole.
    pub far_side_success_rate: f64,
    /// Fraction of successes with the hand within `reach_tol` of the target.
    pub reached_rate: f64,
    /// Fraction of far-side targets whose solution went around the pole ([`GridRow::around`]).
    pub far_side_around_rate: f64,
    /// Mean final hand-target distance on the far side (m).
    pub far_side_mean_hand_distance: f64,
    /// Mean final cost.
    pub mean_cost: f64,
    /// Mean solve time (s).
    pub mean_time_s: f64,
    /// Cells whose solve failed ([`GridRow::error`]; not in the means of measured values).
    #[serde(default)]
    pub failed: usize,
}

/// The result of a grid run.
#[derive(Clone, Debug)]
pub struct GridReport {
    /// Rows sorted by target then method.
    pub rows: Vec<GridRow>,
    /// Per method (`static`, `memory`).
    pub summary: BTreeMap<String, MethodSummary>,
    /// Pole axis (x, y), task frame.
    pub pole: [f64; 2],
    /// Whether the library's task keys carry the pole (the memory was queried with it).
    pub pole_in_key: bool,
    /// Initial hand position, task frame.
    pub hand0: [f64; 3],
    /// Targets on the far side.
    pub n_far: usize,
    /// Targets on the near side.
    pub n_near: usize,
    /// Solves resumed from the journal.
    pub resumed: usize,
    /// Output folder.
    pub out: PathBuf,
    /// The memory's stored trajectory (`optimized` or `planned`).
    pub trajectory: StoredTrajectory,
    /// Of the memory's trajectories, how many are optimised ones.
    pub optimized_warm_starts: usize,
    /// The memory's trajectories.
    pub warm_starts: usize,
}

#[derive(Serialize, Deserialize, PartialEq, Debug)]
struct RunKey {
    library: String,
    library_created: String,
    library_rows: usize,
    pole: [f64; 2],
    x: Axis,
    y: Axis,
    z: Axis,
    max_iter: usize,
    reach_tol: f64,
    k: usize,
    /// Absent in the run folders of earlier versions (whose libraries had no pole keys).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pole_weight: Option<f64>,
    /// `"optimized"` or `"planned"` (absent in run folders of earlier versions, whose memory
    /// returned the plans).
    #[serde(default = "planned")]
    trajectory: String,
}

fn planned() -> String {
    StoredTrajectory::Planned.name().into()
}

/// Summarises rows of one method.
pub fn summarize(rows: &[&GridRow]) -> MethodSummary {
    let frac = |f: &dyn Fn(&GridRow) -> bool, sel: &dyn Fn(&GridRow) -> bool| {
        let n = rows.iter().filter(|r| sel(r)).count();
        if n == 0 {
            f64::NAN
        } else {
            rows.iter().filter(|r| sel(r) && f(r)).count() as f64 / n as f64
        }
    };
    let n = rows.len();
    let mean_of = |f: &dyn Fn(&GridRow) -> f64, sel: &dyn Fn(&GridRow) -> bool| {
        let m = rows.iter().filter(|r| sel(r)).count();
        if m == 0 {
            f64::NAN
        } else {
            rows.iter().filter(|r| sel(r)).map(|r| f(r)).sum::<f64>() / m as f64
        }
    };
    let mean = |f: &dyn Fn(&GridRow) -> f64| mean_of(f, &|_| true);
    // a failed solve has no cost or hand position: its NaNs would void the means
    let measured = |r: &GridRow| r.error.is_none();
    MethodSummary {
        n,
        success_rate: frac(&|r| r.success, &|_| true),
        converged_rate: frac(&|r| r.converged, &|_| true),
        mean_iterations: mean(&|r| r.iterations as f64),
        near_side_mean_iterations: mean_of(&|r| r.iterations as f64, &|r| !r.far_side),
        far_side_mean_iterations: mean_of(&|r| r.iterations as f64, &|r| r.far_side),
        near_side_success_rate: frac(&|r| r.success, &|r| !r.far_side),
        far_side_success_rate: frac(&|r| r.success, &|r| r.far_side),
        reached_rate: frac(&|r| r.reached, &|_| true),
        far_side_around_rate: frac(&|r| r.around, &|r| r.far_side),
        far_side_mean_hand_distance: mean_of(&|r| r.hand_distance, &|r| r.far_side && measured(r)),
        mean_cost: mean_of(&|r| r.cost, &measured),
        mean_time_s: mean(&|r| r.time_s),
        failed: rows.iter().filter(|r| !measured(r)).count(),
    }
}

fn csv_header() -> &'static str {
    "target,method,x,y,z,iterations,converged,success,reached,cost,hand_distance,min_clearance,far_side,neighbour,neighbour_distance,time_s,hand_x,hand_y,hand_z,around,error"
}

/// A failure reason as one CSV field: no separators, no line breaks, bounded.
fn csv_safe(why: &str) -> String {
    why.chars()
        .map(|c| {
            if c == ',' {
                ';'
            } else if c.is_control() {
                ' '
            } else {
                c
            }
        })
        .take(300)
        .collect()
}

fn csv_line(r: &GridRow) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.target,
        r.method,
        r.x,
        r.y,
        r.z,
        r.iterations,
        r.converged,
        r.success,
        r.reached,
        r.cost,
        r.hand_distance,
        r.min_clearance,
        r.far_side,
        r.neighbour.map(|v| v.to_string()).unwrap_or_default(),
        r.neighbour_distance
            .map(|v| v.to_string())
            .unwrap_or_default(),
        r.time_s,
        r.hand[0],
        r.hand[1],
        r.hand[2],
        r.around,
        r.error.as_deref().map(csv_safe).unwrap_or_default()
    )
}

fn parse_csv_line(line: &str) -> Option<GridRow> {
    let f: Vec<&str> = line.split(',').collect();
    // 20 fields: journals written before the error column
    if f.len() != 20 && f.len() != 21 {
        return None;
    }
    let opt_u = |s: &str| {
        if s.is_empty() {
            Some(None)
        } else {
            s.parse().ok().map(Some)
        }
    };
    let opt_f = |s: &str| {
        if s.is_empty() {
            Some(None)
        } else {
            s.parse().ok().map(Some)
        }
    };
    Some(GridRow {
        target: f[0].parse().ok()?,
        method: f[1].to_string(),
        x: f[2].parse().ok()?,
        y: f[3].parse().ok()?,
        z: f[4].parse().ok()?,
        iterations: f[5].parse().ok()?,
        converged: f[6].parse().ok()?,
        success: f[7].parse().ok()?,
        reached: f[8].parse().ok()?,
        cost: f[9].parse().ok()?,
        hand_distance: f[10].parse().ok()?,
        min_clearance: f[11].parse().ok()?,
        far_side: f[12].parse().ok()?,
        neighbour: opt_u(f[13])?,
        neighbour_distance: opt_f(f[14])?,
        time_s: f[15].parse().ok()?,
        hand: [
            f[16].parse().ok()?,
            f[17].parse().ok()?,
            f[18].parse().ok()?,
        ],
        around: f[19].parse().ok()?,
        error: f.get(20).filter(|e| !e.is_empty()).map(|e| e.to_string()),
    })
}

/// Longest line of a grid file (a row is ~300 bytes, its error at most 300 more).
pub const MAX_LINE: usize = 4096;

/// Reads a `grid.csv` (or the journal) back.
pub fn read_grid_csv(path: &Path) -> Result<Vec<GridRow>> {
    let f = std::fs::File::open(path).map_err(|e| io(path.display(), e))?;
    read_grid_rows(&mut std::io::BufReader::new(f)).map_err(|e| io(path.display(), e))
}

/// The rows of a grid file. A line that is not a row (cut by a kill, garbage, not UTF-8,
/// longer than [`MAX_LINE`]) is skipped, so its solve is redone: only a read error fails.
/// Memory stays within one line of [`MAX_LINE`] bytes plus the rows.
pub fn read_grid_rows(r: &mut dyn BufRead) -> std::io::Result<Vec<GridRow>> {
    let mut rows = Vec::new();
    let mut buf = Vec::with_capacity(512);
    loop {
        buf.clear();
        let k = Read::take(&mut *r, MAX_LINE as u64 + 1).read_until(b'\n', &mut buf)?;
        if k == 0 {
            return Ok(rows);
        }
        if buf.last() != Some(&b'\n') && buf.len() > MAX_LINE {
            skip_line(r)?;
            continue;
        }
        let Ok(line) = std::str::from_utf8(&buf) else {
            continue;
        };
        let line = line.trim_end_matches(['\n', '\r']);
        if line.starts_with("target,") || line.trim().is_empty() {
            continue;
        }
        if let Some(row) = parse_csv_line(line) {
            rows.push(row);
        }
    }
}

/// Consumes the rest of an overlong line without holding it.
fn skip_line(r: &mut dyn BufRead) -> std::io::Result<()> {
    loop {
        let (found, used) = {
            let b = r.fill_buf()?;
            if b.is_empty() {
                return Ok(());
            }
            match b.iter().position(|&c| c == b'\n') {
                Some(i) => (true, i + 1),
                None => (false, b.len()),
            }
        };
        r.consume(used);
        if found {
            return Ok(());
        }
    }
}

fn write_parquet(path: &Path, rows: &[GridRow]) -> Result<()> {
    let col_f = |f: &dyn Fn(&GridRow) -> f64| {
        Arc::new(Float64Array::from(rows.iter().map(f).collect::<Vec<_>>())) as ArrayRef
    };
    let col_b = |f: &dyn Fn(&GridRow) -> bool| {
        Arc::new(BooleanArray::from(rows.iter().map(f).collect::<Vec<_>>())) as ArrayRef
    };
    let batch = RecordBatch::try_from_iter(vec![
        (
            "target",
            Arc::new(UInt32Array::from(
                rows.iter().map(|r| r.target as u32).collect::<Vec<_>>(),
            )) as ArrayRef,
        ),
        (
            "method",
            Arc::new(StringArray::from(
                rows.iter().map(|r| r.method.as_str()).collect::<Vec<_>>(),
            )) as ArrayRef,
        ),
        ("x", col_f(&|r| r.x)),
        ("y", col_f(&|r| r.y)),
        ("z", col_f(&|r| r.z)),
        (
            "iterations",
            Arc::new(UInt32Array::from(
                rows.iter().map(|r| r.iterations as u32).collect::<Vec<_>>(),
            )) as ArrayRef,
        ),
        ("converged", col_b(&|r| r.converged)),
        ("success", col_b(&|r| r.success)),
        ("reached", col_b(&|r| r.reached)),
        ("cost", col_f(&|r| r.cost)),
        ("hand_distance", col_f(&|r| r.hand_distance)),
        ("min_clearance", col_f(&|r| r.min_clearance)),
        ("far_side", col_b(&|r| r.far_side)),
        (
            "neighbour",
            Arc::new(UInt64Array::from(
                rows.iter().map(|r| r.neighbour).collect::<Vec<_>>(),
            )) as ArrayRef,
        ),
        (
            "neighbour_distance",
            Arc::new(Float64Array::from(
                rows.iter()
                    .map(|r| r.neighbour_distance)
                    .collect::<Vec<_>>(),
            )) as ArrayRef,
        ),
        ("time_s", col_f(&|r| r.time_s)),
        ("hand_x", col_f(&|r| r.hand[0])),
        ("hand_y", col_f(&|r| r.hand[1])),
        ("hand_z", col_f(&|r| r.hand[2])),
        ("around", col_b(&|r| r.around)),
        (
            "error",
            Arc::new(StringArray::from(
                rows.iter().map(|r| r.error.as_deref()).collect::<Vec<_>>(),
            )) as ArrayRef,
        ),
    ])
    .map_err(|e| BuildError::InvalidArgument(format!("grid table: {e}")))?;
    let tmp = path.with_extension("parquet.tmp");
    let file = std::fs::File::create(&tmp).map_err(|e| io(tmp.display(), e))?;
    let mut w = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None)
        .map_err(|e| BuildError::InvalidArgument(format!("grid parquet: {e}")))?;
    w.write(&batch)
        .map_err(|e| BuildError::InvalidArgument(format!("grid parquet: {e}")))?;
    w.close()
        .map_err(|e| BuildError::InvalidArgument(format!("grid parquet: {e}")))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path.display(), e))
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).map_err(|e| io(tmp.display(), e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path.display(), e))
}

/// What is re-measured on a final solution.
struct Measured {
    /// Final hand position (task frame).
    hand: [f64; 3],
    hand_distance: f64,
    clearance: f64,
    /// Final hand across the pole axis from the initial hand.
    across: bool,
    /// The target is on the far side.
    far: bool,
    time_s: f64,
}

fn row_of(
    target: usize,
    method: &str,
    p: [f64; 3],
    r: &Refined,
    m: Measured,
    cap: usize,
    tol: f64,
) -> GridRow {
    let Measured {
        hand,
        hand_distance,
        clearance,
        across,
        far,
        time_s,
    } = m;
    let iterations = if r.converged {
        r.iterations.min(cap)
    } else {
        cap
    };
    GridRow {
        target,
        method: method.into(),
        x: p[0],
        y: p[1],
        z: p[2],
        iterations,
        converged: r.converged,
        success: r.converged && clearance >= 0.0,
        reached: r.converged && clearance >= 0.0 && hand_distance <= tol,
        cost: r.cost,
        hand_distance,
        min_clearance: clearance,
        far_side: far,
        neighbour: None,
        neighbour_distance: None,
        time_s,
        hand,
        around: across && clearance >= 0.0,
        error: None,
    }
}

/// The row of a solve that failed (diverged, solver error): not converged, the cap as
/// iterations, no measures, the reason kept.
fn failed_row(
    target: usize,
    method: &str,
    p: [f64; 3],
    far: bool,
    cap: usize,
    why: String,
    time_s: f64,
) -> GridRow {
    GridRow {
        target,
        method: method.into(),
        x: p[0],
        y: p[1],
        z: p[2],
        iterations: cap,
        converged: false,
        success: false,
        reached: false,
        cost: f64::NAN,
        hand_distance: f64::NAN,
        min_clearance: f64::NAN,
        far_side: far,
        neighbour: None,
        neighbour_distance: None,
        time_s,
        hand: [f64::NAN; 3],
        around: false,
        error: Some(csv_safe(&why)),
    }
}

/// Runs (or resumes) the grid and writes its files: the options are checked and the memory
/// opened, the targets laid out, an earlier run's journal taken up, the remaining cells solved
/// in parallel (each journalled as it ends, a failed solve as a failed cell) and summarised.
pub fn run_grid(opts: &GridOptions) -> Result<GridReport> {
    check_grid_options(opts)?;
    let g = GridSetup::open(opts)?;
    std::fs::create_dir_all(&opts.out).map_err(|e| io(opts.out.display(), e))?;
    let key = RunKey {
        library: opts.library.display().to_string(),
        library_created: g.memory.meta().created_utc.clone(),
        library_rows: g.memory.len(),
        pole: g.pole,
        x: opts.x,
        y: opts.y,
        z: opts.z,
        max_iter: opts.max_iter,
        reach_tol: opts.reach_tol,
        k: opts.k,
        pole_weight: opts.pole_weight,
        trajectory: opts.trajectory.name().into(),
    };
    let run_path = opts.out.join("run.json");
    let journal_path = opts.out.join("journal.csv");
    let mut done = resume_grid(&key, &run_path, &journal_path, g.targets.len())?;
    let resumed = done.len();
    let todo: Vec<(usize, &str)> = (0..g.targets.len())
        .flat_map(|i| METHODS.iter().map(move |m| (i, *m)))
        .filter(|(i, m)| !done.contains_key(&(*i, m.to_string())))
        .collect();

    let bar = grid_bar(opts.progress, 2 * g.targets.len(), resumed);
    let journal = Mutex::new(
        std::fs::OpenOptions::new()
            .append(true)
            .open(&journal_path)
            .map_err(|e| io(journal_path.display(), e))?,
    );
    let threads = opts
        .threads
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
        .max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| BuildError::Worker(format!("thread pool: {e}")))?;
    let fault = grid_fault()?;
    let journalled = std::sync::atomic::AtomicUsize::new(0);
    let solve = |(i, method): (usize, &str)| -> Result<GridRow> {
        let row = g.solve_cell(opts, i, method, &fault);
        // a poisoned lock (a panic while writing) still holds a usable file
        let mut f = journal.lock().unwrap_or_else(|e| e.into_inner());
        writeln!(f, "{}", csv_line(&row)).map_err(|e| io(journal_path.display(), e))?;
        let k = journalled.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        if fault.abort_after == Some(k) {
            eprintln!("{FAULT_ENV}: aborting after {k} journalled solves");
            std::process::abort();
        }
        drop(f);
        bar.inc(1);
        Ok(row)
    };
    let fresh: Vec<Result<GridRow>> = pool.install(|| todo.into_par_iter().map(solve).collect());
    bar.finish_and_clear();
    for r in fresh {
        let r = r?;
        done.insert((r.target, r.method.clone()), r);
    }
    let report = g.report(done, resumed, opts);
    write_outputs(&report, opts)?;
    let _ = std::fs::remove_file(&journal_path);
    let _ = std::fs::remove_file(&run_path);
    Ok(report)
}

/// The axes, the iteration cap, the reach tolerance and the pole override.
fn check_grid_options(opts: &GridOptions) -> Result<()> {
    for a in [&opts.x, &opts.y, &opts.z] {
        a.check()?;
    }
    if opts.max_iter == 0 || opts.max_iter > memmo_memory::MAX_REFINE_ITERS {
        return Err(BuildError::InvalidArgument(format!(
            "max_iter must be in 1..={}",
            memmo_memory::MAX_REFINE_ITERS
        )));
    }
    if !(opts.reach_tol.is_finite() && opts.reach_tol > 0.0) {
        return Err(BuildError::InvalidArgument(
            "reach_tol must be finite and > 0".into(),
        ));
    }
    if let Some(p) = opts.pole {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(BuildError::InvalidArgument(
                "pole position must be finite".into(),
            ));
        }
    }
    if let Some(w) = opts.pole_weight {
        if !(w.is_finite() && w > 0.0) {
            return Err(BuildError::InvalidArgument(format!(
                "--pole-weight must be finite and > 0, got {w}"
            )));
        }
    }
    Ok(())
}

/// The grid's memory and targets: the pole and the initial hand in the task frame, and which
/// targets lie on the far side of the pole.
struct GridSetup {
    memory: Memory,
    spec: memmo_memory::OcpSpec,
    /// The pole axis (task frame).
    pole: [f64; 2],
    /// Whether the library's task keys carry the pole: the memory is then queried with the
    /// grid's pole (the key `(target, pole)`).
    keyed: bool,
    /// The hand at the initial state (task frame).
    hand0: [f64; 3],
    /// The side of the pole (along y) the hand starts on.
    side0: f64,
    targets: Vec<[f64; 3]>,
    /// Across the pole's axis, along y, from the initial hand (targets on the axis line count
    /// as far: the pole is in the way).
    far: Vec<bool>,
}

impl GridSetup {
    fn open(opts: &GridOptions) -> Result<Self> {
        let memory_error = |source| BuildError::Memory {
            path: opts.library.clone(),
            source,
        };
        let memory = Memory::open(
            &opts.library,
            &MemoryOptions {
                pole: opts.pole,
                scaling: opts.pole_weight.map(|w| vec![1.0, 1.0, 1.0, w, w]),
                trajectory: opts.trajectory,
                ..MemoryOptions::default()
            },
        )
        .map_err(|e| match (opts.pole_weight, e) {
            (Some(_), MemoryError::InvalidArgument(m)) if m.starts_with("scaling has") => {
                BuildError::InvalidArgument(
                    "--pole-weight is for a library whose task keys carry the pole (built with --pole-range)".into(),
                )
            }
            (_, e) => memory_error(e),
        })?;
        let keyed = memory.keys_carry_pole();
        if memory.meta().theta_dim != 3 && !keyed {
            return Err(BuildError::InvalidArgument(format!(
                "the grid needs task keys of hand targets, or of hand targets and pole positions; this library's are {}-D",
                memory.meta().theta_dim
            )));
        }
        let spec = memory.spec().clone();
        let pole = opts
            .pole
            .unwrap_or_else(|| spec.task_pole([spec.params.pole.x, spec.params.pole.y]));
        let hand0_world = memory
            .with_refiner(|r| r.hand_position(spec.x0.as_slice()))
            .map_err(memory_error)?;
        let hand0 = spec.theta_of_world(&hand0_world);
        let side0 = (hand0[1] - pole[1]).signum();
        let mut targets = Vec::new();
        for iz in 0..opts.z.n {
            for iy in 0..opts.y.n {
                for ix in 0..opts.x.n {
                    targets.push([opts.x.value(ix), opts.y.value(iy), opts.z.value(iz)]);
                }
            }
        }
        let far = targets
            .iter()
            .map(|t| (t[1] - pole[1]).signum() != side0 || (t[1] - pole[1]).abs() < 1e-12)
            .collect();
        Ok(GridSetup {
            memory,
            spec,
            pole,
            keyed,
            hand0,
            side0,
            targets,
            far,
        })
    }

    /// One cell: the static start or the memory for target `i`, solved up to the cap; a solve
    /// that fails or panics is a failed cell with its reason.
    fn solve_cell(&self, opts: &GridOptions, i: usize, method: &str, fault: &GridFault) -> GridRow {
        let (cap, tol) = (opts.max_iter, opts.reach_tol);
        let (memory, spec) = (&self.memory, &self.spec);
        let p = self.targets[i];
        let world = spec.world_target(&p);
        let t0 = Instant::now();
        // The solve's outcome as a row: final hand distance and clearance re-measured.
        let finish = |r: &mut Refiner,
                      s: &Refined,
                      neighbour: Option<(u64, f64)>|
         -> memmo_memory::Result<GridRow> {
            let h = r.hand_position(s.xs[s.xs.len() - 1].as_slice())?;
            let c = r.min_clearance(&s.xs)?;
            let ht = spec.theta_of_world(&h);
            let across = (ht[1] - self.pole[1]).signum() != self.side0;
            let m = Measured {
                hand: ht,
                hand_distance: dist(&h, &world),
                clearance: c,
                across,
                far: self.far[i],
                time_s: t0.elapsed().as_secs_f64(),
            };
            let mut row = row_of(i, method, p, s, m, cap, tol);
            row.neighbour = neighbour.map(|n| n.0);
            row.neighbour_distance = neighbour.map(|n| n.1);
            Ok(row)
        };
        let panics = fault.panic == Some(i);
        // A solve that panics is a failed cell too: caught here, so that the other cells and
        // the journal go on. The refiner it panicked in is dropped while unwinding (the memory
        // only takes a refiner back when its closure returns), so the next solve of this
        // thread gets a new one and no half-updated solver state leaks into other cells.
        let attempt = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            if fault.diverge == Some(i) {
                Err(memmo_memory::MemoryError::InvalidArgument(format!(
                    "{FAULT_ENV}: injected divergence"
                )))
            } else if method == "static" {
                memory.with_refiner(|r| {
                    if panics {
                        panic!("{FAULT_ENV}: injected panic in the static solve");
                    }
                    let s = r.solve_static(world, None, cap)?;
                    finish(r, &s, None)
                })
            } else {
                let refine = MEMORY_REFINE_ITERS.min(cap);
                let mut key = p.to_vec();
                if self.keyed {
                    key.extend(self.pole);
                }
                let q = Query {
                    target: key,
                    x0: None,
                    k: opts.k,
                    refine_iters: refine,
                };
                memory.query(&q).and_then(|a| {
                    memory.with_refiner(|r| {
                        if panics {
                            panic!("{FAULT_ENV}: injected panic in the memory solve");
                        }
                        // The memory's answer (refined by 2 iterations), then the solver from it.
                        let mut s = a.refined.clone();
                        if !s.converged && cap > refine {
                            let more = r.refine(world, None, &s.xs, &s.us, cap - refine)?;
                            s = Refined {
                                iterations: refine + more.iterations,
                                ..more
                            };
                        }
                        finish(r, &s, Some((a.neighbour, a.distance)))
                    })
                })
            }
        }));
        let solved = match attempt {
            Ok(r) => r.map_err(|e| e.to_string()),
            Err(payload) => Err(format!("panicked: {}", panic_message(payload.as_ref()))),
        };
        // a failed solve is a result of the grid, journalled like the others (a resume does
        // not redo it)
        solved.unwrap_or_else(|why| {
            failed_row(
                i,
                method,
                p,
                self.far[i],
                cap,
                why,
                t0.elapsed().as_secs_f64(),
            )
        })
    }

    /// The rows in target and method order, with each method's summary.
    fn report(
        &self,
        done: BTreeMap<(usize, String), GridRow>,
        resumed: usize,
        opts: &GridOptions,
    ) -> GridReport {
        let mut rows: Vec<GridRow> = done.into_values().collect();
        rows.sort_by(|a, b| {
            a.target
                .cmp(&b.target)
                .then_with(|| method_rank(&a.method).cmp(&method_rank(&b.method)))
        });
        let mut summary = BTreeMap::new();
        for m in METHODS {
            let sel: Vec<&GridRow> = rows.iter().filter(|r| r.method == m).collect();
            summary.insert(m.to_string(), summarize(&sel));
        }
        let n_far = self.far.iter().filter(|f| **f).count();
        GridReport {
            rows,
            summary,
            pole: self.pole,
            pole_in_key: self.keyed,
            hand0: self.hand0,
            n_far,
            n_near: self.targets.len() - n_far,
            resumed,
            out: opts.out.clone(),
            trajectory: self.memory.stored_trajectory(),
            optimized_warm_starts: self.memory.optimized_len(),
            warm_starts: self.memory.len(),
        }
    }
}

/// The cells an earlier run of the same grid journalled (none, and a new journal, when the
/// run key differs or there is no journal).
fn resume_grid(
    key: &RunKey,
    run_path: &Path,
    journal_path: &Path,
    n_targets: usize,
) -> Result<BTreeMap<(usize, String), GridRow>> {
    let same_run = std::fs::read_to_string(run_path)
        .ok()
        .and_then(|s| serde_json::from_str::<RunKey>(&s).ok())
        .is_some_and(|k| k == *key);
    let mut done = BTreeMap::new();
    if same_run && journal_path.exists() {
        for r in read_grid_csv(journal_path)? {
            if r.target < n_targets && METHODS.contains(&r.method.as_str()) {
                done.insert((r.target, r.method.clone()), r);
            }
        }
    } else {
        let text = serde_json::to_string_pretty(key).map_err(|e| BuildError::Io(e.to_string()))?;
        write_atomic(run_path, &text)?;
        std::fs::write(journal_path, format!("{}\n", csv_header()))
            .map_err(|e| io(journal_path.display(), e))?;
    }
    Ok(done)
}

/// The progress bar of the grid's solves.
fn grid_bar(shown: bool, len: usize, resumed: usize) -> indicatif::ProgressBar {
    if !shown {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} solves ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_position(resumed as u64);
    b
}

/// Faults injected into the grid from `MEMMO_BUILDER_FAULT` (the crash tests' way to get
/// failing cells on demand), comma-separated: `grid-diverge:T` (every solve of target T fails
/// as a diverging solve does), `grid-panic:T` (every solve of target T panics inside its
/// solver), `grid-abort:K` (the process aborts, as a kill would, once K solves are
/// journalled). Other faults are the library build's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct GridFault {
    diverge: Option<usize>,
    panic: Option<usize>,
    abort_after: Option<usize>,
}

fn grid_fault() -> Result<GridFault> {
    let mut f = GridFault::default();
    let Ok(v) = std::env::var(FAULT_ENV) else {
        return Ok(f);
    };
    for part in v.split(',').filter(|p| p.starts_with("grid-")) {
        let bad = || BuildError::InvalidArgument(format!("{FAULT_ENV}: bad grid fault '{part}'"));
        let (name, k) = part.split_once(':').ok_or_else(bad)?;
        let k: usize = k.parse().map_err(|_| bad())?;
        match name {
            "grid-diverge" => f.diverge = Some(k),
            "grid-panic" => f.panic = Some(k),
            "grid-abort" if k >= 1 => f.abort_after = Some(k),
            _ => return Err(bad()),
        }
    }
    Ok(f)
}

/// The message of a caught panic (a `&str` or `String` payload; anything else is named).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".into()
    }
}

fn method_rank(m: &str) -> usize {
    METHODS
        .iter()
        .position(|x| *x == m)
        .unwrap_or(METHODS.len())
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn json_f(x: f64) -> serde_json::Value {
    if x.is_finite() {
        json!(x)
    } else {
        serde_json::Value::Null
    }
}

fn write_outputs(r: &GridReport, opts: &GridOptions) -> Result<()> {
    let mut csv = String::with_capacity(r.rows.len() * 128);
    csv.push_str(csv_header());
    csv.push('\n');
    for row in &r.rows {
        csv.push_str(&csv_line(row));
        csv.push('\n');
    }
    write_atomic(&r.out.join("grid.csv"), &csv)?;
    write_parquet(&r.out.join("grid.parquet"), &r.rows)?;
    let mut s = serde_json::Map::new();
    for (m, v) in &r.summary {
        s.insert(
            m.clone(),
            json!({
                "n": v.n,
                "success_rate": json_f(v.success_rate),
                "converged_rate": json_f(v.converged_rate),
                "mean_iterations": json_f(v.mean_iterations),
                "near_side_mean_iterations": json_f(v.near_side_mean_iterations),
                "far_side_mean_iterations": json_f(v.far_side_mean_iterations),
                "near_side_success_rate": json_f(v.near_side_success_rate),
                "far_side_success_rate": json_f(v.far_side_success_rate),
                "reached_rate": json_f(v.reached_rate),
                "far_side_around_rate": json_f(v.far_side_around_rate),
                "far_side_mean_hand_distance": json_f(v.far_side_mean_hand_distance),
                "mean_cost": json_f(v.mean_cost),
                "mean_time_s": json_f(v.mean_time_s),
                "failed": v.failed,
            }),
        );
    }
    s.insert(
        "grid".into(),
        json!({
            "library": opts.library.display().to_string(),
            "x": [opts.x.lo, opts.x.hi, opts.x.n], "y": [opts.y.lo, opts.y.hi, opts.y.n], "z": [opts.z.lo, opts.z.hi, opts.z.n],
            "max_iter": opts.max_iter, "reach_tol": opts.reach_tol, "k": opts.k, "pole_weight": opts.pole_weight,
            "pole_in_key": r.pole_in_key,
            "memory_trajectory": r.trajectory.name(), "optimized_warm_starts": r.optimized_warm_starts, "warm_starts": r.warm_starts,
            "pole": r.pole, "hand0": r.hand0, "n_near": r.n_near, "n_far": r.n_far,
            "success": "converged within max_iter without collision (the thesis' criterion: more than max_iter iterations = not solved)",
            "reached": "success with the final hand-target distance <= reach_tol",
            "memory": "k nearest library trajectories refined by 2 FDDP iterations (x0 replaced), the cheapest continued up to max_iter in total",
            "far_side": "target y on the other side of the pole axis than the initial hand (or on it)",
            "around": "collision-free solution whose final hand is across the pole axis (y) from the initial hand; on the far side, not around = stuck in front of the pole",
        }),
    );
    let text = serde_json::to_string_pretty(&serde_json::Value::Object(s))
        .map_err(|e| BuildError::InvalidArgument(e.to_string()))?;
    write_atomic(&r.out.join("summary.json"), &text)
}

/// The summary table printed by `memmo grid`.
pub fn summary_table(r: &GridReport) -> String {
    let mut out = format!(
        "grid: {} targets ({} near side, {} far side of the pole at ({:.3}, {:.3}); hand starts at ({:.3}, {:.3}, {:.3}))\n",
        r.n_near + r.n_far,
        r.n_near,
        r.n_far,
        r.pole[0],
        r.pole[1],
        r.hand0[0],
        r.hand0[1],
        r.hand0[2]
    );
    out.push_str(&format!(
        "{:<8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>10} {:>10} {:>9} {:>9}\n",
        "method",
        "success",
        "near succ",
        "far succ",
        "mean iter",
        "near iter",
        "far iter",
        "reached",
        "far around",
        "far dist",
        "mean cost",
        "mean time"
    ));
    let pct = |x: f64| {
        if x.is_finite() {
            format!("{:.1}%", 100.0 * x)
        } else {
            "-".into()
        }
    };
    for m in METHODS {
        if let Some(s) = r.summary.get(m) {
            out.push_str(&format!(
                "{:<8} {:>8} {:>9} {:>9} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>10} {:>9.3}m {:>9.2} {:>8.3}s\n",
                m,
                pct(s.success_rate),
                pct(s.near_side_success_rate),
                pct(s.far_side_success_rate),
                s.mean_iterations,
                s.near_side_mean_iterations,
                s.far_side_mean_iterations,
                pct(s.reached_rate),
                pct(s.far_side_around_rate),
                s.far_side_mean_hand_distance,
                s.mean_cost,
                s.mean_time_s
            ));
        }
    }
    out.push_str(&format!(
        "memory: the {} trajectories ({} of {} optimised)\n",
        r.trajectory.name(),
        r.optimized_warm_starts,
        r.warm_starts
    ));
    let failed: usize = r.summary.values().map(|s| s.failed).sum();
    if failed > 0 {
        out.push_str(&format!(
            "{failed} solves failed (their reason is in the error column)\n"
        ));
    }
    if r.resumed > 0 {
        out.push_str(&format!(
            "resumed {} solves from an interrupted run\n",
            r.resumed
        ));
    }
    out.push_str(&format!(
        "written: {}/{{grid.csv, grid.parquet, summary.json}}\n",
        r.out.display()
    ));
    out
}
