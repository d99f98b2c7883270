//! The memory of motion (thesis Sec. 7.2): a K-D tree over a library's task keys and the
//! refinement of the nearest trajectories by a few FDDP iterations of the library's OCP.

use crate::error::{MemoryError, Result};
use crate::refine::{OcpSpec, Refined, Refiner, MAX_REFINE_ITERS};
use memmo_datasets::{Library, LibraryMeta, TaskIndex};
use memmo_dynamics::Model;
use nalgebra::DVector;
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::thread::ThreadId;
use std::time::Instant;

/// A stored warm start `(xs, us)`.
type Trajectory = (Vec<DVector<f64>>, Vec<DVector<f64>>);

/// Largest `k` a query may ask for.
pub const MAX_K: usize = 64;

/// Which of a row's trajectories the memory returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum StoredTrajectory {
    /// The optimised trajectory (`xs_opt`, `us_opt`: the plan solved to convergence offline)
    /// where the row has one, else its plan (rows not optimised, or whose optimisation failed).
    #[default]
    Optimized,
    /// The planned trajectory (`xs`, `us`: planner path, quasi-static torques).
    Planned,
}

impl StoredTrajectory {
    /// `"optimized"` or `"planned"`.
    pub fn name(self) -> &'static str {
        match self {
            StoredTrajectory::Optimized => "optimized",
            StoredTrajectory::Planned => "planned",
        }
    }
}

impl std::str::FromStr for StoredTrajectory {
    type Err = MemoryError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "optimized" | "optimised" => Ok(StoredTrajectory::Optimized),
            "planned" => Ok(StoredTrajectory::Planned),
            other => Err(MemoryError::InvalidArgument(format!("the stored trajectory is 'optimized' or 'planned', got '{other}'"))),
        }
    }
}

/// How a memory is opened.
#[derive(Clone, Debug, Default)]
pub struct MemoryOptions {
    /// Per-dimension scaling of the task keys (default 1 in every dimension).
    pub scaling: Option<Vec<f64>>,
    /// A model to use instead of loading the library's preset.
    pub model: Option<Arc<Model>>,
    /// Skip the check that the model has the library's fingerprint.
    pub skip_fingerprint_check: bool,
    /// Pole axis (x, y) in the task frame instead of the library's.
    pub pole: Option<[f64; 2]>,
    /// Threads of one refinement (knots evaluated in parallel, same results); 0 or 1:
    /// sequential. Each refiner of the pool owns `threads - 1` worker threads.
    pub threads: usize,
    /// Which stored trajectory warm-starts (default: the optimised one where there is one).
    pub trajectory: StoredTrajectory,
}

/// A query: the task key, the current state and how much refinement to do.
#[derive(Clone, Debug)]
pub struct Query {
    /// Task key (`theta_dim` entries; the first three are the hand target in the library's
    /// task frame, then, in a library over a pole range, the current pole axis `(x, y)`).
    pub target: Vec<f64>,
    /// Current state (default: the library's initial state).
    pub x0: Option<Vec<f64>>,
    /// Number of neighbours refined (the lowest refined cost wins).
    pub k: usize,
    /// FDDP iterations per neighbour (0: the neighbour's cost, unrefined).
    pub refine_iters: usize,
}

impl Query {
    /// A query for `target` with the thesis' settings (k = 1, two iterations).
    pub fn new(target: &[f64]) -> Self {
        Self { target: target.to_vec(), x0: None, k: 1, refine_iters: 2 }
    }
}

/// Where the time of a query went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// K-D tree lookup.
    pub lookup_s: f64,
    /// Refinement of the candidates.
    pub refine_s: f64,
    /// Whole query, including validation and copies.
    pub total_s: f64,
}

/// One refined neighbour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Task id in the library.
    pub id: u64,
    /// Distance of its key to the query (scaled space).
    pub distance: f64,
    /// Cost after refinement.
    pub cost: f64,
}

/// The memory's answer.
#[derive(Clone, Debug)]
pub struct QueryResult {
    /// The refined warm start (best candidate).
    pub refined: Refined,
    /// Its task id in the library.
    pub neighbour: u64,
    /// Distance of its key to the query.
    pub distance: f64,
    /// Every refined candidate, nearest first.
    pub candidates: Vec<Candidate>,
    /// Timing breakdown.
    pub timings: Timings,
}

/// A trajectory library loaded as a memory.
pub struct Memory {
    meta: LibraryMeta,
    index: TaskIndex,
    spec: OcpSpec,
    warm: Vec<Trajectory>,
    thetas: Vec<Vec<f64>>,
    position: HashMap<u64, usize>,
    /// Idle refiners, each with the thread that used it last.
    pool: Mutex<Vec<(ThreadId, Refiner)>>,
    threads: usize,
    trajectory: StoredTrajectory,
    optimized: usize,
}

impl std::fmt::Debug for Memory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Memory").field("model", &self.meta.model).field("trajectories", &self.warm.len()).finish()
    }
}

