//! Hand reaching (thesis Sec. 4.3) and reaching around an obstacle (Sec. 7.3): the `reach` and
//! `avoid` builders.
//!
//! Running cost: `w_x l^x + w_u l^u + w_r l^r + w_b l^b + w_com l^com (+ w_col l^col)`, terminal
//! cost the same without `l^u` and `l^b` (Tables 4.1, 7.1):
//! * `l^x = 0.5 (x (-) x0)^T B_x (x (-) x0)` (B_x of Table 4.2 / 7.2),
//! * `l^u`: `0.5 |u - u_qs|^2` with the quasi-static torque `u_qs` at `x0` for a free-flyer
//!   model (both soles in 6D contact), `0.5 |u - g(q)|^2` (Crocoddyl `ResidualModelControlGrav`)
//!   for the fixed-base arm; [`ControlRegularization`] overrides,
//! * `l^r = a_L(p_hand(q) - r*)`, `a_L(s) = log(1 + |s|^2 / alpha)`, alpha = 0.2^2,
//! * `l^b`: quadratic barrier on the joint position and velocity limits,
//! * `l^com = 0.5 |c(q) - c(q0)|^2` (free-flyer models only),
//! * `l^col` (avoid): `0.5 (|r| - alpha)^2` for `|r| < alpha`, `r` the vector between the closest
//!   points of the forearm capsule and pole axes (7.1). By default `alpha = d_min` = 0.15 m: the
//!   cost starts when the forearm axis comes within 15 cm of the pole's axis ("less than 15 cm
//!   away from the center of the pole", Sec. 7.4.2), at 8 cm of surface clearance;
//!   [`CollisionThreshold::Surface`] gives `alpha = d_min + r_capsule + r_pole` = 0.22 m (the
//!   anchor `croc_reach6_collision.cpp`).
//!
//! Frames: the hand target `r*` and the pole are in the world frame. For `talos-arm6` the base is
//! fixed at the origin, so world = base frame (the pole axis at x 0.6, y 0.3 runs from z -1 to 1
//! by default, i.e. about floor to 2 m); for `talos-wb22` the world is the floor frame of
//! `half_sitting` (base at z = 1.02, soles at z = 0; the pole runs from z 0 to 2 by default).

use super::common::{
    action_model, add, check_horizon, check_positive, check_weight, initial_state, kinematics, limits_cost, load_model, quasi_static, six_d_contacts,
    xreg_cost, Ocp, StateWeights,
};
use crate::activation::Activation;
use crate::actuation::Actuation;
use crate::cost::{CostModelResidual, CostModelSum};
use crate::error::{check_vec, MpcError, Result};
use crate::residual::{Capsule, ResidualCapsulePair, ResidualCoMPosition, ResidualControl, ResidualControlGrav, ResidualFrameTranslation, ResidualModel};
use crate::state::StateMultibody;
use memmo_dynamics as md;
use memmo_dynamics::{Data, Model, Preset};
pub use memmo_scenario::CollisionThreshold;
use memmo_scenario::{AvoidScenario, HandActivation};
use nalgebra::DVector;
use std::sync::Arc;

/// Weights of the reaching costs (`*_terminal` for the terminal knot; 0 leaves a term out).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachWeights {
    /// State regularisation `l^x`.
    pub xreg: f64,
    /// Terminal `l^x`.
    pub xreg_terminal: f64,
    /// Control regularisation `l^u` (running only).
    pub ureg: f64,
    /// Hand translation `l^r`.
    pub hand: f64,
    /// Terminal `l^r`.
    pub hand_terminal: f64,
    /// Kinematic limits `l^b`.
    pub limits: f64,
    /// Terminal `l^b` (the thesis has none).
    pub limits_terminal: f64,
    /// CoM tracking `l^com` (free-flyer models only).
    pub com: f64,
    /// Terminal `l^com`.
    pub com_terminal: f64,
}

