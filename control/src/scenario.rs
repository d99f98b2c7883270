//! The closed-loop scenarios: which OCP the MPC solves, how its target moves, and what the plant
//! holds.
//!
//! * `reach` (thesis Sec. 4.3, Exp. A): the whole-body reaching OCP; the target is the anchors'
//!   `reach22` target (the hand at `half_sitting` + (0.2, 0.1, 0.1)) unless given, fixed unless a
//!   motion is given.
//! * `avoid` (Sec. 7.3, 7.4.2): the reaching OCP with the forearm-pole collision cost; the target
//!   moves along y as `0.3 + 0.4 cos(2 pi t / period)` (from 0.7 to -0.1 and back) at x 0.65 and
//!   z 1.0 in the world for wb22; for the fixed-base arm the same point in its base frame (z 1.0
//!   minus the wb22 base height at `half_sitting`); the pole at (0.6, 0.3).
//! * `stand`: the reaching OCP without the hand task (balance and posture only), for push tests.
//! * `walk` (Sec. 5.2-5.3, Alg. 2): the walking OCP with foot references on talos-legs14 or
//!   talos-wb22, a gait of Table 5.3 and a number of steps; `stairstep` climbs a 10 cm box (in
//!   the plant's scene and in the footsteps) and steps down again.

use crate::error::{ControlError, Result};
use crate::plant::PlantConfig;
use crate::plant::TerrainBox;
use memmo_dynamics as md;
use memmo_dynamics::{Model, Preset};
use memmo_mpc::ocp::{
    avoid, push, reach, stairs, walk, AvoidParams, CollisionThreshold, Foot, Footstep, Gait, LocomotionHorizon, ManipulationOcp, Ocp, Pole, PushParams,
    ReachParams, Schedule, StairsParams, WalkParams,
};
use memmo_mpc::residual::ResidualFrameTranslation;
use nalgebra::DVector;
use std::sync::Arc;

/// The scenario kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScenarioKind {
    /// Reaching (Exp. A).
    Reach,
    /// Reaching a moving target behind a pole (Sec. 7.4.2).
    Avoid,
    /// Standing (the reaching OCP without its hand cost).
    Stand,
    /// Walking with foot references (Ch. 5).
    Walk,
}

impl std::str::FromStr for ScenarioKind {
    type Err = ControlError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reach" => Ok(Self::Reach),
            "avoid" => Ok(Self::Avoid),
            "stand" => Ok(Self::Stand),
            "walk" => Ok(Self::Walk),
            _ => Err(ControlError::InvalidArgument(format!("unknown scenario '{s}' (reach, avoid, stand or walk)"))),
        }
    }
}

impl ScenarioKind {
    /// The name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Reach => "reach",
            Self::Avoid => "avoid",
            Self::Stand => "stand",
            Self::Walk => "walk",
        }
    }
}

/// How the hand target moves (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TargetMotion {
    /// A fixed target.
    Static([f64; 3]),
    /// `center + amplitude cos(2 pi t / period) e_axis`.
    Sine {
        /// Centre of the oscillation.
        center: [f64; 3],
        /// Axis (0 x, 1 y, 2 z).
        axis: usize,
        /// Amplitude (m).
        amplitude: f64,
        /// Period (s).
        period: f64,
    },
}

impl TargetMotion {
    /// The target at time `t`.
    pub fn at(&self, t: f64) -> [f64; 3] {
        match *self {
            TargetMotion::Static(r) => r,
            TargetMotion::Sine { center, axis, amplitude, period } => {
                let mut r = center;
                r[axis] += amplitude * (2.0 * std::f64::consts::PI * t / period).cos();
                r
            }
        }
    }

    /// Whether the target changes over time.
    pub fn is_moving(&self) -> bool {
        matches!(self, TargetMotion::Sine { amplitude, .. } if *amplitude != 0.0)
    }