impl Memory {
    /// Opens a library file as a memory (validating it).
    pub fn open(path: impl AsRef<Path>, options: &MemoryOptions) -> Result<Self> {
        Self::from_library(Library::open(path, None)?, options)
    }

    /// A memory over a loaded library.
    pub fn from_library(library: Library, options: &MemoryOptions) -> Result<Self> {
        let Library { meta, records } = library;
        let first = records
            .iter()
            .find(|r| r.is_ok())
            .ok_or_else(|| MemoryError::Unusable(format!("the library has no successful trajectory ({} rows)", records.len())))?;
        let spec = OcpSpec::from_meta(&meta, &first.x0, options.model.clone(), !options.skip_fingerprint_check, options.pole)?;
        let mut warm = Vec::new();
        let mut ids = Vec::new();
        let mut thetas = Vec::new();
        let mut position = HashMap::new();
        let mut optimized = 0;
        let traj = |xs: &[Vec<f64>], us: &[Vec<f64>]| -> Trajectory {
            (xs.iter().map(|x| DVector::from_column_slice(x)).collect(), us.iter().map(|u| DVector::from_column_slice(u)).collect())
        };
        for r in records.iter().filter(|r| r.is_ok()) {
            let (Some(xs), Some(us)) = (&r.xs, &r.us) else { continue };
            let chosen = match (options.trajectory, r.optimized()) {
                (StoredTrajectory::Optimized, Some((xo, uo))) => {
                    optimized += 1;
                    traj(xo, uo)
                }
                _ => traj(xs, us),
            };
            position.insert(r.id, warm.len());
            ids.push(r.id);
            thetas.push(r.theta.clone());
            warm.push(chosen);
        }
        drop(records);
        let ones = vec![1.0; meta.theta_dim];
        let scaling = options.scaling.as_deref().unwrap_or(&ones);
        if scaling.len() != meta.theta_dim {
            return Err(MemoryError::InvalidArgument(format!("scaling has {} entries, the task keys {}", scaling.len(), meta.theta_dim)));
        }
        let index = TaskIndex::build(&thetas, &ids, scaling)?;
        let threads = options.threads.max(1);
        let first = Refiner::with_threads(&spec, threads)?;
        Ok(Self {
            meta,
            index,
            spec,
            warm,
            thetas,
            position,
            pool: Mutex::new(vec![(std::thread::current().id(), first)]),
            threads,
            trajectory: options.trajectory,
            optimized,
        })
    }

    /// The library's metadata.
    pub fn meta(&self) -> &LibraryMeta {
        &self.meta
    }

    /// The refinement OCP's definition.
    pub fn spec(&self) -> &OcpSpec {
        &self.spec
    }

    /// Number of trajectories in the memory (the library's successful rows).
    pub fn len(&self) -> usize {
        self.warm.len()
    }

    /// Which stored trajectory the memory returns.
    pub fn stored_trajectory(&self) -> StoredTrajectory {
        self.trajectory
    }

    /// Trajectories that are optimised ones (0 with [`StoredTrajectory::Planned`] or a library
    /// without optimisation; the others are plans).
    pub fn optimized_len(&self) -> usize {
        self.optimized
    }

    /// Whether the memory holds no trajectory.
    pub fn is_empty(&self) -> bool {
        self.warm.is_empty()
    }

    /// The stored warm start of a task.
    #[allow(clippy::type_complexity)]
    pub fn trajectory(&self, id: u64) -> Option<(&[DVector<f64>], &[DVector<f64>])> {
        self.position.get(&id).map(|&i| (self.warm[i].0.as_slice(), self.warm[i].1.as_slice()))
    }

    /// The task key of a task.
    pub fn theta(&self, id: u64) -> Option<&[f64]> {
        self.position.get(&id).map(|&i| self.thetas[i].as_slice())
    }

    /// The task key of a hand target (task frame) and, for a library whose keys carry the
    /// pole, the current pole axis `(x, y)` (task frame). A pole given to a library built for
    /// one pole, or none given to a library over a pole range, is an error.
    pub fn key(&self, target: &[f64], pole: Option<[f64; 2]>) -> Result<Vec<f64>> {
        let mut k = target.to_vec();
        match pole {
            Some(p) if self.keys_carry_pole() && target.len() == 3 => k.extend(p),
            Some(_) if !self.keys_carry_pole() => {
                return Err(MemoryError::InvalidArgument(format!(
                    "this library's task keys have no obstacle position (it was built for one pole, theta_dim {}): query without a pole",
                    self.meta.theta_dim
                )))
            }
            Some(_) => return Err(MemoryError::InvalidArgument(format!("with a pole, the target has 3 entries, got {}", target.len()))),
            None => {}
        }
        self.check_target(&k)?;
        Ok(k)
    }

