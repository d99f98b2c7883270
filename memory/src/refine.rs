//! The refinement OCP of a library and the solver that refines a warm start with it.
//!
//! A library's metadata names the OCP whose cost fills its `cost` column (`avoid`, thesis
//! Sec. 7.3) and its parameters; [`OcpSpec::from_meta`] rebuilds exactly that problem, and a
//! [`Refiner`] owns one instance of it with an FDDP solver, so a warm start can be refined by a
//! few iterations without building anything per query.
//!
//! Frames: a library's task key `theta` starts with the hand target expressed in the base frame
//! of the library's initial state (for the fixed-base arm that is the world), and its pole is
//! given in the same frame. The OCP works in the world frame, so both are mapped through the
//! base placement of the initial state. In a library whose tasks drew their pole in a range
//! (`obstacle.range`), the key is `(target, pole x, pole y)` and every query's refinement moves
//! the OCP's pole to the query's.

use crate::error::{MemoryError, Result};
use memmo_datasets::LibraryMeta;
use memmo_dynamics as md;
use memmo_dynamics::{Data, FrameIndex, Model, Preset};
use memmo_mpc::ocp::{avoid, AvoidParams, ManipulationOcp};
use memmo_mpc::residual::{ResidualCapsulePair, ResidualFrameTranslation, ResidualModel};
use memmo_mpc::SolverFDDP;
use memmo_scenario::{AvoidScenario, Obstacle, Pole, PoleRange};
use nalgebra::{DVector, Matrix3, Quaternion, UnitQuaternion, Vector3};
use std::sync::Arc;

/// Largest number of refinement iterations a request may ask for.
pub const MAX_REFINE_ITERS: usize = 1000;

/// Everything needed to build a library's refinement OCP.
#[derive(Clone, Debug)]
pub struct OcpSpec {
    /// Model preset of the library.
    pub preset: Preset,
    /// The loaded model (shared by every refiner).
    pub model: Arc<Model>,
    /// The `avoid` parameters (horizon, time step, weights and pole from the metadata).
    pub params: AvoidParams,
    /// The library's initial state (the OCP's regularisation reference and default `x0`).
    pub x0: DVector<f64>,
    /// Rotation of the task-key frame in the world.
    pub theta_rotation: Matrix3<f64>,
    /// Origin of the task-key frame in the world.
    pub theta_origin: Vector3<f64>,
    /// When the task keys carry the pole axis (entries 3 and 4): the pole's geometry in the
    /// task frame, whose axis each key moves.
    pub key_pole: Option<Pole>,
    /// The range the tasks drew their pole axis from (task frame), for a library over a range.
    pub pole_range: Option<PoleRange>,
}

/// Base placement of a configuration (identity for a fixed-base model).
fn base_placement(model: &Model, x0: &[f64]) -> Result<(Matrix3<f64>, Vector3<f64>)> {
    if !model.has_free_flyer() {
        return Ok((Matrix3::identity(), Vector3::zeros()));
    }
    let q = Quaternion::new(x0[6], x0[3], x0[4], x0[5]);
    if !(q.norm() - 1.0).abs().lt(&1e-6) {
        return Err(MemoryError::Unusable("the library's initial state has a non-unit base quaternion".into()));
    }
    let r = UnitQuaternion::from_quaternion(q).to_rotation_matrix().into_inner();
    Ok((r, Vector3::new(x0[0], x0[1], x0[2])))
}

