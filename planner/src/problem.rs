//! The reaching problems of the memory of motion, in pure Rust: validity, the constraint of
//! the free-flyer model and its projection, goal sampling (IK), and post-processing (time
//! parametrisation on the OCP grid, quasi-static torques, clearance). The OMPL driver
//! ([`crate::ompl`]) calls these from the callbacks OMPL makes.

use crate::collision::{CollisionData, CollisionModel, CollisionOptions, Hit, Pole};
use crate::error::{PlannerError, Result};
use memmo_dynamics as md;
use memmo_dynamics::spatial::{exp3, jexp3, jlog6, log3, log6, Mat3, Vec3};
use memmo_dynamics::{Data, FrameIndex, Model, Preset, ReferenceFrame, RobotFiles, SE3};
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use std::sync::Arc;

/// OCP grid: T intervals of DT seconds.
pub const T_STEPS: usize = 100;
/// OCP time step (s).
pub const DT: f64 = 0.01;
/// The hand frame.
pub const HAND_FRAME: &str = "gripper_left_joint";
/// The sole frames.
pub const FEET: [&str; 2] = ["left_sole_link", "right_sole_link"];

/// Parameters of a reaching problem (every choice is a parameter).
#[derive(Clone, Debug)]
pub struct ProblemOptions {
    /// The pole, or `None` for no obstacle.
    pub pole: Option<Pole>,
    /// Collision options (margins, forearm capsule, self-collision).
    pub collision: CollisionOptions,
    /// Tolerance on the hand position of a goal (m).
    pub goal_tolerance: f64,
    /// Number of goal configurations given to the planner.
    pub n_goals: usize,
    /// IK seeds (arm6) or goal projection attempts (wb22).
    pub goal_tries: usize,
    /// IK / Newton iterations per seed.
    pub goal_iters: usize,
    /// IK damping.
    pub ik_damping: f64,
    /// Planner time budget per task (s).
    pub time_limit: f64,
    /// OMPL validity checking resolution (fraction of the space extent, arm6).
    pub resolution: f64,
    /// ProjectedStateSpace delta (wb22).
    pub delta: f64,
    /// Path simplification: "rope", "partial", "full" or "none".
    pub simplify: String,
    /// Tolerance of the projection onto the feet constraint (planner states).
    pub constraint_tolerance: f64,
    /// Tolerance of the projection of the stored (dense) states.
    pub dense_tolerance: f64,
    /// Half-size in x of the CoM support box around the feet centre (wb22).
    pub support_half_x: f64,
    /// Outward margin in y of the CoM support box beyond the sole centres (wb22).
    pub support_out_y: f64,
    /// Spacing (rad or planning-space units) of the extra dense re-check between stored states.
    pub recheck_step: f64,
    /// Plans made again for a task whose path the dense re-check refused (0 or 1: each plan of
    /// a task has its own part of the task's OMPL seeds).
    pub dense_retries: usize,
    /// Start configuration `q` (the model's `nq` values); `None`: `half_sitting`. Targets and
    /// the sole references stay in the `half_sitting` frames whatever the start.
    pub start: Option<Vec<f64>>,
    /// How far the free-flyer base may move below its start in x, y, z (m, wb22): far enough
    /// forward, sideways and down for a crouching reach.
    pub base_box_below: [f64; 3],
    /// How far the base may move above its start in x, y, z (m, wb22); the soles on the floor
    /// leave little room upwards.
    pub base_box_above: [f64; 3],
    /// Bound of the base's rotation coordinates (rad, wb22).
    pub base_rotation_box: f64,
}

/// OMPL's path simplification after a plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Simplify {
    /// `ropeShortcutPath`.
    Rope,
    /// `reduceVertices` then `partialShortcutPath`.
    Partial,
    /// `simplifyMax`.
    Full,
    /// The raw path.
    None,
}

impl std::str::FromStr for Simplify {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "rope" => Ok(Simplify::Rope),
            "partial" => Ok(Simplify::Partial),
            "full" => Ok(Simplify::Full),
            "none" => Ok(Simplify::None),
            other => Err(PlannerError::InvalidArgument(format!("simplify must be rope, partial, full or none, got '{other}'"))),
        }
    }
}

impl std::fmt::Display for Simplify {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Simplify::Rope => "rope",
            Simplify::Partial => "partial",
            Simplify::Full => "full",
            Simplify::None => "none",
        })
    }
}

impl ProblemOptions {
    /// Defaults of a preset (arm6: 2 s per plan, wb22: 10 s).
    pub fn for_preset(preset: Preset) -> Self {
        let wb = preset == Preset::TalosWb22;
        ProblemOptions {
            pole: Some(Pole::default()),
            collision: CollisionOptions::default(),
            goal_tolerance: 1e-4,
            n_goals: 3,
            goal_tries: if wb { 60 } else { 32 },
            goal_iters: if wb { 60 } else { 100 },
            ik_damping: 1e-3,
            time_limit: if wb { 10.0 } else { 2.0 },
            resolution: 0.005,
            delta: 0.2,
            simplify: "rope".into(),
            constraint_tolerance: 1e-4,
            dense_tolerance: 1e-8,
            support_half_x: 0.07,
            support_out_y: 0.05,
            recheck_step: 0.01,
            dense_retries: 1,
            start: None,
            base_box_below: [0.2, 0.2, 0.35],
            base_box_above: [0.2, 0.2, 0.05],
            base_rotation_box: 0.5,
        }
    }
}

/// Why post-processing refused a planned path: the check a stored state (or the motion to it
/// from the previous one) failed, and the knot. Its string form, `dense_invalid:<check>@<knot>`,
/// is the library's failure reason.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseInvalid {
    /// The failed check.
    pub check: DenseCheck,
    /// The knot of the stored trajectory.
    pub knot: usize,
}

/// How a task ended. [`std::fmt::Display`] gives the library's status string (`ok`,
/// `ik_failed`, `plan_timeout`, `dense_invalid:<check>@<knot>`, `error:ompl:<message>`): the
/// string form exists only there, at the file format's edge.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanStatus {
    /// A trajectory was produced.
    Ok,
    /// The goal sampler found no goal configuration (its reason, e.g. `ik_failed`).
    NoGoal(&'static str),
    /// No exact solution within the time budget.
    PlanTimeout,
    /// The path failed a dense post-processing check.
    DenseInvalid(DenseInvalid),
    /// OMPL raised (the first line of its message).
    Ompl(String),
}