impl ReachWeights {
    /// Thesis Table 4.1.
    pub fn table_4_1() -> Self {
        Self {
            xreg: 0.02,
            xreg_terminal: 0.02,
            ureg: 0.001,
            hand: 25.0,
            hand_terminal: 250.0,
            limits: 1000.0,
            limits_terminal: 0.0,
            com: 500.0,
            com_terminal: 500.0,
        }
    }
    /// Thesis Table 7.1 (without the collision column).
    pub fn table_7_1() -> Self {
        Self {
            xreg: 0.02,
            xreg_terminal: 0.02,
            ureg: 0.01,
            hand: 5.0,
            hand_terminal: 50.0,
            limits: 1000.0,
            limits_terminal: 0.0,
            com: 500.0,
            com_terminal: 500.0,
        }
    }
    fn check(&self) -> Result<()> {
        for (n, w) in [
            ("xreg", self.xreg),
            ("xreg_terminal", self.xreg_terminal),
            ("ureg", self.ureg),
            ("hand", self.hand),
            ("hand_terminal", self.hand_terminal),
            ("limits", self.limits),
            ("limits_terminal", self.limits_terminal),
            ("com", self.com),
            ("com_terminal", self.com_terminal),
        ] {
            check_weight(n, w)?;
        }
        Ok(())
    }
}

/// The control-regularisation residual.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlRegularization {
    /// `u - u_qs(x0)` for free-flyer models, `S^T u - g(q)` for fixed-base models.
    #[default]
    Auto,
    /// `u - u_qs(x0)`: the constant quasi-static (gravity-compensating) torque of the initial state.
    QuasiStatic,
    /// `S^T u - g(q)` (Crocoddyl `ResidualModelControlGrav`; fixed-base models only).
    Gravity,
}

/// Parameters of [`reach`] (defaults: thesis Sec. 4.3, `talos-wb22`, Tables 4.1 and 4.2).
#[derive(Clone, Debug)]
pub struct ReachParams {
    /// Robot preset (`TalosWb22` or `TalosArm6`).
    pub robot: Preset,
    /// A model to use instead of loading the preset.
    pub model: Option<Arc<Model>>,
    /// Initial state (default `(half_sitting, 0)`).
    pub x0: Option<Vec<f64>>,
    /// Number of running knots (100).
    pub horizon: usize,
    /// Time step (0.01 s).
    pub dt: f64,
    /// Hand target in the world frame; default: the hand at `x0` + (0.2, 0.1, 0.1) (the anchors'
    /// reach22 target).
    pub target: Option<[f64; 3]>,
    /// Hand frame (`gripper_left_joint`).
    pub hand_frame: String,
    /// `alpha` of the log activation `a_L` of the hand cost (0.2^2 = 0.04); `None`: quadratic.
    pub hand_alpha: Option<f64>,
    /// Cost weights (Table 4.1).
    pub weights: ReachWeights,
    /// `B_x` (Table 4.2).
    pub state_weights: StateWeights,
    /// Control regularisation.
    pub control: ControlRegularization,
    /// Sole frames in 6D contact (free-flyer models).
    pub feet: [String; 2],
    /// Baumgarte gains `[Kp, Kd]` of the contacts (`[0, 50]`).
    pub contact_gains: [f64; 2],
    /// Safety margin on the joint position limits (0).
    pub limits_margin: f64,
    /// Safety margin on the joint velocity limits (0).
    pub velocity_limits_margin: f64,
}

impl Default for ReachParams {
    fn default() -> Self {
        Self {
            robot: Preset::TalosWb22,
            model: None,
            x0: None,
            horizon: 100,
            dt: 0.01,
            target: None,
            hand_frame: "gripper_left_joint".into(),
            hand_alpha: Some(0.04),
            weights: ReachWeights::table_4_1(),
            state_weights: StateWeights::table_4_2(),
            control: ControlRegularization::Auto,
            feet: ["left_sole_link".into(), "right_sole_link".into()],
            contact_gains: [0.0, 50.0],
            limits_margin: 0.0,
            velocity_limits_margin: 0.0,
        }
    }
}

/// The obstacle of the avoid experiments: the scenario crate's vertical pole, in the OCP's world
/// frame (the fixed-base arm's world is its base frame: the default pole spans -1 to 1 m there;
/// [`AvoidParams::wb22`] stands it on the floor, 0 to 2 m).
pub use memmo_scenario::Pole;

fn pole_capsule(p: &Pole) -> Result<Capsule> {
    p.check().map_err(|e| MpcError::InvalidArgument(e.to_string()))?;
    Capsule::vertical_pole(p.x, p.y, p.z_min(), p.z_max(), p.radius)
}