impl OcpSpec {
    /// The refinement OCP of a library: `meta.ocp` must be `avoid`; the horizon and the time
    /// step come from the metadata, the weights from `meta.ocp_params` (a
    /// [`memmo_scenario::AvoidScenario`]: Table 7.1 where a key is absent, an unknown key is an
    /// error), the pole from `meta.obstacle` (a [`memmo_scenario::Obstacle`]); `x0` is the
    /// library's initial state.
    /// `model` overrides loading the preset (it must have the library's fingerprint unless
    /// `check_fingerprint` is false); `pole_override` moves the pole axis (task frame).
    pub fn from_meta(meta: &LibraryMeta, x0: &[f64], model: Option<Arc<Model>>, check_fingerprint: bool, pole_override: Option<[f64; 2]>) -> Result<Self> {
        if meta.ocp != "avoid" {
            return Err(MemoryError::Unusable(format!("the memory refines with the 'avoid' OCP; this library's OCP is '{}'", meta.ocp)));
        }
        let preset: Preset = meta.model.parse().map_err(|_| MemoryError::Unusable(format!("unknown model '{}' in the library metadata", meta.model)))?;
        if !matches!(preset, Preset::TalosArm6 | Preset::TalosWb22) {
            return Err(MemoryError::Unusable(format!("the avoid OCP supports talos-arm6 and talos-wb22, not {}", meta.model)));
        }
        let model = match model {
            Some(m) => m,
            None => Arc::new(md::load_preset(preset, None)?),
        };
        if check_fingerprint && !meta.model_hash.is_empty() {
            let ours = format!("{:016x}", model.fingerprint());
            if ours != meta.model_hash {
                return Err(MemoryError::Unusable(format!(
                    "the library was generated for another {} model (fingerprint {} in the file, {} here)",
                    meta.model, meta.model_hash, ours
                )));
            }
        }
        let nx = model.nq + model.nv;
        if meta.nx != nx || x0.len() != nx {
            return Err(MemoryError::Unusable(format!("state dimension {} in the library, {} in the model", meta.nx, nx)));
        }
        if meta.theta_dim < 3 {
            return Err(MemoryError::Unusable(format!("task keys must start with the 3-D hand target; theta_dim is {}", meta.theta_dim)));
        }
        let (theta_rotation, theta_origin) = base_placement(&model, x0)?;

        // The OCP's parameters and the pole, read with the scenario crate's types: a key the
        // builder did not write (or misspelt) is an error naming it, not a silently ignored value.
        let unusable = |e: memmo_scenario::ScenarioError| MemoryError::Unusable(e.to_string());
        let scenario = AvoidScenario::from_json(&meta.ocp_params).map_err(unusable)?;
        if scenario.horizon != meta.horizon || (scenario.dt - meta.dt).abs() > 1e-12 {
            return Err(MemoryError::Unusable(format!(
                "ocp_params has T = {}, dt = {} but the library's grid is T = {}, dt = {}",
                scenario.horizon, scenario.dt, meta.horizon, meta.dt
            )));
        }
        if let Some(feet) = &scenario.contacts {
            if !model.has_free_flyer() {
                return Err(MemoryError::Unusable(format!("ocp_params.contacts {feet:?} on a fixed-base model")));
            }
        }
        let mut p = if model.has_free_flyer() { AvoidParams::wb22() } else { AvoidParams::default() };
        p.set_scenario(&scenario);
        p.reach.model = Some(model.clone());
        p.reach.x0 = Some(x0.to_vec());
        let obstacle = Obstacle::from_json(&meta.obstacle).map_err(unusable)?;
        let mut pole =
            obstacle.as_pole().ok_or_else(|| MemoryError::Unusable(format!("the avoid OCP needs a pole obstacle; the metadata has {}", meta.obstacle)))?;
        let pole_range = obstacle.pole_range();
        let key_pole = match pole_range {
            Some(_) if meta.theta_dim != 5 => {
                return Err(MemoryError::Unusable(format!(
                    "the obstacle has a pole range, so the task keys are (target, pole x, pole y), but theta_dim is {}",
                    meta.theta_dim
                )))
            }
            Some(_) => Some(pole),
            None => None,
        };
        if let Some([x, y]) = pole_override {
            (pole.x, pole.y) = (x, y);
        }
        // task frame -> world, through the base placement of the initial state
        p.pole = pole.mapped(&theta_rotation, &theta_origin);
        Ok(Self { preset, model, params: p, x0: DVector::from_column_slice(x0), theta_rotation, theta_origin, key_pole, pole_range })
    }

    /// The pole of a task key in the world frame, when the library's keys carry it (`None`:
    /// the OCP keeps its pole).
    pub fn world_pole(&self, theta: &[f64]) -> Option<Pole> {
        match (self.key_pole, theta) {
            (Some(g), [_, _, _, x, y, ..]) => Some(Pole { x: *x, y: *y, ..g }.mapped(&self.theta_rotation, &self.theta_origin)),
            _ => None,
        }
    }