impl PlanStatus {
    /// True for [`PlanStatus::Ok`].
    pub fn is_ok(&self) -> bool {
        matches!(self, PlanStatus::Ok)
    }
}

impl std::fmt::Display for PlanStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlanStatus::Ok => f.write_str("ok"),
            PlanStatus::NoGoal(why) => f.write_str(why),
            PlanStatus::PlanTimeout => f.write_str("plan_timeout"),
            PlanStatus::DenseInvalid(d) => write!(f, "{d}"),
            PlanStatus::Ompl(e) => write!(f, "error:ompl:{e}"),
        }
    }
}

/// A check of post-processing.
#[derive(Clone, Debug, PartialEq)]
pub enum DenseCheck {
    /// The projection onto the soles' constraint did not converge (wb22).
    Projection,
    /// The soles moved from their placements beyond the tolerance (wb22).
    Feet,
    /// The state is not valid.
    Rejected(Reject),
}

impl std::fmt::Display for DenseInvalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = match &self.check {
            DenseCheck::Projection => "projection",
            DenseCheck::Feet => "feet",
            DenseCheck::Rejected(r) => r.name(),
        };
        write!(f, "dense_invalid:{what}@{}", self.knot)
    }
}

/// Why a configuration is not valid.
#[derive(Clone, Debug, PartialEq)]
pub enum Reject {
    /// Outside the planning box / joint limits.
    Limits,
    /// CoM outside the support polygon.
    Com,
    /// A collision.
    Collision(Hit),
}

impl Reject {
    /// Short name used in failure reasons.
    pub fn name(&self) -> &'static str {
        match self {
            Reject::Limits => "limits",
            Reject::Com => "com",
            Reject::Collision(Hit::Pole(_)) => "collision",
            Reject::Collision(Hit::SelfPair(..)) => "self_collision",
        }
    }
}

/// Mutable workspace of a problem (one per thread / callback object).
#[derive(Clone, Debug)]
pub struct Workspace {
    /// Dynamics data.
    pub data: Data,
    /// World capsules.
    pub cd: CollisionData,
    q: DVector<f64>,
    j6: DMatrix<f64>,
    jv: DMatrix<f64>,
    /// Number of validity checks.
    pub n_valid: u64,
    /// Number of projections.
    pub n_project: u64,
    /// Number of constraint function evaluations.
    pub n_f: u64,
    /// Number of constraint Jacobian evaluations.
    pub n_j: u64,
}

/// Statistics and result of a post-processed path.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    /// States x_t = (q_t, v_t), T+1 rows of nx.
    pub xs: Vec<Vec<f64>>,
    /// Quasi-static torques, T rows of nu.
    pub us: Vec<Vec<f64>>,
    /// Minimum clearance to the pole over the stored states (capsule model).
    pub min_clearance: f64,
    /// Largest |base row| of the quasi-static torques (free flyer; 0 otherwise).
    pub base_residual: f64,
    /// Largest sole residual |log6| over the stored states (free flyer; 0 otherwise).
    pub foot_residual: f64,
}

/// Which model the problem is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Fixed base, the planning space is q (6).
    Arm6,
    /// Free flyer with both soles fixed; the planning space is the ambient R^28.
    Wb22,
}

/// A reaching problem: model, collision model, and everything the callbacks need.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The preset.
    pub preset: Preset,
    /// Model kind.
    pub kind: Kind,
    /// The model.
    pub model: Arc<Model>,
    /// Capsule collision model (pole included).
    pub collision: CollisionModel,
    /// Options.
    pub opts: ProblemOptions,
    /// `opts.simplify`, parsed (a misspelt value is an error, never a silent "none").
    pub simplify: Simplify,
    /// Hand frame.
    pub hand: FrameIndex,
    /// Sole frames.
    pub feet: Vec<FrameIndex>,
    /// Sole reference placements (half_sitting).
    pub feet_ref: Vec<SE3>,
    feet_ref_inv: Vec<SE3>,
    /// Base placement at half_sitting (the frame of the targets).
    pub base0: SE3,
    /// half_sitting (the first IK seed).
    pub q0: DVector<f64>,
    /// The start configuration (`opts.start`, normalised, else half_sitting).
    pub q_start: DVector<f64>,
    /// Planning coordinates of the start.
    pub x0: Vec<f64>,
    /// Planning box, lower bounds.
    pub lo: Vec<f64>,
    /// Planning box, upper bounds.
    pub hi: Vec<f64>,
    /// CoM support box (x0, x1, y0, y1) (wb22).
    pub com_box: [f64; 4],
    /// CoM reference xy (feet centre).
    pub com_ref: [f64; 2],
    total_mass: f64,
}

/// Checks the scalar options; returns the parsed simplification.
fn check_options(opts: &ProblemOptions) -> Result<Simplify> {
    if !(opts.time_limit > 0.0 && opts.time_limit.is_finite()) {
        return Err(PlannerError::InvalidArgument(format!("time limit must be positive, got {}", opts.time_limit)));
    }
    if opts.dense_retries > 1 {
        return Err(PlannerError::InvalidArgument(format!("dense_retries is 0 or 1, got {}", opts.dense_retries)));
    }
    if opts.n_goals == 0 || opts.goal_tries == 0 {
        return Err(PlannerError::InvalidArgument("n_goals and goal_tries must be positive".into()));
    }
    let finite_nonneg = |v: &[f64]| v.iter().all(|x| x.is_finite() && *x >= 0.0);
    if !(finite_nonneg(&opts.base_box_below) && finite_nonneg(&opts.base_box_above) && finite_nonneg(&[opts.base_rotation_box])) {
        return Err(PlannerError::InvalidArgument(format!(
            "the base planning box must be finite and >= 0, got below {:?}, above {:?}, rotation {}",
            opts.base_box_below, opts.base_box_above, opts.base_rotation_box
        )));
    }
    opts.simplify.parse()
}