    /// Parses `static`, `sine:AXIS:AMPLITUDE:PERIOD` (axis x, y or z) around `center`.
    pub fn parse(s: &str, center: [f64; 3]) -> Result<Self> {
        if s == "static" {
            return Ok(TargetMotion::Static(center));
        }
        let parts: Vec<&str> = s.split(':').collect();
        let bad = || ControlError::InvalidArgument(format!("target motion '{s}': expected 'static' or 'sine:AXIS:AMPLITUDE:PERIOD' (e.g. sine:y:0.1:2)"));
        if parts.len() != 4 || parts[0] != "sine" {
            return Err(bad());
        }
        let axis = match parts[1] {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return Err(bad()),
        };
        let amplitude: f64 = parts[2].parse().map_err(|_| bad())?;
        let period: f64 = parts[3].parse().map_err(|_| bad())?;
        if !(amplitude.is_finite() && period.is_finite() && period > 0.0) {
            return Err(bad());
        }
        Ok(TargetMotion::Sine { center, axis, amplitude, period })
    }
}

/// What a scenario is built from (every field has the thesis' default).
#[derive(Clone, Debug)]
pub struct ScenarioOptions {
    /// The scenario.
    pub kind: ScenarioKind,
    /// The robot model.
    pub preset: Preset,
    /// The hand target (world) or, for a moving target, the centre of its motion.
    pub target: Option<[f64; 3]>,
    /// `static` or `sine:AXIS:AMPLITUDE:PERIOD` (default: static for reach, the y sinusoid of
    /// Sec. 7.4.2 for avoid).
    pub motion: Option<String>,
    /// Period of the avoid sinusoid (4 s).
    pub period: f64,
    /// Pole axis (x, y) in the world (the base frame for the fixed-base arm).
    pub pole: [f64; 2],
    /// Where the avoid OCP's collision cost starts. The closed loop's default is
    /// [`CollisionThreshold::Surface`] (15 cm of clearance), not the OCP's (15 cm from the
    /// pole's axis): with the latter the forearm capsule stays clear but the gripper, which the
    /// capsule (elbow to the gripper joint) does not cover, touches the pole on the plant
    /// (2967 of 8000 plant steps in the 4 s test run, README "Closed loop").
    pub collision_threshold: CollisionThreshold,
    /// A model to use instead of loading the preset.
    pub model: Option<Arc<Model>>,
    /// The walk (scenario `walk`).
    pub walk: WalkOptions,
}

impl Default for ScenarioOptions {
    fn default() -> Self {
        Self {
            kind: ScenarioKind::Reach,
            preset: Preset::TalosWb22,
            target: None,
            motion: None,
            period: 4.0,
            pole: [0.6, 0.3],
            collision_threshold: CollisionThreshold::Surface,
            model: None,
            walk: WalkOptions::default(),
        }
    }
}

/// The walking scenario's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct WalkOptions {
    /// `gait1`, `gait2` or `stairstep` (Table 5.3).
    pub gait: String,
    /// Number of footsteps (6).
    pub steps: usize,
    /// Step length overriding the gait's (m).
    pub step_length: Option<f64>,
    /// Height of the stairstep's box (0.10 m).
    pub step_height: f64,
    /// Standing knots before the first double support (20: 0.2 s).
    pub standing_knots: usize,
    /// Running knots of the preview (150: 1.5 s).
    pub horizon: usize,
    /// Height of the swing's landing reference above the contact (the OCP's 0.01 m when None).
    pub landing_height: Option<f64>,
    /// Trajectory-free walking (thesis Sec. 6.2.1, the push-recovery OCP): the CoM goal's
    /// horizontal offset from the initial CoM (default 1 m forward); the gait is then DS 0.2 s /
    /// SS 0.8 s without foot references and `gait`, `step_length` are not used.
    pub trajectory_free: Option<[f64; 2]>,
    /// Stairs (thesis Sec. 6.2.2, the stairs OCP with its sigmoid height map): the staircase, in
    /// the plant's scene as boxes from the floor up to each tread.
    pub stairs: Option<StairsOptions>,
    /// The contacts of the stairs OCP (a contact planner's: foot 0 left / 1 right, x, y, z of the
    /// sole); default one per stair at its centre, alternating the feet.
    pub footsteps: Option<Vec<(usize, [f64; 3])>>,
    /// A walking library (`memmo build-library --scenario walk`): its nearest task to this walk's
    /// `(step length, 0, 0)` is offered as the warm start of the first solve (Alg. 3's rule).
    pub memory: Option<std::path::PathBuf>,
    /// Baumgarte gains `[Kp, Kd]` of the contacts with foot references (default `[100, 20]`,
    /// critically damped; None: the OCP's `[0, 50]`; trajectory-free walking keeps its `[0, 50]`:
    /// it has no placements to pull a sole to). In closed loop the position gain is needed: the swing reference ends
    /// 1 cm above the ground at rest, and without it the contact model holds a foot that has not
    /// touched down where it hovers, so the plant drops onto it (measured: gait 1 falls after its
    /// last landing with `[0, 50]` and walks 6 steps and stops with `[100, 20]`).
    pub contact_gains: Option<[f64; 2]>,
}

