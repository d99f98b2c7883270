//! Trajectory-free walking for push recovery (thesis Sec. 6.2.1): the `push` builder on
//! `talos-legs14`.
//!
//! Costs (Table 6.1; `l^x`, `l^u`, `l^b` as in walk, Table 5.2's `B_x`):
//! * foot height `l^z = a_L(z_foot - z_ground)` (6.1), in double support (it acts on the landing
//!   state), 1000 / 1000,
//! * foot rotation `l^R = 0.5 |log(R_foot)|^2` on the flying foot and on both feet in double
//!   support, 1000 / 1000,
//! * wrench tracking 0.001 and CoP (5.5) 10 on the feet in contact, as walk,
//! * high-fly `0.5 |v_xy exp(-gamma z)|^2` (6.2, gamma = 300) on the flying foot, 1000 / 1000,
//! * feet collision (6.3): 9 pairs toe/centre/heel, `0.5 max(d_m - d, 0)^2`, d_m = 0.2 m,
//!   3000 / 3000,
//! * CoM velocity `0.5 |dc/dt|^2` (6.6) 500 / 500, terminal CoM `a_1(c - c*)` (6.4)-(6.5)
//!   with eps = 0.01, weight 100, `c* = c(x0) + (1, 0, 0)`.
//!
//! Gait: DS 0.2 s, SS 0.8 s, alternating steps without foot references (the contact placements
//! of the schedule only matter with a non-zero Baumgarte position gain).

use super::common::{add, check_horizon, check_positive, limits_cost, xreg_cost, StateWeights};
use super::gait::{Foot, KnotCosts, KnotInfo, LocomotionHorizon, Schedule, Steps};
use super::walk::{assemble_locomotion, check_weights, knots_of, loco_base, ContactCostParams, ContactCosts, LocomotionOcp};
use crate::activation::Activation;
use crate::cost::{CostModelResidual, CostModelSum};
use crate::error::{check_vec, Result};
use crate::residual::{
    ResidualCoMPosition, ResidualCoMVelocity, ResidualControl, ResidualFootHeight, ResidualFrameRotation, ResidualHighFly, ResidualPointDistances,
};
use memmo_dynamics as md;
use memmo_dynamics::spatial::Mat3;
use memmo_dynamics::{Data, Model};
use nalgebra::DVector;
use std::sync::Arc;

/// Weights of the push-recovery OCP (Table 6.1; 0 leaves a term out).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PushWeights {
    /// `l^x` (Sec. 5.2 value).
    pub xreg: f64,
    /// Terminal `l^x`.
    pub xreg_terminal: f64,
    /// `l^u`.
    pub ureg: f64,
    /// `l^b`.
    pub limits: f64,
    /// Foot height `l^z`.
    pub height: f64,
    /// Terminal `l^z`.
    pub height_terminal: f64,
    /// Foot rotation `l^R`.
    pub rotation: f64,
    /// Terminal `l^R`.
    pub rotation_terminal: f64,
    /// Wrench tracking `l^lambda`.
    pub wrench: f64,
    /// CoP `l^cop`.
    pub cop: f64,
    /// High-fly `l^fly`.
    pub high_fly: f64,
    /// Terminal `l^fly`.
    pub high_fly_terminal: f64,
    /// Feet collision `l^col`.
    pub feet_collision: f64,
    /// Terminal `l^col`.
    pub feet_collision_terminal: f64,
    /// Terminal CoM position `l^com`.
    pub com_terminal: f64,
    /// CoM velocity `l^vcom`.
    pub com_velocity: f64,
    /// Terminal `l^vcom`.
    pub com_velocity_terminal: f64,
}

impl Default for PushWeights {
    fn default() -> Self {
        Self {
            xreg: 0.1,
            xreg_terminal: 0.1,
            ureg: 0.005,
            limits: 1000.0,
            height: 1000.0,
            height_terminal: 1000.0,
            rotation: 1000.0,
            rotation_terminal: 1000.0,
            wrench: 0.001,
            cop: 10.0,
            high_fly: 1000.0,
            high_fly_terminal: 1000.0,
            feet_collision: 3000.0,
            feet_collision_terminal: 3000.0,
            com_terminal: 100.0,
            com_velocity: 500.0,
            com_velocity_terminal: 500.0,
        }
    }
}