/// The start configuration: `start` normalised and checked, else `half_sitting`.
fn start_configuration(preset: Preset, model: &Model, start: Option<&[f64]>) -> Result<DVector<f64>> {
    let Some(q) = start else {
        return Ok(model.reference_configuration("half_sitting")?.clone());
    };
    if q.len() != model.nq {
        return Err(PlannerError::InvalidArgument(format!("start configuration has {} values, {} expects nq = {}", q.len(), preset.name(), model.nq)));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(PlannerError::InvalidArgument(format!("start configuration value {i} is not finite ({})", q[i])));
    }
    let mut q = DVector::from_column_slice(q);
    md::normalize(model, q.as_mut_slice())?;
    Ok(q)
}

/// Planning coordinates of the start and the planning box: the joint limits, and for the
/// free flyer the base box of the options around the start (translation) and the rotation box
/// (the rotation coordinates of [`q_to_x`]).
fn planning_box(kind: Kind, model: &Model, start: &DVector<f64>, opts: &ProblemOptions) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    match kind {
        Kind::Arm6 => (start.as_slice().to_vec(), model.lower_position_limit.as_slice().to_vec(), model.upper_position_limit.as_slice().to_vec()),
        Kind::Wb22 => {
            let x0 = q_to_x(start.as_slice());
            let mut lo = vec![0.0; model.nv];
            let mut hi = vec![0.0; model.nv];
            for k in 0..3 {
                lo[k] = x0[k] - opts.base_box_below[k];
                hi[k] = x0[k] + opts.base_box_above[k];
                lo[3 + k] = -opts.base_rotation_box;
                hi[3 + k] = opts.base_rotation_box;
            }
            for k in 6..model.nv {
                lo[k] = model.lower_position_limit[k + 1];
                hi[k] = model.upper_position_limit[k + 1];
            }
            (x0, lo, hi)
        }
    }
}

/// The CoM support box `(x0, x1, y0, y1)` and its centre (wb22; unbounded for arm6).
fn support_box(kind: Kind, feet_ref: &[SE3], opts: &ProblemOptions) -> ([f64; 4], [f64; 2]) {
    if kind != Kind::Wb22 {
        return ([f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY], [0.0, 0.0]);
    }
    let pl = feet_ref[0].translation;
    let pr = feet_ref[1].translation;
    let c = [0.5 * (pl.x + pr.x), 0.5 * (pl.y + pr.y)];
    ([c[0] - opts.support_half_x, c[0] + opts.support_half_x, pr.y - opts.support_out_y, pl.y + opts.support_out_y], c)
}

/// Dimension of the planning space.
pub fn planning_dim(kind: Kind, model: &Model) -> usize {
    match kind {
        Kind::Arm6 => model.nq,
        Kind::Wb22 => model.nv,
    }
}

impl Problem {
    /// Builds the problem of a preset (`talos-arm6` or `talos-wb22`).
    pub fn new(preset: Preset, files: Option<&RobotFiles>, opts: ProblemOptions) -> Result<Self> {
        let kind = match preset {
            Preset::TalosArm6 => Kind::Arm6,
            Preset::TalosWb22 => Kind::Wb22,
            other => return Err(PlannerError::UnsupportedModel(format!("{} (use talos-arm6 or talos-wb22)", other.name()))),
        };
        let files = match files {
            Some(f) => f.clone(),
            None => RobotFiles::find_talos()?,
        };
        let model = Arc::new(md::load_preset(preset, Some(&files))?);
        Self::with_model(preset, kind, model, &files, opts)
    }

    fn with_model(preset: Preset, kind: Kind, model: Arc<Model>, files: &RobotFiles, opts: ProblemOptions) -> Result<Self> {
        let simplify = check_options(&opts)?;
        let q0 = model.reference_configuration("half_sitting")?.clone();
        let mut data = Data::new(&model);
        md::frames_forward_kinematics(&model, &mut data, q0.as_slice())?;
        let start = start_configuration(preset, &model, opts.start.as_deref())?;
        let base0 = if model.has_free_flyer() { data.o_mi[1] } else { SE3::identity() };
        let hand = model.frame_id(HAND_FRAME)?;
        let feet: Vec<FrameIndex> = if kind == Kind::Wb22 { FEET.iter().map(|f| model.frame_id(f)).collect::<md::Result<_>>()? } else { vec![] };
        let feet_ref: Vec<SE3> = feet.iter().map(|&f| data.o_mf[f]).collect();
        let feet_ref_inv = feet_ref.iter().map(|m| m.inverse()).collect();
        let pole = opts.pole.map(|p| (p, base0));
        let collision = CollisionModel::talos(&model, files, pole, &opts.collision)?;
        let (x0, lo, hi) = planning_box(kind, &model, &start, &opts);
        let (com_box, com_ref) = support_box(kind, &feet_ref, &opts);
        let total_mass = model.total_mass();
        let p = Problem {
            preset,
            kind,
            model,
            collision,
            opts,
            simplify,
            hand,
            feet,
            feet_ref,
            feet_ref_inv,
            base0,
            q0,
            q_start: start,
            x0,
            lo,
            hi,
            com_box,
            com_ref,
            total_mass,
        };
        p.check_start()?;
        Ok(p)
    }

    /// This problem with the pole's axis moved to `(x, y)` (task frame; the height, radius and
    /// length stay). `Ok(None)` when the start configuration collides with that pole (the task
    /// cannot be planned); an error for a problem without a pole or a non-finite position.
    pub fn with_pole_axis(&self, x: f64, y: f64) -> Result<Option<Problem>> {
        let Some(pole) = self.opts.pole else {
            return Err(PlannerError::InvalidArgument("this problem has no pole to move".into()));
        };
        let pole = Pole { x, y, ..pole };
        pole.check().map_err(|e| PlannerError::InvalidArgument(e.to_string()))?;
        let mut p = self.clone();
        p.opts.pole = Some(pole);
        p.collision.set_pole(Some(pole.capsule(&self.base0)))?;
        let mut ws = p.workspace();
        Ok(p.reject_x(&mut ws, &p.x0).is_none().then_some(p))
    }

