//! Walking with foot references (thesis Sec. 5.2): the `walk` builder on `talos-legs14`.
//!
//! Running cost (Table 5.1): `0.1 l^x + 0.005 l^u + 1000 l^p + 1000 l^b + 0.001 l^lambda +
//! 10 l^cop`, terminal `0.1 l^x + 1000 l^p`:
//! * `l^p = a_L(log6(p*^-1 p(q)))` (5.1) for the swing foot along its minimum-jerk Bezier
//!   reference, and for both feet in double support (the thesis' heuristic),
//! * `l^lambda = 0.5 |A_c (lambda - lambda*(t))|^2` (5.4) for each foot in contact, `A_c` the
//!   17 x 6 cone of (5.3) (friction `mu`, sole half-sizes L, W), `lambda* = (0, 0, f*(t), 0, 0, 0)`
//!   of Fig. 5.1 (see [`super::gait`]), LOCAL wrenches,
//! * `l^cop = 0.5 |(-tau_y, tau_x) / (W f_z)|^2` (5.5) for each foot in contact,
//! * `l^x`, `l^u`, `l^b` as in reach with Table 5.2's `B_x`; `u_ref` the double-support
//!   quasi-static torque at `x0`.

use super::common::{
    add, check_horizon, check_positive, check_weight, initial_state, kinematics, limits_cost, load_model, quasi_static, six_d_contacts, xreg_cost, Ocp,
    StateWeights,
};
use super::gait::{Foot, Footstep, Gait, KnotCosts, KnotInfo, LocomotionHorizon, Schedule, Steps};
use crate::activation::Activation;
use crate::actuation::Actuation;
use crate::cost::{CostModelResidual, CostModelSum};
use crate::error::{MpcError, Result};
use crate::residual::{ResidualContactCoP, ResidualContactCoPRatio, ResidualContactWrenchCone, ResidualControl, ResidualFramePlacement, WrenchCone};
use crate::state::StateMultibody;
use memmo_dynamics::spatial::Mat3;
use memmo_dynamics::{FrameIndex, Model, Preset};
use nalgebra::DVector;
use std::sync::Arc;

/// The local CoP cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CopCost {
    /// Thesis (5.5): `0.5 |(-tau_y, tau_x) / (W f_z)|^2` (quadratic activation).
    #[default]
    Ratio,
    /// Crocoddyl's `ResidualModelContactCoPPosition` with a quadratic barrier (the CoP inside the
    /// sole box).
    Barrier,
}

/// Contact-wrench costs shared by walk, push and stairs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactCostParams {
    /// Friction coefficient of the wrench cone (0.7, the anchors' value; the thesis gives none).
    pub mu: f64,
    /// Minimal normal-force reference `f_min` of Fig. 5.1 (50 N, our choice).
    pub f_min: f64,
    /// Sole half-length L (0.10 m).
    pub half_length: f64,
    /// Sole half-width W (0.05 m).
    pub half_width: f64,
    /// The CoP cost form.
    pub cop: CopCost,
    /// Normal-force clamp of the (5.5) ratio (1 N).
    pub cop_fz_min: f64,
}

impl Default for ContactCostParams {
    fn default() -> Self {
        Self { mu: 0.7, f_min: 50.0, half_length: 0.10, half_width: 0.05, cop: CopCost::Ratio, cop_fz_min: 1.0 }
    }
}

/// Wrench-tracking and CoP terms for the feet in contact.
#[derive(Debug)]
pub(crate) struct ContactCosts {
    cone: WrenchCone,
    feet: [FrameIndex; 2],
    cop_costs: [CostModelResidual; 2],
}