/// Parameters of [`avoid`] (defaults: thesis Sec. 7.3, `talos-arm6`, Tables 7.1 and 7.2).
#[derive(Clone, Debug)]
pub struct AvoidParams {
    /// The reaching part; its defaults here: `talos-arm6`, Table 7.1 weights, Table 7.2 `B_x`,
    /// target (0.4, 0.3, 0.0) for the arm (base frame) and (0.4, 0.3, 1.0) for a free flyer
    /// (world) when `target` is `None`.
    pub reach: ReachParams,
    /// Whether the collision term is in the problem (it can also be switched at run time
    /// through the `collision` cost handle).
    pub collision: bool,
    /// The obstacle.
    pub pole: Pole,
    /// Frame at the elbow end of the forearm capsule (`arm_left_4_joint`).
    pub elbow_frame: String,
    /// Forearm capsule radius (0.05 m).
    pub capsule_radius: f64,
    /// Distance below which the collision cost is active (0.15 m), measured as `threshold` says.
    pub d_min: f64,
    /// How `d_min` is measured: from the pole's axis (the default) or from its surface.
    pub threshold: CollisionThreshold,
    /// Running collision weight (10000).
    pub collision_weight: f64,
    /// Terminal collision weight (10000).
    pub collision_weight_terminal: f64,
}

impl Default for AvoidParams {
    /// `talos-arm6` with the scenario crate's parameters ([`AvoidScenario::arm6`], Table 7.1)
    /// and Table 7.2's `B_x`.
    fn default() -> Self {
        let mut p = Self {
            reach: ReachParams {
                robot: Preset::TalosArm6,
                weights: ReachWeights::table_7_1(),
                state_weights: StateWeights::table_7_2(),
                ..ReachParams::default()
            },
            collision: true,
            pole: Pole::default(),
            elbow_frame: String::new(),
            capsule_radius: 0.0,
            d_min: 0.0,
            threshold: CollisionThreshold::Axis,
            collision_weight: 0.0,
            collision_weight_terminal: 0.0,
        };
        p.set_scenario(&AvoidScenario::arm6());
        p
    }
}

impl AvoidParams {
    /// The collision cost's NormBarrier threshold on the forearm-pole axis distance.
    pub fn collision_alpha(&self) -> f64 {
        self.threshold.alpha(self.d_min, self.capsule_radius, self.pole.radius)
    }

    /// The surface clearance forearm capsule - pole at which the collision cost starts.
    pub fn activation_clearance(&self) -> f64 {
        self.threshold.activation_clearance(self.d_min, self.capsule_radius, self.pole.radius)
    }

    /// The defaults for `talos-wb22` (free flyer, both soles in contact, CoM cost).
    pub fn wb22() -> Self {
        let mut p = Self::default();
        p.reach.robot = Preset::TalosWb22;
        p.set_scenario(&AvoidScenario::wb22());
        p.pole = Pole::on_floor();
        p
    }

    /// Takes the grid, weights, forearm capsule and hand cost of a scenario description (a
    /// library's `ocp_params`); the CoM weight and the soles only when it gives them (the
    /// free flyer's). The pole, the robot, the model and `x0` are left as they are.
    pub fn set_scenario(&mut self, s: &AvoidScenario) {
        let r = &mut self.reach;
        r.horizon = s.horizon;
        r.dt = s.dt;
        let w = &mut r.weights;
        (w.xreg, w.xreg_terminal) = s.xreg.pair();
        w.ureg = s.ureg;
        (w.hand, w.hand_terminal) = s.hand.pair();
        w.limits = s.limits;
        if let Some(c) = s.com {
            (w.com, w.com_terminal) = c.pair();
        }
        if let Some(feet) = &s.contacts {
            r.feet = feet.clone();
        }
        r.hand_frame = s.hand_frame.clone();
        r.hand_alpha = match s.hand_activation {
            HandActivation::QuadFlatLog => Some(s.alpha),
            HandActivation::Quadratic => None,
        };
        (self.collision_weight, self.collision_weight_terminal) = s.collision.pair();
        self.d_min = s.d_min;
        self.threshold = s.collision_threshold;
        self.elbow_frame = s.capsule.from.clone();
        self.capsule_radius = s.capsule.radius;
    }
}