    /// The start must be valid, and on the sole constraint for wb22.
    fn check_start(&self) -> Result<()> {
        let mut ws = self.workspace();
        let what = if self.opts.start.is_some() { "the start configuration" } else { "half_sitting" };
        if let Some(r) = self.reject_x(&mut ws, &self.x0) {
            return Err(PlannerError::InvalidArgument(format!("{what} is not valid ({})", self.describe(&r))));
        }
        if self.kind == Kind::Wb22 {
            let d = self.constraint_distance(&mut ws, &self.x0)?;
            if d > self.opts.constraint_tolerance {
                return Err(PlannerError::InvalidArgument(format!(
                    "{what} does not keep the soles at their half_sitting placements (constraint residual {d:.2e})"
                )));
            }
        }
        Ok(())
    }

    /// A fresh workspace.
    pub fn workspace(&self) -> Workspace {
        let nv = self.model.nv;
        Workspace {
            data: Data::new(&self.model),
            cd: self.collision.create_data(),
            q: DVector::zeros(self.model.nq),
            j6: DMatrix::zeros(6, nv),
            jv: DMatrix::zeros(12 + 5, nv),
            n_valid: 0,
            n_project: 0,
            n_f: 0,
            n_j: 0,
        }
    }

    /// Dimension of the planning space (6 for arm6, 28 for wb22).
    pub fn dim(&self) -> usize {
        planning_dim(self.kind, &self.model)
    }

    /// Co-dimension of the constraint (0 for arm6, 12 for wb22).
    pub fn codim(&self) -> usize {
        if self.kind == Kind::Wb22 {
            12
        } else {
            0
        }
    }

    /// State dimension nx = nq + nv.
    pub fn nx(&self) -> usize {
        self.model.nq + self.model.nv
    }

    /// Control dimension.
    pub fn nu(&self) -> usize {
        if self.model.has_free_flyer() {
            self.model.nv - 6
        } else {
            self.model.nv
        }
    }

    /// The target in the world frame from theta (base frame at half_sitting).
    pub fn target_world(&self, theta: &[f64; 3]) -> Vec3 {
        self.base0.act_point(&Vec3::new(theta[0], theta[1], theta[2]))
    }

    /// Configuration from planning coordinates.
    pub fn x_to_q(&self, x: &[f64], q: &mut [f64]) {
        match self.kind {
            Kind::Arm6 => q.copy_from_slice(x),
            Kind::Wb22 => x_to_q_into(x, q),
        }
    }

    /// Planning coordinates from a configuration.
    pub fn q_to_x(&self, q: &[f64]) -> Vec<f64> {
        match self.kind {
            Kind::Arm6 => q.to_vec(),
            Kind::Wb22 => q_to_x(q),
        }
    }

    /// True when x is inside the planning box (with slack).
    pub fn in_bounds(&self, x: &[f64], slack: f64) -> bool {
        x.iter().zip(self.lo.iter().zip(&self.hi)).all(|(v, (l, h))| *v >= l - slack && *v <= h + slack)
    }

    fn com_from_placements(&self, data: &Data) -> Vec3 {
        let mut c = Vec3::zeros();
        for i in 1..self.model.njoints() {
            let y = &self.model.inertias[i];
            c += data.o_mi[i].act_point(&y.lever) * y.mass;
        }
        c / self.total_mass
    }

    /// Why the configuration `q` is invalid (CoM and collisions; not the box), or `None`.
    pub fn reject_q(&self, ws: &mut Workspace, q: &[f64]) -> Option<Reject> {
        ws.n_valid += 1;
        if md::forward_kinematics(&self.model, &mut ws.data, q).is_err() {
            return Some(Reject::Limits);
        }
        if self.kind == Kind::Wb22 {
            let c = self.com_from_placements(&ws.data);
            let b = &self.com_box;
            if !(c.x > b[0] && c.x < b[1] && c.y > b[2] && c.y < b[3]) {
                return Some(Reject::Com);
            }
        }
        self.collision.update(&ws.data, &mut ws.cd);
        self.collision.first_hit(&ws.cd).map(Reject::Collision)
    }

    /// Why the planning state `x` is invalid (box, CoM, collisions), or `None`.
    pub fn reject_x(&self, ws: &mut Workspace, x: &[f64]) -> Option<Reject> {
        if x.len() != self.dim() || !x.iter().all(|v| v.is_finite()) || !self.in_bounds(x, 0.0) {
            return Some(Reject::Limits);
        }
        let mut q = std::mem::replace(&mut ws.q, DVector::zeros(0));
        self.x_to_q(x, q.as_mut_slice());
        let r = self.reject_q(ws, q.as_slice());
        ws.q = q;
        r
    }

    /// As [`Problem::reject_x`], with the collision test delegated to `collides` (an external
    /// backend given the world capsules).
    pub fn reject_x_with(&self, ws: &mut Workspace, x: &[f64], collides: &mut dyn FnMut(&CollisionData) -> bool) -> Option<Reject> {
        if x.len() != self.dim() || !x.iter().all(|v| v.is_finite()) || !self.in_bounds(x, 0.0) {
            return Some(Reject::Limits);
        }
        let mut q = std::mem::replace(&mut ws.q, DVector::zeros(0));
        self.x_to_q(x, q.as_mut_slice());
        ws.n_valid += 1;
        let fk = md::forward_kinematics(&self.model, &mut ws.data, q.as_slice());
        ws.q = q;
        if fk.is_err() {
            return Some(Reject::Limits);
        }
        if self.kind == Kind::Wb22 {
            let c = self.com_from_placements(&ws.data);
            let b = &self.com_box;
            if !(c.x > b[0] && c.x < b[1] && c.y > b[2] && c.y < b[3]) {
                return Some(Reject::Com);
            }
        }
        self.collision.update(&ws.data, &mut ws.cd);
        if collides(&ws.cd) {
            Some(Reject::Collision(Hit::Pole(usize::MAX)))
        } else {
            None
        }
    }

    /// The validity callback.
    #[inline]
    pub fn is_valid(&self, ws: &mut Workspace, x: &[f64]) -> bool {
        self.reject_x(ws, x).is_none()
    }