    fn check_target(&self, target: &[f64]) -> Result<()> {
        if self.keys_carry_pole() && target.len() == 3 {
            return Err(MemoryError::InvalidArgument(
                "this library's task keys are (target x, y, z, pole x, y): the query needs the current pole position".into(),
            ));
        }
        if target.len() != self.meta.theta_dim {
            return Err(MemoryError::InvalidArgument(format!("target has {} entries, the library's task keys {}", target.len(), self.meta.theta_dim)));
        }
        if let Some(i) = target.iter().position(|v| !v.is_finite()) {
            return Err(MemoryError::InvalidArgument(format!("target[{i}] is not finite ({})", target[i])));
        }
        Ok(())
    }

    /// The `k` nearest task ids and distances (nearest first).
    pub fn nearest(&self, target: &[f64], k: usize) -> Result<Vec<(u64, f64)>> {
        self.check_target(target)?;
        if k == 0 || k > MAX_K {
            return Err(MemoryError::InvalidArgument(format!("k must be in 1..={MAX_K}, got {k}")));
        }
        Ok(if k == 1 { vec![self.index.nearest(target)?] } else { self.index.k_nearest(target, k)? })
    }

    /// Runs `f` with a refiner of this memory's OCP from the pool (one is built when every
    /// refiner is in use, and kept afterwards). A thread gets back the refiner it used last
    /// when it is idle, so that its knot data are still in that core's cache (a plain stack
    /// handed the server's two workers each other's refiners).
    pub fn with_refiner<R>(&self, f: impl FnOnce(&mut Refiner) -> Result<R>) -> Result<R> {
        let me = std::thread::current().id();
        let pooled = self.pool.lock().ok().and_then(|mut p| {
            let i = p.iter().rposition(|(t, _)| *t == me).or_else(|| p.len().checked_sub(1))?;
            Some(p.swap_remove(i).1)
        });
        let mut refiner = match pooled {
            Some(r) => r,
            None => Refiner::with_threads(&self.spec, self.threads)?,
        };
        let out = f(&mut refiner);
        if let Ok(mut p) = self.pool.lock() {
            p.push((me, refiner));
        }
        out
    }

    /// [`Memory::with_refiner`] for the task key `theta`: in a library whose keys carry the
    /// pole, the refiner's OCP has the key's pole while `f` runs and the memory's pole again
    /// afterwards (so a pooled refiner never keeps another query's pole).
    pub fn with_refiner_for<R>(&self, theta: &[f64], f: impl FnOnce(&mut Refiner) -> Result<R>) -> Result<R> {
        self.check_target(theta)?;
        match self.spec.world_pole(theta) {
            None => self.with_refiner(f),
            Some(pole) => self.with_refiner(|r| {
                r.set_pole(&pole)?;
                let out = f(r);
                r.set_pole(&self.spec.params.pole)?;
                out
            }),
        }
    }

    /// Whether the task keys carry the pole's axis (entries 3 and 4, task frame).
    pub fn keys_carry_pole(&self) -> bool {
        self.spec.key_pole.is_some()
    }

    /// Looks the target up and refines the `k` nearest trajectories; returns the one with the
    /// lowest refined cost. Safe to call from several threads (one refiner each).
    pub fn query(&self, q: &Query) -> Result<QueryResult> {
        let t0 = Instant::now();
        if q.refine_iters > MAX_REFINE_ITERS {
            return Err(MemoryError::InvalidArgument(format!("refine_iters = {} exceeds {MAX_REFINE_ITERS}", q.refine_iters)));
        }
        let neighbours = self.nearest(&q.target, q.k)?;
        let t1 = Instant::now();
        let world = self.spec.world_target(&q.target);
        let mut candidates = Vec::with_capacity(neighbours.len());
        let best = self.with_refiner_for(&q.target, |refiner| {
            let mut best: Option<(Refined, u64, f64)> = None;
            for &(id, distance) in &neighbours {
                let &i = self.position.get(&id).ok_or_else(|| MemoryError::Unusable(format!("index and library disagree on task {id}")))?;
                let (xs, us) = &self.warm[i];
                let r = refiner.refine(world, q.x0.as_deref(), xs, us, q.refine_iters)?;
                candidates.push(Candidate { id, distance, cost: r.cost });
                if best.as_ref().is_none_or(|b| r.cost < b.0.cost) {
                    best = Some((r, id, distance));
                }
            }
            Ok(best)
        })?;
        let t2 = Instant::now();
        let (refined, neighbour, distance) = best.ok_or_else(|| MemoryError::Unusable("no candidate".into()))?;
        let timings = Timings { lookup_s: (t1 - t0).as_secs_f64(), refine_s: (t2 - t1).as_secs_f64(), total_s: t0.elapsed().as_secs_f64() };
        Ok(QueryResult { refined, neighbour, distance, candidates, timings })
    }

    /// Cost of a stored trajectory (with `x0` as its initial state) under the OCP for a target.
    pub fn warm_start_cost(&self, id: u64, target: &[f64], x0: Option<&[f64]>) -> Result<f64> {
        self.check_target(target)?;
        let (xs, us) = self.trajectory(id).ok_or_else(|| MemoryError::InvalidArgument(format!("no trajectory with id {id}")))?;
        let world = self.spec.world_target(target);
        self.with_refiner_for(target, |r| r.cost(world, x0, xs, us))
    }
}