impl Default for WalkOptions {
    fn default() -> Self {
        Self {
            gait: "gait1".into(),
            steps: 6,
            step_length: None,
            step_height: 0.10,
            standing_knots: 20,
            horizon: 150,
            landing_height: None,
            trajectory_free: None,
            stairs: None,
            footsteps: None,
            memory: None,
            contact_gains: Some([100.0, 20.0]),
        }
    }
}

/// A staircase along x in front of the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StairsOptions {
    /// Number of stairs (6).
    pub n: usize,
    /// Rise of each stair after the first (0.10 m).
    pub height: f64,
    /// Rise of the first (0.06 m).
    pub first_height: f64,
    /// Tread depth (0.30 m).
    pub depth: f64,
    /// The sigmoid high-fly clearance `max(z - s, 0)` instead of the thesis' `|z - s|` (false).
    pub one_sided_high_fly: bool,
    /// The sigmoid's half-height abscissa relative to the next contact (the thesis' -0.16 m).
    pub sigmoid_x_offset: f64,
}

impl Default for StairsOptions {
    fn default() -> Self {
        Self { n: 6, height: 0.10, first_height: 0.06, depth: 0.30, one_sided_high_fly: false, sigmoid_x_offset: -0.16 }
    }
}

impl StairsOptions {
    /// Checks the staircase: at least one stair, a tread that holds a 20 cm sole, rises within
    /// the legs' reach.
    pub fn check(&self) -> Result<()> {
        if self.n == 0 || !(self.depth.is_finite() && self.depth >= 0.22 && self.depth <= 1.0) {
            return Err(ControlError::InvalidArgument(format!(
                "the stairs need at least one stair and a depth in [0.22, 1] m (a 20 cm sole), got {} and {}",
                self.n, self.depth
            )));
        }
        if !(self.sigmoid_x_offset.is_finite() && self.sigmoid_x_offset.abs() <= self.depth) {
            return Err(ControlError::InvalidArgument(format!("the sigmoid offset must be within a tread depth, got {}", self.sigmoid_x_offset)));
        }
        for (what, h) in [("step height", self.height), ("first step height", self.first_height)] {
            if !(h.is_finite() && (0.0..=0.2).contains(&h)) {
                return Err(ControlError::InvalidArgument(format!("the {what} must be in [0, 0.2] m (the legs' reach), got {h}")));
            }
        }
        Ok(())
    }

    /// Where the first tread starts along x, for feet at `x_feet`: half a tread ahead, so that
    /// the stairs OCP's default contacts (`x_feet + k depth`) fall on the treads' centres. The
    /// plant's boxes and the contact planner's surfaces both start there.
    pub fn first_tread_x(&self, x_feet: f64) -> f64 {
        x_feet + 0.5 * self.depth
    }
}

/// The sole placements `[left, right]` of `model` at `half_sitting`.
pub fn half_sitting_feet(model: &Model, feet: &[String; 2]) -> Result<[memmo_dynamics::SE3; 2]> {
    let mut data = md::Data::new(model);
    md::frames_forward_kinematics(model, &mut data, model.reference_configuration("half_sitting")?.as_slice())?;
    Ok([data.o_mf[model.frame_id(&feet[0])?], data.o_mf[model.frame_id(&feet[1])?]])
}

impl WalkOptions {
    /// Footsteps of the walk (the stairstep always has four: two up, two down).
    pub fn n_steps(&self) -> usize {
        if let (Some(f), None) = (&self.footsteps, &self.trajectory_free) {
            f.len()
        } else if let (Some(st), None) = (&self.stairs, &self.trajectory_free) {
            st.n
        } else if self.gait == "stairstep" && self.trajectory_free.is_none() {
            4
        } else {
            self.steps
        }
    }