    /// Description of a rejection.
    pub fn describe(&self, r: &Reject) -> String {
        match r {
            Reject::Collision(h) => format!("collision {}", self.collision.describe(h)),
            other => other.name().to_string(),
        }
    }

    // ------------------------------------------------------------------ wb22 constraint

    /// Sole constraint f(x) (12) of the free-flyer model; `out` has length 12.
    pub fn constraint_f(&self, ws: &mut Workspace, x: &[f64], out: &mut [f64]) -> Result<()> {
        ws.n_f += 1;
        self.check_x(x)?;
        let mut q = std::mem::replace(&mut ws.q, DVector::zeros(0));
        x_to_q_into(x, q.as_mut_slice());
        let r = md::forward_kinematics(&self.model, &mut ws.data, q.as_slice());
        ws.q = q;
        r?;
        for (k, &f) in self.feet.iter().enumerate() {
            let m = md::update_frame_placement(&self.model, &mut ws.data, f)?;
            let l = log6(&self.feet_ref_inv[k].mul(&m));
            out[6 * k..6 * k + 3].copy_from_slice(l.linear.as_slice());
            out[6 * k + 3..6 * k + 6].copy_from_slice(l.angular.as_slice());
        }
        Ok(())
    }

    fn check_x(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.dim() {
            return Err(PlannerError::InvalidArgument(format!("state has length {}, expected {}", x.len(), self.dim())));
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(PlannerError::InvalidArgument("state has non-finite entries".into()));
        }
        Ok(())
    }

    /// Rows `rows` of the augmented constraint Jacobian in Pinocchio's tangent space, into
    /// `ws.jv`: soles (12, Jlog6 J_LOCAL), then with `hand` the hand position (3, LWA) and
    /// the CoM xy (2). Joint Jacobians must be computed.
    fn tangent_jacobian(&self, ws: &mut Workspace, q: &[f64], hand: bool) -> Result<()> {
        md::compute_joint_jacobians(&self.model, &mut ws.data, q)?;
        for (k, &f) in self.feet.iter().enumerate() {
            let m = md::update_frame_placement(&self.model, &mut ws.data, f)?;
            md::frame_jacobian(&self.model, &ws.data, f, ReferenceFrame::Local, &mut ws.j6)?;
            let jl = jlog6(&self.feet_ref_inv[k].mul(&m));
            let blk = jl * ws.j6.fixed_rows::<6>(0);
            ws.jv.rows_mut(6 * k, 6).copy_from(&blk);
        }
        if hand {
            md::update_frame_placement(&self.model, &mut ws.data, self.hand)?;
            md::frame_jacobian(&self.model, &ws.data, self.hand, ReferenceFrame::LocalWorldAligned, &mut ws.j6)?;
            let top = ws.j6.rows(0, 3).into_owned();
            ws.jv.rows_mut(12, 3).copy_from(&top);
            md::jacobian_center_of_mass(&self.model, &mut ws.data, q)?;
            let jc = ws.data.jcom.rows(0, 2).into_owned();
            ws.jv.rows_mut(15, 2).copy_from(&jc);
        }
        Ok(())
    }

    /// Maps tangent-space rows to the ambient coordinates [p, r, joints]: base linear velocity
    /// = R(r)^T dp, base angular velocity = Jexp3(r) dr.
    fn ambient_jacobian(&self, jv: &DMatrix<f64>, rows: usize, x: &[f64], out: &mut DMatrix<f64>) {
        let r = Vec3::new(x[3], x[4], x[5]);
        let rt = exp3(&r).transpose();
        let je = jexp3(&r);
        let n = self.model.nv;
        for i in 0..rows {
            for c in 0..3 {
                let mut a = 0.0;
                let mut b = 0.0;
                for k in 0..3 {
                    a += jv[(i, k)] * rt[(k, c)];
                    b += jv[(i, 3 + k)] * je[(k, c)];
                }
                out[(i, c)] = a;
                out[(i, 3 + c)] = b;
            }
            for c in 6..n {
                out[(i, c)] = jv[(i, c)];
            }
        }
    }

    /// Jacobian (12 x 28) of [`Problem::constraint_f`] w.r.t. the ambient coordinates.
    pub fn constraint_jacobian(&self, ws: &mut Workspace, x: &[f64], out: &mut DMatrix<f64>) -> Result<()> {
        ws.n_j += 1;
        self.check_x(x)?;
        if out.nrows() != 12 || out.ncols() != self.dim() {
            return Err(PlannerError::InvalidArgument(format!("jacobian must be 12 x {}", self.dim())));
        }
        let mut q = std::mem::replace(&mut ws.q, DVector::zeros(0));
        x_to_q_into(x, q.as_mut_slice());
        let r = self.tangent_jacobian(ws, q.as_slice(), false);
        ws.q = q;
        r?;
        let jv = std::mem::replace(&mut ws.jv, DMatrix::zeros(0, 0));
        self.ambient_jacobian(&jv, 12, x, out);
        ws.jv = jv;
        Ok(())
    }

    /// Augmented residual for the goal: soles (12), hand - target (3), CoM xy - feet centre (2).
    fn goal_residual(&self, ws: &mut Workspace, x: &[f64], target: &Vec3, f: &mut [f64]) -> Result<()> {
        self.constraint_f(ws, x, &mut f[..12])?;
        let mh = md::update_frame_placement(&self.model, &mut ws.data, self.hand)?;
        let d = mh.translation - target;
        f[12..15].copy_from_slice(d.as_slice());
        let c = self.com_from_placements(&ws.data);
        f[15] = c.x - self.com_ref[0];
        f[16] = c.y - self.com_ref[1];
        Ok(())
    }

    /// Newton projection of x onto the sole constraint (min-norm steps); returns true when
    /// |f|_inf... |f|_2 <= tol within `iters` iterations. Bounds are not enforced (as OMPL's).
    pub fn project(&self, ws: &mut Workspace, x: &mut [f64], tol: f64, iters: usize) -> Result<bool> {
        ws.n_project += 1;
        let n = self.dim();
        let mut f = [0.0; 12];
        let mut j = DMatrix::zeros(12, n);
        for _ in 0..=iters {
            self.constraint_f(ws, x, &mut f)?;
            let nf = f.iter().map(|v| v * v).sum::<f64>().sqrt();
            if nf <= tol {
                return Ok(true);
            }
            if !nf.is_finite() {
                return Ok(false);
            }
            self.constraint_jacobian(ws, x, &mut j)?;
            let Some(dx) = min_norm_step(&j, &f, 1e-12) else {
                return Ok(false);
            };
            for k in 0..n {
                x[k] -= dx[k];
            }
        }
        self.constraint_f(ws, x, &mut f)?;
        Ok(f.iter().map(|v| v * v).sum::<f64>().sqrt() <= tol)
    }