    /// The hand target in the world frame for a task key.
    pub fn world_target(&self, theta: &[f64]) -> [f64; 3] {
        let t = self.theta_rotation * Vector3::new(theta[0], theta[1], theta[2]) + self.theta_origin;
        [t.x, t.y, t.z]
    }

    /// The task key (first three components) of a world-frame hand position.
    pub fn theta_of_world(&self, p: &[f64; 3]) -> [f64; 3] {
        let t = self.theta_rotation.transpose() * (Vector3::new(p[0], p[1], p[2]) - self.theta_origin);
        [t.x, t.y, t.z]
    }

    /// A world pole axis `(x, y)` in the task frame (the frame of a key's pole entries).
    pub fn task_pole(&self, world: [f64; 2]) -> [f64; 2] {
        let t = self.theta_of_world(&[world[0], world[1], 0.0]);
        [t[0], t[1]]
    }
}

/// What a refinement produced.
#[derive(Clone, Debug)]
pub struct Refined {
    /// States (T + 1), `xs[0]` the requested initial state.
    pub xs: Vec<DVector<f64>>,
    /// Controls (T).
    pub us: Vec<DVector<f64>>,
    /// Cost of `(xs, us)` under the OCP.
    pub cost: f64,
    /// FDDP iterations performed (Crocoddyl's count).
    pub iterations: usize,
    /// Whether FDDP converged (feasible and stop < th_stop).
    pub converged: bool,
    /// Stopping criterion of the last iteration.
    pub stop: f64,
    /// Largest remaining gap.
    pub ffeas: f64,
}

/// One instance of the refinement OCP with its FDDP solver (not shared between threads).
pub struct Refiner {
    solver: SolverFDDP,
    hand: Arc<ResidualFrameTranslation>,
    collision: Option<Arc<ResidualCapsulePair>>,
    model: Arc<Model>,
    hand_frame: FrameIndex,
    pin: Data,
    u_ref: DVector<f64>,
    x0: DVector<f64>,
    xs: Vec<DVector<f64>>,
    us: Vec<DVector<f64>>,
}

impl std::fmt::Debug for Refiner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Refiner").field("horizon", &self.solver.horizon()).finish()
    }
}

impl Refiner {
    /// Builds the OCP of `spec` (target: the library's default until set).
    pub fn new(spec: &OcpSpec) -> Result<Self> {
        let ManipulationOcp { ocp, collision, hand, .. } = avoid(&spec.params)?;
        let hand_frame = spec.model.frame_id(&spec.params.reach.hand_frame)?;
        let solver = SolverFDDP::new(ocp.problem);
        Ok(Self {
            solver,
            hand,
            collision,
            hand_frame,
            pin: Data::new(&spec.model),
            model: spec.model.clone(),
            u_ref: ocp.u_ref,
            x0: ocp.x0,
            xs: ocp.xs,
            us: ocp.us,
        })
    }

    /// [`Refiner::new`] evaluating the knots on `threads` threads.
    pub fn with_threads(spec: &OcpSpec, threads: usize) -> Result<Self> {
        let mut r = Self::new(spec)?;
        if threads > 1 {
            r.solver.problem.set_nthreads(threads)?;
        }
        Ok(r)
    }

    /// Number of running knots.
    pub fn horizon(&self) -> usize {
        self.solver.horizon()
    }

    /// The solver (for its settings and last iterate).
    pub fn solver_mut(&mut self) -> &mut SolverFDDP {
        &mut self.solver
    }