    /// The schedule's duration (standing, the steps, the final double support) and 1 s of
    /// standing after it, with the OCP's 10 ms knots.
    pub fn default_duration(&self) -> Result<f64> {
        let g = match (self.trajectory_free, self.stairs) {
            (Some(_), _) => Gait { t_double: 0.2, t_single: 0.8, ..Gait::gait1() },
            (None, Some(_)) => Gait { t_double: 1.0, t_single: 1.5, ..Gait::gait1() },
            (None, None) => Gait::named(&self.gait).map_err(|_| ControlError::InvalidArgument(format!("unknown gait '{}' (1, 2 or stairstep)", self.gait)))?,
        };
        Ok(self.standing_knots as f64 * 0.01 + self.n_steps() as f64 * (g.t_double + g.t_single) + g.t_double + 1.0)
    }
}

/// The walking side of a scenario.
#[derive(Debug)]
pub struct Walking {
    /// The contact schedule (timeline knots of `dt`).
    pub schedule: Schedule,
    /// Sole frames `[left, right]`.
    pub feet: [String; 2],
    /// The receding-horizon helper (taken by the MPC).
    pub horizon: Option<LocomotionHorizon>,
    /// Knot duration.
    pub dt: f64,
    /// Time at which the last step's final double support ends.
    pub end_time: f64,
    /// Whether the footsteps' placements are planned (false for trajectory-free walking, whose
    /// schedule only says which foot is in contact).
    pub placements_planned: bool,
    /// The CoM goal (world x, y) of trajectory-free walking.
    pub com_goal: Option<[f64; 2]>,
    /// The walking library's proposal for the first solve.
    pub memory: Option<WalkProposal>,
}

/// A walking library's nearest trajectory to a walk.
#[derive(Clone, Debug)]
pub struct WalkProposal {
    /// The library file.
    pub library: String,
    /// The walk's key `(step length, direction, height)`.
    pub theta: [f64; 3],
    /// The nearest task's id and key distance.
    pub neighbour: u64,
    /// Distance of the keys.
    pub distance: f64,
    /// Its states and controls.
    pub xs: Vec<DVector<f64>>,
    /// Its controls.
    pub us: Vec<DVector<f64>>,
}

/// The nearest walking-library trajectory to `theta` for an MPC over `horizon` knots with
/// `standing` standing knots and contact gains `gains` on `model` (the library must hold that
/// very OCP: `ocp` "walk", gait 1, the same windows and gains).
pub fn walk_proposal(
    path: &std::path::Path,
    model: &Model,
    preset: Preset,
    theta: [f64; 3],
    horizon: usize,
    standing: usize,
    gains: [f64; 2],
) -> Result<WalkProposal> {
    use memmo_datasets::{Expectation, Library};
    let bad = |m: String| ControlError::InvalidArgument(format!("{}: {m}", path.display()));
    let nx = model.nq + model.nv;
    let expect = Expectation {
        model: Some(preset.name().into()),
        ocp: Some("walk".into()),
        nx: Some(nx),
        nu: Some(model.nv - 6),
        horizon: Some(horizon),
        theta_dim: Some(3),
        ..Expectation::default()
    };
    let lib = Library::open(path, Some(&expect)).map_err(|e| bad(e.to_string()))?;
    let p = &lib.meta.ocp_params;
    let get = |k: &str| p.get(k).cloned().unwrap_or(serde_json::Value::Null);
    if get("gait") != serde_json::json!("gait1") || get("standing_knots") != serde_json::json!(standing) {
        return Err(bad(format!("a library of other walks (gait {}, {} standing knots; this walk: gait1, {standing})", get("gait"), get("standing_knots"))));
    }
    let g: Option<Vec<f64>> = serde_json::from_value(get("contact_gains")).ok();
    if g.as_deref() != Some(&gains[..]) {
        return Err(bad(format!("a library solved with contact gains {:?}, this walk uses {gains:?}", g)));
    }
    let index = lib.index(None).map_err(|e| bad(e.to_string()))?;
    let (id, distance) = index.nearest(&theta).map_err(|e| bad(e.to_string()))?;
    let rec = lib.get(id).ok_or_else(|| bad(format!("no task {id}")))?;
    let (Some(xs), Some(us)) = (&rec.xs, &rec.us) else { return Err(bad(format!("task {id} has no trajectory"))) };
    Ok(WalkProposal {
        library: path.display().to_string(),
        theta,
        neighbour: id,
        distance,
        xs: xs.iter().map(|x| DVector::from_column_slice(x)).collect(),
        us: us.iter().map(|u| DVector::from_column_slice(u)).collect(),
    })
}