    /// Norm of the constraint residual.
    pub fn constraint_distance(&self, ws: &mut Workspace, x: &[f64]) -> Result<f64> {
        let mut f = [0.0; 12];
        self.constraint_f(ws, x, &mut f)?;
        Ok(f.iter().map(|v| v * v).sum::<f64>().sqrt())
    }

    // ------------------------------------------------------------------ goals

    /// Goal configurations (planning coordinates) for a target in the world frame, and the
    /// failure reason when there is none: `ik_failed` / `goal_in_collision` (arm6),
    /// `goal_projection_failed` (wb22).
    pub fn goals<R: Rng>(&self, ws: &mut Workspace, target: &Vec3, rng: &mut R) -> Result<(Vec<Vec<f64>>, Option<&'static str>)> {
        match self.kind {
            Kind::Arm6 => self.goals_arm6(ws, target, rng),
            Kind::Wb22 => self.goals_wb22(ws, target, rng),
        }
    }

    /// Damped-least-squares position IK of the hand from `q` (clipped to the limits).
    pub fn ik_arm6(&self, ws: &mut Workspace, target: &Vec3, q: &mut [f64]) -> Result<bool> {
        let o = &self.opts;
        let lam = o.ik_damping;
        for _ in 0..o.goal_iters {
            md::compute_frame_jacobian(&self.model, &mut ws.data, q, self.hand, ReferenceFrame::LocalWorldAligned, &mut ws.j6)?;
            let m = md::update_frame_placement(&self.model, &mut ws.data, self.hand)?;
            let err = m.translation - target;
            if err.norm() < o.goal_tolerance {
                return Ok(true);
            }
            let j = ws.j6.rows(0, 3);
            let mut a = j * j.transpose();
            for k in 0..3 {
                a[(k, k)] += lam;
            }
            let a3 = nalgebra::Matrix3::from_fn(|r, c| a[(r, c)]);
            let Some(inv) = a3.try_inverse() else {
                return Ok(false);
            };
            let y = inv * err;
            let dq = j.transpose() * y;
            for k in 0..q.len() {
                q[k] = (q[k] - dq[k]).clamp(self.lo[k], self.hi[k]);
            }
        }
        md::frames_forward_kinematics(&self.model, &mut ws.data, q)?;
        Ok((ws.data.o_mf[self.hand].translation - target).norm() < o.goal_tolerance)
    }

    fn goals_arm6<R: Rng>(&self, ws: &mut Workspace, target: &Vec3, rng: &mut R) -> Result<(Vec<Vec<f64>>, Option<&'static str>)> {
        let mut goals = Vec::new();
        let mut converged = 0;
        for k in 0..self.opts.goal_tries {
            let mut q: Vec<f64> =
                if k == 0 { self.q0.as_slice().to_vec() } else { (0..self.lo.len()).map(|i| rng.random_range(self.lo[i]..=self.hi[i])).collect() };
            if self.ik_arm6(ws, target, &mut q)? {
                converged += 1;
                if self.reject_x(ws, &q).is_none() {
                    goals.push(q);
                    if goals.len() >= self.opts.n_goals {
                        break;
                    }
                }
            }
        }
        let why = if goals.is_empty() { Some(if converged > 0 { "goal_in_collision" } else { "ik_failed" }) } else { None };
        Ok((goals, why))
    }