impl ContactCosts {
    pub(crate) fn new(model: &Model, feet: [FrameIndex; 2], p: ContactCostParams) -> Result<Self> {
        check_positive("mu", p.mu)?;
        check_positive("foot half_length", p.half_length)?;
        check_positive("foot half_width", p.half_width)?;
        check_positive("cop_fz_min", p.cop_fz_min)?;
        let cone = WrenchCone::new(&Mat3::identity(), p.mu, [2.0 * p.half_length, 2.0 * p.half_width], 4, false, 0.0, f64::INFINITY)?;
        let cop = |f: FrameIndex| -> Result<CostModelResidual> {
            match p.cop {
                CopCost::Ratio => Ok(CostModelResidual::quad(Arc::new(ResidualContactCoPRatio::new(model, f, p.half_width, p.cop_fz_min)?))),
                CopCost::Barrier => {
                    let r = ResidualContactCoP::new(f, &Mat3::identity(), [2.0 * p.half_length, 2.0 * p.half_width])?;
                    CostModelResidual::new(Arc::new(r), Activation::QuadraticBarrier { lb: DVector::from_element(4, f64::NEG_INFINITY), ub: DVector::zeros(4) })
                }
            }
        };
        Ok(Self { cone, feet, cop_costs: [cop(feet[0])?, cop(feet[1])?] })
    }

    /// Adds `wrench_<foot>` (`|A_c (lambda - lambda*)|^2`) and `cop_<foot>` for the feet in contact.
    pub(crate) fn add(&self, c: &mut CostModelSum, info: &KnotInfo, w_wrench: f64, w_cop: f64) -> Result<()> {
        for foot in [Foot::Left, Foot::Right] {
            let i = foot.index();
            if !info.contacts[i] {
                continue;
            }
            let fref = [0.0, 0.0, info.force[i], 0.0, 0.0, 0.0];
            let wc = CostModelResidual::quad(Arc::new(ResidualContactWrenchCone::tracking(self.feet[i], &self.cone, fref)?));
            add(c, &format!("wrench_{}", foot.name()), &wc, w_wrench)?;
            add(c, &format!("cop_{}", foot.name()), &self.cop_costs[i], w_cop)?;
        }
        Ok(())
    }
}

/// Weights of the walking OCP (Table 5.1; 0 leaves a term out).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkWeights {
    /// `l^x`.
    pub xreg: f64,
    /// Terminal `l^x`.
    pub xreg_terminal: f64,
    /// `l^u`.
    pub ureg: f64,
    /// Foot placement `l^p`.
    pub foot: f64,
    /// Terminal `l^p`.
    pub foot_terminal: f64,
    /// Kinematic limits `l^b`.
    pub limits: f64,
    /// Wrench-cone tracking `l^lambda`.
    pub wrench: f64,
    /// Local CoP `l^cop`.
    pub cop: f64,
}

impl Default for WalkWeights {
    fn default() -> Self {
        Self { xreg: 0.1, xreg_terminal: 0.1, ureg: 0.005, foot: 1000.0, foot_terminal: 1000.0, limits: 1000.0, wrench: 0.001, cop: 10.0 }
    }
}

/// Parameters of [`walk`] (defaults: thesis Sec. 5.2, `talos-legs14`, gait 1 of Table 5.3).
#[derive(Clone, Debug)]
pub struct WalkParams {
    /// A model to use instead of loading `talos-legs14`.
    pub model: Option<Arc<Model>>,
    /// Initial state (default `(half_sitting, 0)`).
    pub x0: Option<Vec<f64>>,
    /// Running knots of the preview (150).
    pub horizon: usize,
    /// Time step (0.01 s).
    pub dt: f64,
    /// Gait (Table 5.3 gait 1).
    pub gait: Gait,
    /// Number of steps (`None`: walk until stopped).
    pub n_steps: Option<usize>,
    /// Footsteps overriding the gait's periodic ones (e.g. a stairstep).
    pub footsteps: Option<Vec<Footstep>>,
    /// First swing foot (right).
    pub first_swing: Foot,
    /// Standing double-support knots before the walking cycle starts (0; Alg. 2 starts with a
    /// preview full of them: set it to `horizon`).
    pub initial_standing_knots: usize,
    /// Swing apex above the chord (0.05 m).
    pub swing_apex: f64,
    /// The landing reference is this far above the ground (thesis: 0.01 m).
    pub landing_height: f64,
    /// Cost weights (Table 5.1).
    pub weights: WalkWeights,
    /// `B_x` (Table 5.2).
    pub state_weights: StateWeights,
    /// `alpha` of the placement cost's `a_L` (0.04).
    pub foot_alpha: f64,
    /// Keep the placement cost on both feet in double support (thesis heuristic: true).
    pub foot_cost_in_double_support: bool,
    /// Wrench cone, `f_min`, sole size, CoP form.
    pub contact: ContactCostParams,
    /// Sole frames `[left, right]`.
    pub feet: [String; 2],
    /// Baumgarte gains (`[0, 50]`).
    pub contact_gains: [f64; 2],
    /// Safety margin on the joint position limits (0).
    pub limits_margin: f64,
}