/// A reach / avoid problem.
#[derive(Debug)]
pub struct ManipulationOcp {
    /// The problem and its warm start. Cost names: `xreg`, `ureg`, `hand`, `limits`, `com`
    /// (free flyer), `collision` (avoid).
    pub ocp: Ocp,
    /// The hand target (world).
    pub target: [f64; 3],
    /// The collision residual (avoid), shared by every knot: its reference is the pole axis.
    pub collision: Option<Arc<ResidualCapsulePair>>,
    /// NormBarrier threshold on the axis distance ([`AvoidParams::collision_alpha`]; avoid).
    pub collision_threshold: Option<f64>,
    /// The shared hand residual (its reference is the target).
    pub hand: Arc<ResidualFrameTranslation>,
}

impl ManipulationOcp {
    /// Changes the hand target at every knot.
    pub fn set_target(&mut self, target: [f64; 3]) -> Result<()> {
        self.hand.set_reference(&target)?;
        self.target = target;
        Ok(())
    }

    /// Signed surface distances forearm capsule - pole along a state trajectory (avoid only).
    pub fn clearances(&self, xs: &[DVector<f64>]) -> Result<Vec<f64>> {
        let pair = self.collision.as_ref().ok_or_else(|| MpcError::InvalidArgument("this problem has no collision pair".into()))?;
        trajectory_clearances(&self.ocp.model, pair, xs)
    }
}

/// Signed surface distances of a capsule pair along a trajectory.
pub fn trajectory_clearances(model: &Model, pair: &ResidualCapsulePair, xs: &[DVector<f64>]) -> Result<Vec<f64>> {
    let mut d = Data::new(model);
    xs.iter()
        .enumerate()
        .map(|(k, x)| {
            check_vec(&format!("xs[{k}]"), x.as_slice(), model.nq + model.nv)?;
            md::forward_kinematics(model, &mut d, &x.as_slice()[..model.nq])?;
            Ok(pair.distance(&d))
        })
        .collect()
}

/// The whole-body reaching OCP of thesis Sec. 4.3.
pub fn reach(p: &ReachParams) -> Result<ManipulationOcp> {
    build(p, None)
}

/// The reaching OCP with the capsule-pole collision cost of thesis Sec. 7.3.
pub fn avoid(p: &AvoidParams) -> Result<ManipulationOcp> {
    check_positive("capsule_radius", p.capsule_radius)?;
    if !(p.pole.radius >= 0.0 && p.pole.radius.is_finite()) {
        return Err(MpcError::InvalidArgument(format!("the pole radius must be finite and >= 0, got {}", p.pole.radius)));
    }
    if !(p.d_min.is_finite() && p.d_min >= 0.0) {
        return Err(MpcError::InvalidArgument(format!("d_min must be finite and >= 0, got {}", p.d_min)));
    }
    if p.collision && p.activation_clearance() < 0.0 {
        // the cost would act only once the capsules overlap
        return Err(MpcError::InvalidArgument(format!(
            "d_min = {} from the pole's axis is below r_capsule + r_pole = {}: the collision cost would start inside the collision",
            p.d_min,
            p.capsule_radius + p.pole.radius
        )));
    }
    check_weight("collision", p.collision_weight)?;
    check_weight("collision_terminal", p.collision_weight_terminal)?;
    let mut reach = p.reach.clone();
    if reach.target.is_none() {
        let model = load_model(reach.robot, &reach.model)?;
        reach.target = Some(if model.has_free_flyer() { [0.4, 0.3, 1.0] } else { [0.4, 0.3, 0.0] });
        reach.model = Some(model);
    }
    build(&reach, Some(p))
}