/// Parameters of [`push`] (defaults: thesis Sec. 6.2.1 and 6.3.1).
#[derive(Clone, Debug)]
pub struct PushParams {
    /// A model to use instead of loading `talos-legs14`.
    pub model: Option<Arc<Model>>,
    /// Initial state (default `(half_sitting, 0)`).
    pub x0: Option<Vec<f64>>,
    /// Running knots (150).
    pub horizon: usize,
    /// Time step (0.01 s).
    pub dt: f64,
    /// Single-support duration (0.8 s).
    pub t_single: f64,
    /// Double-support duration (0.2 s).
    pub t_double: f64,
    /// Number of steps (`None`: walk until stopped).
    pub n_steps: Option<usize>,
    /// First swing foot (right).
    pub first_swing: Foot,
    /// Standing knots before the first step's double support (0).
    pub initial_standing_knots: usize,
    /// Terminal CoM target (world); default `c(x0) + com_offset`.
    pub com_target: Option<[f64; 3]>,
    /// Offset of the default CoM target (1 m forward).
    pub com_offset: [f64; 3],
    /// Cost weights (Table 6.1).
    pub weights: PushWeights,
    /// `B_x` (Table 5.2).
    pub state_weights: StateWeights,
    /// High-fly sensitivity to the foot height (300).
    pub gamma: f64,
    /// Ground height; default the mean sole height at `x0`.
    pub ground_height: Option<f64>,
    /// Feet-collision threshold `d_m` (0.2 m).
    pub feet_distance: f64,
    /// `alpha` of the foot-height `a_L` (0.04).
    pub height_alpha: f64,
    /// `eps` of the smooth absolute value `a_1` of the CoM cost (0.01).
    pub com_eps: f64,
    /// Foot rotation reference (identity).
    pub foot_rotation: Mat3,
    /// Wrench cone, `f_min`, sole size, CoP form.
    pub contact: ContactCostParams,
    /// Sole frames `[left, right]`.
    pub feet: [String; 2],
    /// Baumgarte gains (`[0, 50]`).
    pub contact_gains: [f64; 2],
    /// Safety margin on the joint position limits (0).
    pub limits_margin: f64,
}

impl Default for PushParams {
    fn default() -> Self {
        Self {
            model: None,
            x0: None,
            horizon: 150,
            dt: 0.01,
            t_single: 0.8,
            t_double: 0.2,
            n_steps: None,
            first_swing: Foot::Right,
            initial_standing_knots: 0,
            com_target: None,
            com_offset: [1.0, 0.0, 0.0],
            weights: PushWeights::default(),
            state_weights: StateWeights::table_5_2(),
            gamma: 300.0,
            ground_height: None,
            feet_distance: 0.2,
            height_alpha: 0.04,
            com_eps: 0.01,
            foot_rotation: Mat3::identity(),
            contact: ContactCostParams::default(),
            feet: ["left_sole_link".into(), "right_sole_link".into()],
            contact_gains: [0.0, 50.0],
            limits_margin: 0.0,
        }
    }
}

#[derive(Debug)]
struct PushCosts {
    xreg: CostModelResidual,
    ureg: CostModelResidual,
    limits: CostModelResidual,
    height: [CostModelResidual; 2],
    rotation: [CostModelResidual; 2],
    high_fly: [CostModelResidual; 2],
    collision: CostModelResidual,
    com_velocity: CostModelResidual,
    com: CostModelResidual,
    contact: ContactCosts,
    w: PushWeights,
}

impl KnotCosts for PushCosts {
    fn running(&self, info: &KnotInfo) -> Result<CostModelSum> {
        let w = &self.w;
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &self.xreg, w.xreg)?;
        add(&mut c, "ureg", &self.ureg, w.ureg)?;
        add(&mut c, "limits", &self.limits, w.limits)?;
        for foot in [Foot::Left, Foot::Right] {
            let (i, n) = (foot.index(), foot.name());
            if info.is_double() {
                add(&mut c, &format!("height_{n}"), &self.height[i], w.height)?;
                add(&mut c, &format!("rotation_{n}"), &self.rotation[i], w.rotation)?;
            } else if !info.contacts[i] {
                add(&mut c, &format!("rotation_{n}"), &self.rotation[i], w.rotation)?;
                add(&mut c, &format!("high_fly_{n}"), &self.high_fly[i], w.high_fly)?;
            }
        }
        self.contact.add(&mut c, info, w.wrench, w.cop)?;
        add(&mut c, "feet_collision", &self.collision, w.feet_collision)?;
        add(&mut c, "com_velocity", &self.com_velocity, w.com_velocity)?;
        Ok(c)
    }
    fn terminal(&self, info: &KnotInfo) -> Result<CostModelSum> {
        let w = &self.w;
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &self.xreg, w.xreg_terminal)?;
        for foot in [Foot::Left, Foot::Right] {
            let (i, n) = (foot.index(), foot.name());
            if info.contacts[i] {
                add(&mut c, &format!("height_{n}"), &self.height[i], w.height_terminal)?;
            } else {
                add(&mut c, &format!("high_fly_{n}"), &self.high_fly[i], w.high_fly_terminal)?;
            }
            add(&mut c, &format!("rotation_{n}"), &self.rotation[i], w.rotation_terminal)?;
        }
        add(&mut c, "feet_collision", &self.collision, w.feet_collision_terminal)?;
        add(&mut c, "com", &self.com, w.com_terminal)?;
        add(&mut c, "com_velocity", &self.com_velocity, w.com_velocity_terminal)?;
        Ok(c)
    }
}