impl Default for WalkParams {
    fn default() -> Self {
        Self {
            model: None,
            x0: None,
            horizon: 150,
            dt: 0.01,
            gait: Gait::gait1(),
            n_steps: None,
            footsteps: None,
            first_swing: Foot::Right,
            initial_standing_knots: 0,
            swing_apex: 0.05,
            landing_height: 0.01,
            weights: WalkWeights::default(),
            state_weights: StateWeights::table_5_2(),
            foot_alpha: 0.04,
            foot_cost_in_double_support: true,
            contact: ContactCostParams::default(),
            feet: ["left_sole_link".into(), "right_sole_link".into()],
            contact_gains: [0.0, 50.0],
            limits_margin: 0.0,
        }
    }
}

/// A walking problem and its receding-horizon helper.
#[derive(Debug)]
pub struct LocomotionOcp {
    /// The problem (timeline knots `0 .. horizon`) and its warm start. Cost names: `xreg`,
    /// `ureg`, `limits`, `foot_left` / `foot_right` (walk, stairs), `wrench_*`, `cop_*`, and for
    /// push `height_*`, `rotation_*`, `high_fly_*`, `feet_collision`, `com_velocity`, `com`
    /// (terminal); stairs `high_fly_*`.
    pub ocp: Ocp,
    /// Builds the models of future knots (Alg. 2) and shifts the problem.
    pub horizon: LocomotionHorizon,
}

impl LocomotionOcp {
    /// The knot information of the problem's knots `0 ..= T` (as built).
    pub fn knots(&self) -> Vec<KnotInfo> {
        (0..=self.ocp.problem.horizon()).map(|k| self.horizon.knot(k)).collect()
    }
}

/// Everything the three walking builders share: model, state, schedule, shared regularisations.
pub(crate) struct LocoBase {
    pub model: Arc<Model>,
    pub state: StateMultibody,
    pub x0: DVector<f64>,
    pub feet: [(String, FrameIndex); 2],
    pub feet0: [memmo_dynamics::SE3; 2],
    pub u_qs: DVector<f64>,
    pub weight: f64,
}

pub(crate) fn loco_base(model: &Option<Arc<Model>>, x0: &Option<Vec<f64>>, feet: &[String; 2], gains: [f64; 2]) -> Result<LocoBase> {
    let model = load_model(Preset::TalosLegs14, model)?;
    if !model.has_free_flyer() {
        return Err(MpcError::InvalidArgument("the walking OCPs need a free-flyer model".into()));
    }
    let x0 = initial_state(&model, x0)?;
    let pin = kinematics(&model, &x0.as_slice()[..model.nq])?;
    let lf = model.frame_id(&feet[0])?;
    let rf = model.frame_id(&feet[1])?;
    let feet0 = [pin.o_mf[lf], pin.o_mf[rf]];
    let state = StateMultibody::new(model.clone());
    let ds = six_d_contacts(&model, &[(feet[0].clone(), lf, feet0[0], true), (feet[1].clone(), rf, feet0[1], true)], gains)?;
    let u_qs = quasi_static(&state, Actuation::FloatingBase, Some(ds), &x0)?;
    let weight = model.total_mass() * model.gravity.linear.norm();
    Ok(LocoBase { model: model.clone(), state, x0, feet: [(feet[0].clone(), lf), (feet[1].clone(), rf)], feet0, u_qs, weight })
}

pub(crate) fn knots_of(dt: f64, t: f64, what: &str) -> Result<usize> {
    if !(t.is_finite() && t > 0.0) {
        return Err(MpcError::InvalidArgument(format!("the {what} duration must be positive, got {t}")));
    }
    let n = (t / dt).round() as usize;
    if n == 0 {
        return Err(MpcError::InvalidArgument(format!("the {what} duration {t} s is shorter than one knot (dt = {dt})")));
    }
    Ok(n)
}