fn build(p: &ReachParams, avoid: Option<&AvoidParams>) -> Result<ManipulationOcp> {
    check_horizon(p.horizon, p.dt)?;
    p.weights.check()?;
    if let Some(a) = p.hand_alpha {
        check_positive("hand_alpha", a)?;
    }
    let model = load_model(p.robot, &p.model)?;
    let ff = model.has_free_flyer();
    let x0 = initial_state(&model, &p.x0)?;
    let q0 = x0.rows(0, model.nq).into_owned();
    let pin0 = kinematics(&model, q0.as_slice())?;
    let state = StateMultibody::new(model.clone());
    let actuation = if ff { Actuation::FloatingBase } else { Actuation::Full };
    let hand = model.frame_id(&p.hand_frame)?;
    let mut frames = vec![(p.hand_frame.clone(), hand)];

    // Contacts (free flyer): both soles at their x0 placements.
    let contacts = if ff {
        let mut cs = Vec::new();
        for f in &p.feet {
            let id = model.frame_id(f)?;
            frames.push((f.clone(), id));
            cs.push((f.clone(), id, pin0.o_mf[id], true));
        }
        Some(six_d_contacts(&model, &cs, p.contact_gains)?)
    } else {
        None
    };

    let target = match p.target {
        Some(t) => {
            check_vec("target", &t, 3)?;
            t
        }
        None => {
            let h = pin0.o_mf[hand].translation;
            [h.x + 0.2, h.y + 0.1, h.z + 0.1]
        }
    };

    // Shared residuals.
    let wx = p.state_weights.vector(&model)?;
    let xreg = xreg_cost(&state, &x0, &wx)?;
    let limits = limits_cost(&state, p.limits_margin, p.velocity_limits_margin)?;
    let hand_res = Arc::new(ResidualFrameTranslation::new(&model, hand, target)?);
    let hand_act = match p.hand_alpha {
        Some(alpha) => Activation::QuadFlatLog { alpha },
        None => Activation::Quad,
    };
    let hand_cost = CostModelResidual::new(hand_res.clone(), hand_act)?;
    let u_qs = quasi_static(&state, actuation, contacts.clone(), &x0)?;
    let control = match (p.control, ff) {
        (ControlRegularization::Auto, true) | (ControlRegularization::QuasiStatic, _) => ControlRegularization::QuasiStatic,
        (ControlRegularization::Auto, false) | (ControlRegularization::Gravity, false) => ControlRegularization::Gravity,
        (ControlRegularization::Gravity, true) => {
            return Err(MpcError::InvalidArgument(
                "gravity-compensation control regularisation (S^T u - g(q)) needs a fixed-base model; use QuasiStatic".into(),
            ))
        }
    };
    let ureg = match control {
        ControlRegularization::Gravity => CostModelResidual::quad(Arc::new(ResidualControlGrav::new(model.nv))),
        _ => CostModelResidual::quad(Arc::new(ResidualControl::new(u_qs.as_slice())?)),
    };
    let com = if ff {
        let c0 = md::center_of_mass(&model, &mut Data::new(&model), q0.as_slice())?;
        Some(CostModelResidual::quad(Arc::new(ResidualCoMPosition::new([c0.x, c0.y, c0.z])?)))
    } else {
        None
    };
    let (collision, collision_cost, threshold) = match avoid {
        Some(a) if a.collision => {
            let elbow = model.frame_id(&a.elbow_frame)?;
            frames.push((a.elbow_frame.clone(), elbow));
            let arm = Capsule::between_frames(&model, elbow, hand, a.capsule_radius)?;
            let pair = Arc::new(ResidualCapsulePair::new(&model, arm, pole_capsule(&a.pole)?)?);
            let alpha = a.collision_alpha();
            let cost = CostModelResidual::new(pair.clone(), Activation::NormBarrier { alpha })?;
            (Some(pair), Some(cost), Some(alpha))
        }
        _ => (None, None, None),
    };

    let w = &p.weights;
    let knot_costs = |terminal: bool| -> Result<CostModelSum> {
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &xreg, if terminal { w.xreg_terminal } else { w.xreg })?;
        if !terminal {
            add(&mut c, "ureg", &ureg, w.ureg)?;
        }
        add(&mut c, "hand", &hand_cost, if terminal { w.hand_terminal } else { w.hand })?;
        add(&mut c, "limits", &limits, if terminal { w.limits_terminal } else { w.limits })?;
        if let Some(com) = &com {
            add(&mut c, "com", com, if terminal { w.com_terminal } else { w.com })?;
        }
        if let (Some(col), Some(a)) = (&collision_cost, avoid) {
            add(&mut c, "collision", col, if terminal { a.collision_weight_terminal } else { a.collision_weight })?;
        }
        Ok(c)
    };
    let mut running = Vec::with_capacity(p.horizon);
    for _ in 0..p.horizon {
        running.push(action_model(&state, actuation, contacts.clone(), knot_costs(false)?, p.dt)?);
    }
    let terminal = action_model(&state, actuation, contacts.clone(), knot_costs(true)?, 0.0)?;
    // The warm-start torque: the quasi-static torque (gravity compensation g(q0) for the arm).
    let ocp = Ocp::assemble(model, x0, running, terminal, u_qs, frames, p.dt)?;
    Ok(ManipulationOcp { ocp, target, collision, collision_threshold: threshold, hand: hand_res })
}