/// The push-recovery OCP of thesis Sec. 6.2.1 and its receding-horizon helper.
pub fn push(p: &PushParams) -> Result<LocomotionOcp> {
    check_horizon(p.horizon, p.dt)?;
    let w = &p.weights;
    check_weights(&[
        ("xreg", w.xreg),
        ("xreg_terminal", w.xreg_terminal),
        ("ureg", w.ureg),
        ("limits", w.limits),
        ("height", w.height),
        ("height_terminal", w.height_terminal),
        ("rotation", w.rotation),
        ("rotation_terminal", w.rotation_terminal),
        ("wrench", w.wrench),
        ("cop", w.cop),
        ("high_fly", w.high_fly),
        ("high_fly_terminal", w.high_fly_terminal),
        ("feet_collision", w.feet_collision),
        ("feet_collision_terminal", w.feet_collision_terminal),
        ("com_terminal", w.com_terminal),
        ("com_velocity", w.com_velocity),
        ("com_velocity_terminal", w.com_velocity_terminal),
    ])?;
    check_positive("height_alpha", p.height_alpha)?;
    check_positive("com_eps", p.com_eps)?;
    check_positive("feet_distance", p.feet_distance)?;
    check_vec("com_offset", &p.com_offset, 3)?;
    check_vec("foot_rotation", p.foot_rotation.as_slice(), 9)?;
    let base = loco_base(&p.model, &p.x0, &p.feet, p.contact_gains)?;
    let model = base.model.clone();
    let n_double = knots_of(p.dt, p.t_double, "double-support")?;
    let n_single = knots_of(p.dt, p.t_single, "single-support")?;
    let ground = match p.ground_height {
        Some(g) => {
            check_vec("ground_height", &[g], 1)?;
            g
        }
        None => 0.5 * (base.feet0[0].translation.z + base.feet0[1].translation.z),
    };
    // No footstep plan: alternating steps in place (the contact placements are not used with
    // Kp = 0).
    let width = (base.feet0[0].translation - base.feet0[1].translation).y;
    let schedule = Schedule {
        initial_feet: base.feet0,
        steps: Steps::Periodic { step_length: 0.0, step_width: width, first: p.first_swing, count: p.n_steps },
        n_initial: p.initial_standing_knots,
        n_double,
        n_single,
        landing_height: 0.0,
        swing_apex: 0.0,
        weight: base.weight,
        f_min: p.contact.f_min,
    };
    schedule.check()?;
    let fids = [base.feet[0].1, base.feet[1].1];
    let com_target = match p.com_target {
        Some(t) => {
            check_vec("com_target", &t, 3)?;
            t
        }
        None => {
            let c0 = md::center_of_mass(&model, &mut Data::new(&model), &base.x0.as_slice()[..model.nq])?;
            [c0.x + p.com_offset[0], c0.y + p.com_offset[1], c0.z + p.com_offset[2]]
        }
    };
    let per_foot = |f: &dyn Fn(usize) -> Result<CostModelResidual>| -> Result<[CostModelResidual; 2]> { Ok([f(0)?, f(1)?]) };
    let height =
        per_foot(&|i| CostModelResidual::new(Arc::new(ResidualFootHeight::new(&model, fids[i], ground)?), Activation::QuadFlatLog { alpha: p.height_alpha }))?;
    let rotation = per_foot(&|i| Ok(CostModelResidual::quad(Arc::new(ResidualFrameRotation::new(&model, fids[i], p.foot_rotation)?))))?;
    let high_fly = per_foot(&|i| Ok(CostModelResidual::quad(Arc::new(ResidualHighFly::flat(&model, fids[i], p.gamma, ground)?))))?;
    let collision = CostModelResidual::new(
        Arc::new(ResidualPointDistances::feet(&model, fids[0], fids[1], p.contact.half_length)?),
        Activation::QuadraticBarrier { lb: DVector::from_element(9, p.feet_distance), ub: DVector::from_element(9, f64::INFINITY) },
    )?;
    let wx = p.state_weights.vector(&model)?;
    let costs = PushCosts {
        xreg: xreg_cost(&base.state, &base.x0, &wx)?,
        ureg: CostModelResidual::quad(Arc::new(ResidualControl::new(base.u_qs.as_slice())?)),
        limits: limits_cost(&base.state, p.limits_margin, 0.0)?,
        height,
        rotation,
        high_fly,
        collision,
        com_velocity: CostModelResidual::quad(Arc::new(ResidualCoMVelocity::new([0.0; 3])?)),
        com: CostModelResidual::new(Arc::new(ResidualCoMPosition::new(com_target)?), Activation::Smooth1Norm { eps: p.com_eps })?,
        contact: ContactCosts::new(&model, fids, p.contact)?,
        w: *w,
    };
    let horizon = LocomotionHorizon {
        state: base.state.clone(),
        schedule,
        costs: Arc::new(costs),
        feet: base.feet.clone(),
        gains: p.contact_gains,
        dt: p.dt,
        next: p.horizon,
    };
    assemble_locomotion(base, horizon, p.horizon, p.dt)
}