/// Builds the problem over timeline knots `0 .. horizon` from a helper.
pub(crate) fn assemble_locomotion(base: LocoBase, horizon: LocomotionHorizon, t: usize, dt: f64) -> Result<LocomotionOcp> {
    let (running, terminal) = horizon.window(0, t)?;
    let frames = base.feet.to_vec();
    let ocp = Ocp::assemble(base.model, base.x0, running, terminal, base.u_qs, frames, dt)?;
    Ok(LocomotionOcp { ocp, horizon })
}

#[derive(Debug)]
struct WalkCosts {
    model: Arc<Model>,
    xreg: CostModelResidual,
    ureg: CostModelResidual,
    limits: CostModelResidual,
    contact: ContactCosts,
    feet: [FrameIndex; 2],
    w: WalkWeights,
    alpha: f64,
    in_ds: bool,
}

impl WalkCosts {
    fn placement(&self, c: &mut CostModelSum, info: &KnotInfo, foot: Foot, w: f64) -> Result<()> {
        let r = ResidualFramePlacement::new(&self.model, self.feet[foot.index()], info.references[foot.index()])?;
        let cost = CostModelResidual::new(Arc::new(r), Activation::QuadFlatLog { alpha: self.alpha })?;
        add(c, &format!("foot_{}", foot.name()), &cost, w)
    }
}

impl KnotCosts for WalkCosts {
    fn running(&self, info: &KnotInfo) -> Result<CostModelSum> {
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &self.xreg, self.w.xreg)?;
        add(&mut c, "ureg", &self.ureg, self.w.ureg)?;
        add(&mut c, "limits", &self.limits, self.w.limits)?;
        for foot in [Foot::Left, Foot::Right] {
            let swing = info.swing() == Some(foot);
            if swing || (self.in_ds && info.is_double()) {
                self.placement(&mut c, info, foot, self.w.foot)?;
            }
        }
        self.contact.add(&mut c, info, self.w.wrench, self.w.cop)?;
        Ok(c)
    }
    fn terminal(&self, info: &KnotInfo) -> Result<CostModelSum> {
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &self.xreg, self.w.xreg_terminal)?;
        for foot in [Foot::Left, Foot::Right] {
            self.placement(&mut c, info, foot, self.w.foot_terminal)?;
        }
        Ok(c)
    }
}

/// Checks the weights of a struct given as (name, value) pairs.
pub(crate) fn check_weights(ws: &[(&str, f64)]) -> Result<()> {
    for (n, w) in ws {
        check_weight(n, *w)?;
    }
    Ok(())
}