/// A built scenario.
#[derive(Debug)]
pub struct Scenario {
    /// The options it was built from.
    pub options: ScenarioOptions,
    /// The robot model.
    pub model: Arc<Model>,
    /// The OCP (problem, warm start, cost handles).
    pub ocp: Ocp,
    /// The hand residual of a manipulation task (its reference is the target).
    pub hand: Option<Arc<ResidualFrameTranslation>>,
    /// The walk of a walking task.
    pub walking: Option<Walking>,
    /// The target's motion.
    pub motion: TargetMotion,
    /// The initial state of the robot (and of the OCP).
    pub x0: DVector<f64>,
    /// The plant's scene.
    pub plant: PlantConfig,
    /// Hand frame (manipulation tasks).
    pub hand_frame: Option<String>,
    /// Elbow end of the forearm capsule (avoid).
    pub elbow_frame: Option<String>,
    /// Forearm capsule radius (avoid).
    pub capsule_radius: f64,
}

/// Height of the wb22 base at `half_sitting` (the world z of the arm's base frame).
fn wb22_base_height() -> Result<f64> {
    let m = md::load_preset(Preset::TalosWb22, None)?;
    Ok(m.reference_configuration("half_sitting")?[2])
}

impl Scenario {
    /// Builds the scenario's OCP, target motion and plant scene.
    pub fn build(options: &ScenarioOptions) -> Result<Self> {
        let o = options.clone();
        if o.kind == ScenarioKind::Walk {
            return Self::build_walk(o);
        }
        if !matches!(o.preset, Preset::TalosArm6 | Preset::TalosWb22) {
            return Err(ControlError::InvalidArgument(format!("the {} scenario runs on talos-arm6 or talos-wb22, not {}", o.kind.name(), o.preset.name())));
        }
        if o.kind == ScenarioKind::Stand && !o.preset.free_flyer() {
            return Err(ControlError::InvalidArgument("the stand scenario needs a free-flyer model (talos-wb22)".into()));
        }
        if !(o.period.is_finite() && o.period > 0.0) {
            return Err(ControlError::InvalidArgument(format!("the period must be positive, got {}", o.period)));
        }
        let model = match &o.model {
            Some(m) => m.clone(),
            None => Arc::new(md::load_preset(o.preset, None)?),
        };
        let free_flyer = model.has_free_flyer();
        let mut plant = PlantConfig::default();
        let (ocp, motion, elbow, radius) = match o.kind {
            ScenarioKind::Reach | ScenarioKind::Stand => {
                let mut p = ReachParams { robot: o.preset, model: Some(model.clone()), target: o.target, ..ReachParams::default() };
                if o.kind == ScenarioKind::Stand {
                    p.weights.hand = 0.0;
                    p.weights.hand_terminal = 0.0;
                }
                let ocp = reach(&p)?;
                let center = ocp.target;
                let motion = match (&o.motion, o.kind) {
                    (Some(m), ScenarioKind::Reach) => TargetMotion::parse(m, center)?,
                    (Some(_), _) => return Err(ControlError::InvalidArgument("the stand scenario has no target to move".into())),
                    (None, _) => TargetMotion::Static(center),
                };
                (ocp, motion, None, 0.0)
            }
            ScenarioKind::Walk => return Err(ControlError::InvalidArgument("the walk scenario is built by its own builder".into())),
            ScenarioKind::Avoid => {
                let mut p = if free_flyer { AvoidParams::wb22() } else { AvoidParams::default() };
                p.reach.model = Some(model.clone());
                p.pole = Pole { x: o.pole[0], y: o.pole[1], ..p.pole };
                p.threshold = o.collision_threshold;
                let z = if free_flyer { 1.0 } else { 1.0 - wb22_base_height()? };
                let center = o.target.unwrap_or([0.65, 0.3, z]);
                let motion = match &o.motion {
                    Some(m) => TargetMotion::parse(m, center)?,
                    None => TargetMotion::Sine { center, axis: 1, amplitude: 0.4, period: o.period },
                };
                p.reach.target = Some(motion.at(0.0));
                plant.pole = Some(p.pole);
                let elbow = p.elbow_frame.clone();
                let radius = p.capsule_radius;
                (avoid(&p)?, motion, Some(elbow), radius)
            }
        };
        let x0 = ocp.ocp.x0.clone();
        let hand_frame = Some("gripper_left_joint".to_string());
        let ManipulationOcp { ocp, hand, .. } = ocp;
        Ok(Self { options: o, model, ocp, hand: Some(hand), walking: None, motion, x0, plant, hand_frame, elbow_frame: elbow, capsule_radius: radius })
    }