    fn check_state(&self, x0: &[f64]) -> Result<()> {
        let nx = self.model.nq + self.model.nv;
        if x0.len() != nx {
            return Err(MemoryError::InvalidArgument(format!("x0 has {} entries, expected nx = {nx}", x0.len())));
        }
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(MemoryError::InvalidArgument(format!("x0[{i}] is not finite ({})", x0[i])));
        }
        if !md::is_normalized(&self.model, &x0[..self.model.nq], 1e-6) {
            return Err(MemoryError::InvalidArgument("x0: the configuration is not normalized (free-flyer quaternion)".into()));
        }
        Ok(())
    }

    fn set_problem(&mut self, target_world: [f64; 3], x0: Option<&[f64]>) -> Result<()> {
        if let Some(i) = target_world.iter().position(|v| !v.is_finite()) {
            return Err(MemoryError::InvalidArgument(format!("target[{i}] is not finite")));
        }
        let x0 = match x0 {
            Some(x) => {
                self.check_state(x)?;
                x
            }
            None => self.x0.as_slice(),
        };
        self.hand.set_reference(&target_world)?;
        self.solver.problem.set_x0(x0)?;
        Ok(())
    }

    fn load_warm_start(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<()> {
        let t = self.horizon();
        if xs.len() != t + 1 || us.len() != t {
            return Err(MemoryError::InvalidArgument(format!("warm start has {} states and {} controls, expected {} and {t}", xs.len(), us.len(), t + 1)));
        }
        for (dst, src) in self.xs.iter_mut().zip(xs).skip(1) {
            if dst.len() != src.len() {
                return Err(MemoryError::InvalidArgument("warm-start state of the wrong dimension".into()));
            }
            dst.copy_from(src);
        }
        for (dst, src) in self.us.iter_mut().zip(us) {
            if dst.len() != src.len() {
                return Err(MemoryError::InvalidArgument("warm-start control of the wrong dimension".into()));
            }
            dst.copy_from(src);
        }
        let x0 = self.solver.problem.x0().clone();
        self.xs[0].copy_from(&x0);
        Ok(())
    }

    fn run(&mut self, iters: usize) -> Result<Refined> {
        if iters > MAX_REFINE_ITERS {
            return Err(MemoryError::InvalidArgument(format!("refine_iters = {iters} exceeds {MAX_REFINE_ITERS}")));
        }
        let (xs, us) = (std::mem::take(&mut self.xs), std::mem::take(&mut self.us));
        let outcome = if iters == 0 {
            self.solver.problem.calc(&xs, &us).map(|cost| (false, cost, xs.clone(), us.clone(), 0, f64::NAN, f64::NAN))
        } else {
            self.solver.solve(Some(&xs), Some(&us), iters, false, None).map(|converged| {
                let s = &self.solver;
                (converged, s.cost, s.xs.clone(), s.us.clone(), s.iter, s.stop, s.ffeas)
            })
        };
        self.xs = xs;
        self.us = us;
        let (converged, cost, xs, us, iterations, stop, ffeas) = outcome?;
        if !cost.is_finite() {
            return Err(MemoryError::Ocp(memmo_mpc::MpcError::Diverged(format!("refinement diverged (cost {cost})"))));
        }
        Ok(Refined { xs, us, cost, iterations, converged, stop, ffeas })
    }

    /// Refines a warm start by `iters` FDDP iterations: `xs[0]` is replaced by `x0` (default:
    /// the library's initial state), the warm start is treated as infeasible (its gaps are
    /// closed by the forward pass). `iters = 0` only evaluates the cost of the warm start.
    pub fn refine(&mut self, target_world: [f64; 3], x0: Option<&[f64]>, xs: &[DVector<f64>], us: &[DVector<f64>], iters: usize) -> Result<Refined> {
        self.set_problem(target_world, x0)?;
        self.load_warm_start(xs, us)?;
        self.run(iters)
    }

    /// Solves from the static warm start of the thesis' baseline: `x0` repeated and the
    /// gravity (quasi-static) torque.
    pub fn solve_static(&mut self, target_world: [f64; 3], x0: Option<&[f64]>, iters: usize) -> Result<Refined> {
        self.set_problem(target_world, x0)?;
        let x0 = self.solver.problem.x0().clone();
        for x in self.xs.iter_mut() {
            x.copy_from(&x0);
        }
        for u in self.us.iter_mut() {
            u.copy_from(&self.u_ref);
        }
        self.run(iters)
    }

    /// Cost of `(xs, us)` (with `xs[0]` replaced by `x0`) under the OCP for a target.
    pub fn cost(&mut self, target_world: [f64; 3], x0: Option<&[f64]>, xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        Ok(self.refine(target_world, x0, xs, us, 0)?.cost)
    }

    /// Moves the OCP's pole (world frame; its radius must be the OCP's, which sets the collision
    /// cost's threshold). Every later refinement of this refiner sees it.
    pub fn set_pole(&mut self, pole: &Pole) -> Result<()> {
        let pair = self.collision.as_ref().ok_or_else(|| MemoryError::Unusable("the refinement OCP has no collision pair".into()))?;
        if (pole.radius - pair.capsule2().radius).abs() > 1e-12 {
            return Err(MemoryError::InvalidArgument(format!("the pole radius is {}, the OCP's {}", pole.radius, pair.capsule2().radius)));
        }
        pole.check().map_err(|e| MemoryError::InvalidArgument(e.to_string()))?;
        let (a, b) = pole.axis();
        pair.set_reference(&[a.x, a.y, a.z, b.x, b.y, b.z])?;
        Ok(())
    }

    /// The pole of the OCP (world frame): its axis and radius.
    pub fn pole_axis(&self) -> Option<([f64; 3], [f64; 3], f64)> {
        self.collision.as_ref().map(|c| {
            let k = c.capsule2();
            ([k.a.x, k.a.y, k.a.z], [k.b.x, k.b.y, k.b.z], k.radius)
        })
    }

    /// World position of the hand at a state.
    pub fn hand_position(&mut self, x: &[f64]) -> Result<[f64; 3]> {
        md::forward_kinematics(&self.model, &mut self.pin, &x[..self.model.nq])?;
        let p = md::update_frame_placement(&self.model, &mut self.pin, self.hand_frame)?.translation;
        Ok([p.x, p.y, p.z])
    }

    /// Smallest signed surface distance forearm-pole along a trajectory.
    pub fn min_clearance(&mut self, xs: &[DVector<f64>]) -> Result<f64> {
        let pair = self.collision.as_ref().ok_or_else(|| MemoryError::Unusable("the refinement OCP has no collision pair".into()))?;
        let mut best = f64::INFINITY;
        for x in xs {
            md::forward_kinematics(&self.model, &mut self.pin, &x.as_slice()[..self.model.nq])?;
            best = best.min(pair.distance(&self.pin));
        }
        Ok(best)
    }
}