    fn goals_wb22<R: Rng>(&self, ws: &mut Workspace, target: &Vec3, rng: &mut R) -> Result<(Vec<Vec<f64>>, Option<&'static str>)> {
        let n = self.dim();
        let shrink = 0.03;
        let lo_s: Vec<f64> = (0..n).map(|k| self.lo[k] + shrink * (self.hi[k] - self.lo[k])).collect();
        let hi_s: Vec<f64> = (0..n).map(|k| self.hi[k] - shrink * (self.hi[k] - self.lo[k])).collect();
        let mut f = [0.0; 17];
        let mut jt = DMatrix::zeros(17, n);
        let mut goals = Vec::new();
        let mut tries = 0;
        let mut q = DVector::zeros(self.model.nq);
        while goals.len() < self.opts.n_goals && tries < self.opts.goal_tries {
            tries += 1;
            let mut x: Vec<f64> = (0..n)
                .map(|k| {
                    let s = if k < 6 { 0.02 } else { 0.6 };
                    let g: f64 = gaussian(rng);
                    (self.x0[k] + s * g).clamp(lo_s[k], hi_s[k])
                })
                .collect();
            for _ in 0..self.opts.goal_iters {
                self.goal_residual(ws, &x, target, &mut f)?;
                if f.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
                    break;
                }
                x_to_q_into(&x, q.as_mut_slice());
                self.tangent_jacobian(ws, q.as_slice(), true)?;
                let jv = std::mem::replace(&mut ws.jv, DMatrix::zeros(0, 0));
                self.ambient_jacobian(&jv, 17, &x, &mut jt);
                ws.jv = jv;
                let Some(dx) = min_norm_step(&jt, &f, 1e-10) else {
                    break;
                };
                for k in 0..n {
                    x[k] = (x[k] - dx[k]).clamp(lo_s[k], hi_s[k]);
                }
            }
            // finish on the goal manifold, then on the sole constraint with OMPL's tolerance
            self.goal_residual(ws, &x, target, &mut f)?;
            let hand_err = (f[12] * f[12] + f[13] * f[13] + f[14] * f[14]).sqrt();
            if hand_err > self.opts.goal_tolerance.max(1e-3) {
                continue;
            }
            if !self.project(ws, &mut x, self.opts.dense_tolerance.max(1e-10), 50)? {
                continue;
            }
            if !self.in_bounds(&x, 0.0) {
                continue;
            }
            let mh = {
                x_to_q_into(&x, q.as_mut_slice());
                md::frames_forward_kinematics(&self.model, &mut ws.data, q.as_slice())?;
                ws.data.o_mf[self.hand].translation
            };
            if (mh - target).norm() > 1e-3 {
                continue;
            }
            if self.reject_x(ws, &x).is_none() {
                goals.push(x);
            }
        }
        let why = if goals.is_empty() { Some("goal_projection_failed") } else { None };
        Ok((goals, why))
    }

    /// Distance of the hand to `target` at planning state x.
    pub fn hand_error(&self, ws: &mut Workspace, x: &[f64], target: &Vec3) -> Result<f64> {
        let mut q = DVector::zeros(self.model.nq);
        self.x_to_q(x, q.as_mut_slice());
        md::frames_forward_kinematics(&self.model, &mut ws.data, q.as_slice())?;
        Ok((ws.data.o_mf[self.hand].translation - target).norm())
    }

    // ------------------------------------------------------------------ post-processing

    /// Re-walks the constrained geodesic between consecutive vertices of a wb22 path (steps of
    /// `delta` towards the next vertex, each projected), as OMPL's motion validator does.
    pub fn densify(&self, ws: &mut Workspace, verts: &[Vec<f64>]) -> Result<Vec<Vec<f64>>> {
        if self.kind == Kind::Arm6 || verts.len() < 2 {
            return Ok(verts.to_vec());
        }
        let delta = self.opts.delta.min(0.05);
        let mut pts = vec![verts[0].clone()];
        for w in verts.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let mut prev = a.clone();
            let mut dist = euclid(&prev, b);
            let walk_max = 2.0 * dist + 1e-9;
            let mut walked = 0.0;
            while dist > delta {
                let mut x: Vec<f64> = prev.iter().zip(b).map(|(p, q)| p + (delta / dist) * (q - p)).collect();
                if !self.project(ws, &mut x, self.opts.dense_tolerance.max(1e-10), 50)? {
                    break;
                }
                let step = euclid(&x, &prev);
                walked += step;
                let nd = euclid(&x, b);
                if step > 2.0 * delta || walked > walk_max || nd >= dist {
                    break;
                }
                pts.push(x.clone());
                prev = x;
                dist = nd;
            }
            pts.push(b.clone());
        }
        Ok(pts)
    }

    /// Post-processing of a planned path (planning coordinates): densification (wb22),
    /// resampling to T+1 states equally spaced in path length, projection of every state
    /// (wb22), re-validation of every stored state and of the segments between them at
    /// `recheck_step`, velocities, quasi-static torques and clearance. A stored state or segment
    /// that fails a check is returned as `Ok(Err(DenseInvalid))`.
    pub fn postprocess(&self, ws: &mut Workspace, verts: &[Vec<f64>]) -> Result<std::result::Result<Trajectory, DenseInvalid>> {
        let dense = self.densify(ws, verts)?;
        let mut xs_plan = resample(&dense, T_STEPS + 1);
        let tol = self.opts.dense_tolerance.max(1e-12);
        let nq = self.model.nq;
        let nv = self.model.nv;
        let mut qs: Vec<Vec<f64>> = Vec::with_capacity(T_STEPS + 1);
        let mut foot_res: f64 = 0.0;
        for t in 0..=T_STEPS {
            if self.kind == Kind::Wb22 {
                if !self.project(ws, &mut xs_plan[t], tol, 50)? {
                    return Ok(Err(DenseInvalid { check: DenseCheck::Projection, knot: t }));
                }
                let d = self.constraint_distance(ws, &xs_plan[t])?;
                foot_res = foot_res.max(d);
                if d > 1e-4 {
                    return Ok(Err(DenseInvalid { check: DenseCheck::Feet, knot: t }));
                }
            }
            if let Some(r) = self.reject_x(ws, &xs_plan[t]) {
                return Ok(Err(DenseInvalid { check: DenseCheck::Rejected(r), knot: t }));
            }
            // the motion from the previous stored state, re-checked finely
            if t > 0 && self.opts.recheck_step > 0.0 {
                let (a, b) = (&xs_plan[t - 1], &xs_plan[t]);
                let d = euclid(a, b);
                let k = (d / self.opts.recheck_step).ceil() as usize;
                for s in 1..k {
                    let mut x: Vec<f64> = a.iter().zip(b).map(|(p, q)| p + (s as f64 / k as f64) * (q - p)).collect();
                    if self.kind == Kind::Wb22 && !self.project(ws, &mut x, 1e-6, 50)? {
                        return Ok(Err(DenseInvalid { check: DenseCheck::Projection, knot: t }));
                    }
                    if let Some(r) = self.reject_x(ws, &x) {
                        return Ok(Err(DenseInvalid { check: DenseCheck::Rejected(r), knot: t }));
                    }
                }
            }
            let mut q = vec![0.0; nq];
            self.x_to_q(&xs_plan[t], &mut q);
            qs.push(q);
        }
        let mut xs = Vec::with_capacity(T_STEPS + 1);
        let mut vbuf = vec![0.0; nv];
        for t in 0..=T_STEPS {
            let mut x = qs[t].clone();
            if t == 0 {
                x.extend(std::iter::repeat_n(0.0, nv));
            } else {
                md::config::difference_into(&self.model, &qs[t - 1], &qs[t], &mut vbuf);
                x.extend(vbuf.iter().map(|v| v / DT));
            }
            xs.push(x);
        }
        let mut us = Vec::with_capacity(T_STEPS);
        let mut base_res: f64 = 0.0;
        for q in qs.iter().take(T_STEPS) {
            let (u, r) = self.quasi_static_torque(ws, q)?;
            base_res = base_res.max(r);
            us.push(u);
        }
        let mut clearance = f64::INFINITY;
        for q in &qs {
            md::forward_kinematics(&self.model, &mut ws.data, q)?;
            self.collision.update(&ws.data, &mut ws.cd);
            clearance = clearance.min(self.collision.pole_clearance(&ws.cd));
        }
        Ok(Ok(Trajectory { xs, us, min_clearance: clearance, base_residual: base_res, foot_residual: foot_res }))
    }

    /// Quasi-static torque: `g(q)` for a fixed base; for the free flyer the actuated rows of
    /// `g(q) - Jc^T lambda` with the min-norm contact wrenches `lambda` (LOCAL sole frames) that
    /// zero the base rows. Returns (u, max |base row residual|).
    pub fn quasi_static_torque(&self, ws: &mut Workspace, q: &[f64]) -> Result<(Vec<f64>, f64)> {
        let g = md::compute_generalized_gravity(&self.model, &mut ws.data, q)?.clone();
        if !self.model.has_free_flyer() {
            return Ok((g.as_slice().to_vec(), 0.0));
        }
        let nv = self.model.nv;
        md::compute_joint_jacobians(&self.model, &mut ws.data, q)?;
        let mut jc = DMatrix::zeros(12, nv);
        for (k, &f) in self.feet.iter().enumerate() {
            md::frame_jacobian(&self.model, &ws.data, f, ReferenceFrame::Local, &mut ws.j6)?;
            jc.rows_mut(6 * k, 6).copy_from(&ws.j6);
        }
        // A = Jc[:, :6]^T (6 x 12); lambda = A^T (A A^T)^-1 g[:6]
        let a = jc.columns(0, 6).transpose();
        let aat = &a * a.transpose();
        let g6 = g.rows(0, 6).into_owned();
        let y = aat.cholesky().ok_or_else(|| PlannerError::Numerical("contact Jacobian has rank < 6".into()))?.solve(&g6);
        let lam = a.transpose() * y;
        let tau = &g - jc.transpose() * lam;
        let res = tau.rows(0, 6).iter().fold(0.0f64, |m, v| m.max(v.abs()));
        Ok((tau.rows(6, nv - 6).iter().copied().collect(), res))
    }
}