    fn build_walk(o: ScenarioOptions) -> Result<Self> {
        if !matches!(o.preset, Preset::TalosLegs14 | Preset::TalosWb22) {
            return Err(ControlError::InvalidArgument(format!("the walk scenario runs on talos-legs14 or talos-wb22, not {}", o.preset.name())));
        }
        let w = &o.walk;
        let mut gait = Gait::named(&w.gait).map_err(|_| ControlError::InvalidArgument(format!("unknown gait '{}' (1, 2 or stairstep)", w.gait)))?;
        let stairstep = w.gait == "stairstep" && w.trajectory_free.is_none() && w.stairs.is_none();
        if w.footsteps.is_some() && (w.stairs.is_none() || w.trajectory_free.is_some()) {
            return Err(ControlError::InvalidArgument("planned footsteps go with the stairs OCP".into()));
        }
        if let Some(l) = w.step_length {
            if !(l.is_finite() && l.abs() <= 0.5) {
                return Err(ControlError::InvalidArgument(format!("the step length must be finite and at most 0.5 m, got {l}")));
            }
            gait.step_length = l;
        }
        if w.steps == 0 {
            return Err(ControlError::InvalidArgument("the walk needs at least one step".into()));
        }
        if !(w.step_height.is_finite() && (0.0..=0.2).contains(&w.step_height)) {
            return Err(ControlError::InvalidArgument(format!("the step height must be in [0, 0.2] m (the legs' reach), got {}", w.step_height)));
        }
        let model = match &o.model {
            Some(m) => m.clone(),
            None => Arc::new(md::load_preset(o.preset, None)?),
        };
        let mut p = WalkParams {
            model: Some(model.clone()),
            gait,
            n_steps: Some(w.steps),
            initial_standing_knots: w.standing_knots,
            horizon: w.horizon,
            ..WalkParams::default()
        };
        if let Some(h) = w.landing_height {
            p.landing_height = h;
        }
        if let Some(g) = w.contact_gains {
            p.contact_gains = g;
        }
        let mut plant = PlantConfig::default();
        if stairstep {
            // up onto a box one step ahead, both feet, then down one step further (Sec. 5.3.2)
            let f0 = half_sitting_feet(&model, &p.feet)?;
            let x0 = 0.5 * (f0[0].translation.x + f0[1].translation.x);
            let l = gait.step_length;
            let h = w.step_height;
            let at = |foot: Foot, x: f64, z: f64| {
                let mut m = f0[foot.index()];
                m.translation.x = x;
                m.translation.z = z;
                Footstep { foot, placement: m }
            };
            p.footsteps =
                Some(vec![at(Foot::Right, x0 + l, h), at(Foot::Left, x0 + l, h), at(Foot::Right, x0 + 2.0 * l, 0.0), at(Foot::Left, x0 + 2.0 * l, 0.0)]);
            p.n_steps = None;
            p.swing_apex = 0.05 + h;
            plant.terrain.push(TerrainBox { center: [x0 + l, 0.0, 0.5 * h], half_extents: [0.5 * l, 0.5, 0.5 * h] });
        }
        let (loco, com_goal) = match w.trajectory_free {
            None if w.stairs.is_some() => {
                let st = w.stairs.unwrap_or_default();
                st.check()?;
                let staircase =
                    memmo_mpc::ocp::Staircase { n_stairs: st.n, first_height: st.first_height, height: st.height, length: st.depth, first_swing: Foot::Right };
                let mut sp = StairsParams {
                    model: Some(model.clone()),
                    staircase,
                    initial_standing_knots: w.standing_knots,
                    horizon: w.horizon,
                    sigmoid_one_sided: st.one_sided_high_fly,
                    sigmoid_x_offset: st.sigmoid_x_offset,
                    ..StairsParams::default()
                };
                if let Some(g) = w.contact_gains {
                    sp.contact_gains = g;
                }
                let f0 = half_sitting_feet(&model, &p.feet)?;
                if let Some(list) = &w.footsteps {
                    let mut steps = Vec::with_capacity(list.len());
                    for (i, (foot, pos)) in list.iter().enumerate() {
                        if *foot > 1 || !pos.iter().all(|v| v.is_finite()) {
                            return Err(ControlError::InvalidArgument(format!(
                                "footstep {i}: expected a foot 0 or 1 and a finite position, got {foot} {pos:?}"
                            )));
                        }
                        let f = if *foot == 0 { Foot::Left } else { Foot::Right };
                        let mut m = f0[*foot];
                        m.translation = memmo_dynamics::spatial::Vec3::new(pos[0], pos[1], pos[2]);
                        m.rotation = memmo_dynamics::spatial::Mat3::identity();
                        steps.push(Footstep { foot: f, placement: m });
                    }
                    sp.footsteps = Some(steps);
                }
                // the treads from StairsOptions::first_tread_x, each a box from the floor, and a
                // 1 m landing
                let x_start = st.first_tread_x(0.5 * (f0[0].translation.x + f0[1].translation.x));
                let mut z = 0.0;
                for k in 0..=st.n {
                    if k < st.n {
                        z += if k == 0 { st.first_height } else { st.height };
                    }
                    let x0 = x_start + k as f64 * st.depth;
                    let len = if k < st.n { st.depth } else { 1.0 };
                    if z > 0.0 {
                        plant.terrain.push(TerrainBox { center: [x0 + 0.5 * len, 0.0, 0.5 * z], half_extents: [0.5 * len, 0.5, 0.5 * z] });
                    }
                }
                (stairs(&sp)?, None)
            }
            None => (walk(&p)?, None),
            Some(goal) => {
                if !goal.iter().all(|v| v.is_finite() && v.abs() <= 5.0) {
                    return Err(ControlError::InvalidArgument(format!("the CoM goal must be finite and within 5 m, got {goal:?}")));
                }
                let c0 = md::center_of_mass(&model, &mut md::Data::new(&model), model.reference_configuration("half_sitting")?.as_slice())?;
                let pp = PushParams {
                    model: Some(model.clone()),
                    n_steps: Some(w.steps),
                    initial_standing_knots: w.standing_knots,
                    horizon: w.horizon,
                    com_offset: [goal[0], goal[1], 0.0],
                    // no foot references: the contact holds a sole where it lands (Kp = 0)
                    ..PushParams::default()
                };
                (push(&pp)?, Some([c0.x + goal[0], c0.y + goal[1]]))
            }
        };
        let schedule = loco.horizon.schedule().clone();
        let n = schedule.n_steps().unwrap_or(0);
        let end_knot = schedule.n_initial + n * (schedule.n_double + schedule.n_single) + schedule.n_double;
        let dt = loco.ocp.dt;
        let x0 = loco.ocp.x0.clone();
        let memory = match &w.memory {
            None => None,
            Some(path) => {
                if w.trajectory_free.is_some() || w.stairs.is_some() || w.gait != "gait1" {
                    return Err(ControlError::InvalidArgument(
                        "the walking memory holds gait-1 walks with foot references (not gait 2, the stairstep, stairs or trajectory-free walking)".into(),
                    ));
                }
                Some(walk_proposal(path, &model, o.preset, [gait.step_length, 0.0, 0.0], w.horizon, w.standing_knots, p.contact_gains)?)
            }
        };
        let walking = Walking {
            schedule,
            feet: p.feet.clone(),
            horizon: Some(loco.horizon),
            dt,
            end_time: end_knot as f64 * dt,
            placements_planned: com_goal.is_none(),
            com_goal,
            memory,
        };
        Ok(Self {
            options: o,
            model,
            ocp: loco.ocp,
            hand: None,
            walking: Some(walking),
            motion: TargetMotion::Static([0.0; 3]),
            x0,
            plant,
            hand_frame: None,
            elbow_frame: None,
            capsule_radius: 0.0,
        })
    }

    /// The OCP's shared pieces (for building the MPC).
    pub fn ocp(&self) -> &Ocp {
        &self.ocp
    }

    /// The pole of the scenario (world frame), if any.
    pub fn pole(&self) -> Option<Pole> {
        self.plant.pole
    }
}