/// The walking OCP of thesis Sec. 5.2 over the first `horizon` knots of the gait's timeline, and
/// the helper that builds the following knots.
pub fn walk(p: &WalkParams) -> Result<LocomotionOcp> {
    check_horizon(p.horizon, p.dt)?;
    let w = &p.weights;
    check_weights(&[
        ("xreg", w.xreg),
        ("xreg_terminal", w.xreg_terminal),
        ("ureg", w.ureg),
        ("foot", w.foot),
        ("foot_terminal", w.foot_terminal),
        ("limits", w.limits),
        ("wrench", w.wrench),
        ("cop", w.cop),
    ])?;
    check_positive("foot_alpha", p.foot_alpha)?;
    let base = loco_base(&p.model, &p.x0, &p.feet, p.contact_gains)?;
    let n_double = knots_of(p.dt, p.gait.t_double, "double-support")?;
    let n_single = knots_of(p.dt, p.gait.t_single, "single-support")?;
    let steps = match &p.footsteps {
        Some(list) => Steps::Planned(list.clone()),
        None => Steps::Periodic { step_length: p.gait.step_length, step_width: p.gait.step_width, first: p.first_swing, count: p.n_steps },
    };
    let schedule = Schedule {
        initial_feet: base.feet0,
        steps,
        n_initial: p.initial_standing_knots,
        n_double,
        n_single,
        landing_height: p.landing_height,
        swing_apex: p.swing_apex,
        weight: base.weight,
        f_min: p.contact.f_min,
    };
    schedule.check()?;
    let wx = p.state_weights.vector(&base.model)?;
    let fids = [base.feet[0].1, base.feet[1].1];
    let costs = WalkCosts {
        model: base.model.clone(),
        xreg: xreg_cost(&base.state, &base.x0, &wx)?,
        ureg: CostModelResidual::quad(Arc::new(ResidualControl::new(base.u_qs.as_slice())?)),
        limits: limits_cost(&base.state, p.limits_margin, 0.0)?,
        contact: ContactCosts::new(&base.model, fids, p.contact)?,
        feet: fids,
        w: *w,
        alpha: p.foot_alpha,
        in_ds: p.foot_cost_in_double_support,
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

/// Checks a walking task key: finite, `|L| <= 0.5` m, `|psi| <= pi / 2`, `h` in `[0, 0.2]` m.
pub fn check_walk_task(theta: &[f64]) -> Result<()> {
    if theta.len() != 3 || theta.iter().any(|v| !v.is_finite()) {
        return Err(MpcError::InvalidArgument(format!("a walking task is a finite (step length, direction, height), got {theta:?}")));
    }
    let (l, psi, h) = (theta[0], theta[1], theta[2]);
    if !(l.abs() <= 0.5 && psi.abs() <= std::f64::consts::FRAC_PI_2 && (0.0..=0.2).contains(&h)) {
        return Err(MpcError::InvalidArgument(format!("walking task out of range: |L| <= 0.5 m, |psi| <= pi/2, h in [0, 0.2] m, got {theta:?}")));
    }
    Ok(())
}

/// The walking task of a library key `theta = (step length L, step direction psi, step height
/// h)`: gait 1's timings, `n_steps` footsteps alternating the feet (right first), each landing
/// `L (cos psi, sin psi)` ahead of the other foot and the feet's 20 cm apart across, every
/// footstep `h` above the initial soles (a platform), identity rotations. The problem is the
/// first `horizon` knots after `standing` standing knots: what a walking MPC solves when it
/// starts that walk.
pub fn walk_task(model: Arc<Model>, theta: &[f64], horizon: usize, standing: usize, n_steps: usize) -> Result<WalkParams> {
    if theta.len() != 3 || theta.iter().any(|v| !v.is_finite()) {
        return Err(MpcError::InvalidArgument(format!("a walking task is a finite (step length, direction, height), got {theta:?}")));
    }
    let (l, psi, h) = (theta[0], theta[1], theta[2]);
    if !(l.abs() <= 0.5 && psi.abs() <= std::f64::consts::FRAC_PI_2 && (0.0..=0.2).contains(&h)) {
        return Err(MpcError::InvalidArgument(format!("walking task out of range: |L| <= 0.5 m, |psi| <= pi/2, h in [0, 0.2] m, got {theta:?}")));
    }
    let pin = kinematics(&model, model.reference_configuration("half_sitting")?.as_slice())?;
    let feet_names: [String; 2] = ["left_sole_link".into(), "right_sole_link".into()];
    let mut feet = [pin.o_mf[model.frame_id(&feet_names[0])?], pin.o_mf[model.frame_id(&feet_names[1])?]];
    let width = (feet[0].translation - feet[1].translation).y;
    let z0 = 0.5 * (feet[0].translation.z + feet[1].translation.z);
    let mut steps = Vec::with_capacity(n_steps);
    for j in 0..n_steps {
        let foot = if j % 2 == 0 { Foot::Right } else { Foot::Left };
        let stance = feet[foot.other().index()].translation;
        let side = if foot == Foot::Left { 1.0 } else { -1.0 };
        let t = memmo_dynamics::spatial::Vec3::new(stance.x + l * psi.cos(), stance.y + l * psi.sin() + side * width, z0 + h);
        let m = memmo_dynamics::SE3::new(Mat3::identity(), t);
        feet[foot.index()] = m;
        steps.push(Footstep { foot, placement: m });
    }
    Ok(WalkParams { model: Some(model), horizon, footsteps: Some(steps), initial_standing_knots: standing, swing_apex: 0.05 + h, ..WalkParams::default() })
}