/// Min-norm least-squares step `J^T (J J^T + mu I)^-1 f`.
pub fn min_norm_step(j: &DMatrix<f64>, f: &[f64], mu: f64) -> Option<DVector<f64>> {
    let m = j.nrows();
    let mut a = j * j.transpose();
    let scale = (0..m).map(|i| a[(i, i)]).fold(0.0f64, f64::max).max(1.0);
    for i in 0..m {
        a[(i, i)] += mu * scale;
    }
    let fv = DVector::from_column_slice(f);
    let y = a.cholesky()?.solve(&fv);
    let dx = j.transpose() * y;
    if dx.iter().all(|v| v.is_finite()) {
        Some(dx)
    } else {
        None
    }
}

fn gaussian<R: Rng>(rng: &mut R) -> f64 {
    // Box-Muller (rand 0.9 without rand_distr)
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Euclidean distance.
pub fn euclid(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// `n` points equally spaced in Euclidean arc length along the polyline `v`.
pub fn resample(v: &[Vec<f64>], n: usize) -> Vec<Vec<f64>> {
    if v.is_empty() {
        return vec![];
    }
    let seg: Vec<f64> = v.windows(2).map(|w| euclid(&w[0], &w[1])).collect();
    let mut cum = vec![0.0];
    for s in &seg {
        let last = *cum.last().unwrap_or(&0.0);
        cum.push(last + s);
    }
    let total = *cum.last().unwrap_or(&0.0);
    if total <= 0.0 || v.len() == 1 || n < 2 {
        return vec![v[0].clone(); n];
    }
    let mut out: Vec<Vec<f64>> = Vec::with_capacity(n);
    let mut i = 0;
    for k in 0..n {
        let s = total * k as f64 / (n - 1) as f64;
        while i + 1 < seg.len() && cum[i + 1] <= s {
            i += 1;
        }
        let w = if seg[i] > 0.0 { ((s - cum[i]) / seg[i]).clamp(0.0, 1.0) } else { 0.0 };
        out.push(v[i].iter().zip(&v[i + 1]).map(|(a, b)| a + w * (b - a)).collect());
    }
    if let (Some(last), Some(end)) = (out.last_mut(), v.last()) {
        last.clone_from(end);
    }
    out
}

/// Free-flyer configuration from ambient coordinates [p, rotation vector, joints].
pub fn x_to_q_into(x: &[f64], q: &mut [f64]) {
    q[..3].copy_from_slice(&x[..3]);
    q[7..].copy_from_slice(&x[6..]);
    let (r0, r1, r2) = (x[3], x[4], x[5]);
    let th = (r0 * r0 + r1 * r1 + r2 * r2).sqrt();
    let s = if th < 1e-8 { 0.5 - th * th / 48.0 } else { (0.5 * th).sin() / th };
    q[3] = s * r0;
    q[4] = s * r1;
    q[5] = s * r2;
    q[6] = (0.5 * th).cos();
}

/// Ambient coordinates of a free-flyer configuration.
pub fn q_to_x(q: &[f64]) -> Vec<f64> {
    let r: Mat3 = memmo_dynamics::spatial::quat_to_matrix(q[3], q[4], q[5], q[6]);
    let w = log3(&r);
    let mut x = Vec::with_capacity(q.len() - 1);
    x.extend_from_slice(&q[..3]);
    x.extend_from_slice(w.as_slice());
    x.extend_from_slice(&q[7..]);
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resample_is_uniform_in_length() {
        let v = vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![1.0, 3.0]];
        let r = resample(&v, 5);
        assert_eq!(r.len(), 5);
        assert_eq!(r[0], vec![0.0, 0.0]);
        assert_eq!(r[4], vec![1.0, 3.0]);
        assert!((r[1][0] - 1.0).abs() < 1e-12 && (r[1][1] - 0.0).abs() < 1e-12);
        assert!((r[2][1] - 1.0).abs() < 1e-12);
        let c = resample(&[vec![1.0]], 3);
        assert_eq!(c, vec![vec![1.0]; 3]);
    }

    #[test]
    fn ambient_round_trip() {
        let x = vec![0.1, -0.2, 1.0, 0.3, -0.2, 0.1, 0.5, 0.6];
        let mut q = vec![0.0; 9];
        x_to_q_into(&x, &mut q);
        let n = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
        assert!((n - 1.0).abs() < 1e-14);
        let y = q_to_x(&q);
        for (a, b) in x.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
