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

use crate::error::{ControlError, Result};
use crate::plant::{PlantConfig, PoleGeometry};
use memmo_dynamics as md;
use memmo_dynamics::{Model, Preset};
use memmo_mpc::ocp::{avoid, reach, AvoidParams, ManipulationOcp, Ocp, Pole, ReachParams};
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
}

impl std::str::FromStr for ScenarioKind {
    type Err = ControlError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "reach" => Ok(Self::Reach),
            "avoid" => Ok(Self::Avoid),
            "stand" => Ok(Self::Stand),
            _ => Err(ControlError::InvalidArgument(format!("unknown scenario '{s}' (reach, avoid or stand)"))),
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
    /// A model to use instead of loading the preset.
    pub model: Option<Arc<Model>>,
}

impl Default for ScenarioOptions {
    fn default() -> Self {
        Self { kind: ScenarioKind::Reach, preset: Preset::TalosWb22, target: None, motion: None, period: 4.0, pole: [0.6, 0.3], model: None }
    }
}

/// A built scenario.
#[derive(Debug)]
pub struct Scenario {
    /// The options it was built from.
    pub options: ScenarioOptions,
    /// The robot model.
    pub model: Arc<Model>,
    /// The OCP (problem, warm start, cost handles, hand residual and, for avoid, the capsule pair).
    pub ocp: ManipulationOcp,
    /// The target's motion.
    pub motion: TargetMotion,
    /// The initial state of the robot (and of the OCP).
    pub x0: DVector<f64>,
    /// The plant's scene.
    pub plant: PlantConfig,
    /// Hand frame.
    pub hand_frame: String,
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
            ScenarioKind::Avoid => {
                let mut p = if free_flyer { AvoidParams::wb22() } else { AvoidParams::default() };
                p.reach.model = Some(model.clone());
                p.pole = Pole { x: o.pole[0], y: o.pole[1], ..Pole::default() };
                let z = if free_flyer { 1.0 } else { 1.0 - wb22_base_height()? };
                let center = o.target.unwrap_or([0.65, 0.3, z]);
                let motion = match &o.motion {
                    Some(m) => TargetMotion::parse(m, center)?,
                    None => TargetMotion::Sine { center, axis: 1, amplitude: 0.4, period: o.period },
                };
                p.reach.target = Some(motion.at(0.0));
                let capsule = p.pole.capsule(&model)?;
                plant.pole = Some(PoleGeometry {
                    x: capsule.a.x,
                    y: capsule.a.y,
                    z_min: capsule.a.z.min(capsule.b.z),
                    z_max: capsule.a.z.max(capsule.b.z),
                    radius: capsule.radius,
                });
                let elbow = p.elbow_frame.clone();
                let radius = p.capsule_radius;
                (avoid(&p)?, motion, Some(elbow), radius)
            }
        };
        let x0 = ocp.ocp.x0.clone();
        let hand_frame = "gripper_left_joint".to_string();
        Ok(Self { options: o, model, ocp, motion, x0, plant, hand_frame, elbow_frame: elbow, capsule_radius: radius })
    }

    /// The OCP's shared pieces (for building the MPC).
    pub fn ocp(&self) -> &Ocp {
        &self.ocp.ocp
    }

    /// The pole of the scenario (world frame), if any.
    pub fn pole(&self) -> Option<PoleGeometry> {
        self.plant.pole
    }
}