/// Fills a library's `cost` column: the cost of each successful record's `(xs, us)` under the
/// library's OCP for the record's task key (the OCP is built on the first record).
pub struct CostEvaluator {
    meta: LibraryMeta,
    model: Option<Arc<Model>>,
    state: std::sync::Mutex<Option<(OcpSpec, Refiner)>>,
}

impl std::fmt::Debug for CostEvaluator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CostEvaluator").field("model", &self.meta.model).finish()
    }
}

impl CostEvaluator {
    /// An evaluator for the OCP described by `meta` (`model` overrides loading the preset).
    pub fn new(meta: LibraryMeta, model: Option<Arc<Model>>) -> Self {
        Self { meta, model, state: std::sync::Mutex::new(None) }
    }

    /// The cost of a successful record (`Ok(None)` for a failed one).
    pub fn cost(&self, record: &memmo_datasets::TrajectoryRecord) -> Result<Option<f64>> {
        let (Some(xs), Some(us)) = (&record.xs, &record.us) else { return Ok(None) };
        let mut guard = self.state.lock().map_err(|_| MemoryError::Unusable("cost evaluator poisoned by an earlier panic".into()))?;
        if guard.is_none() {
            let spec = OcpSpec::from_meta(&self.meta, &record.x0, self.model.clone(), true, None)?;
            let refiner = Refiner::new(&spec)?;
            *guard = Some((spec, refiner));
        }
        let Some((spec, refiner)) = guard.as_mut() else { return Ok(None) };
        if record.theta.len() < 3 {
            return Err(MemoryError::InvalidArgument("task key shorter than 3".into()));
        }
        let xs: Vec<DVector<f64>> = xs.iter().map(|x| DVector::from_column_slice(x)).collect();
        let us: Vec<DVector<f64>> = us.iter().map(|u| DVector::from_column_slice(u)).collect();
        let target = spec.world_target(&record.theta);
        if let Some(pole) = spec.world_pole(&record.theta) {
            refiner.set_pole(&pole)?;
        }
        refiner.cost(target, Some(&record.x0), &xs, &us).map(Some)
    }
}
