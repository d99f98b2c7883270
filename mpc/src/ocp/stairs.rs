//! Climbing stairs from a contact plan (thesis Sec. 6.2.2 and 6.3.2): the `stairs` builder on
//! `talos-legs14`.
//!
//! Costs (Table 6.2; `l^x`, `l^u`, `l^b` as in walk, Table 5.2's `B_x`):
//! * next-contact placement `l^p = a_L(log6(p*^-1 p(q)))` (6.7), 200 / 200: on the flying foot
//!   towards its next contact (constant during the flight) and on both feet in double support
//!   (towards their last contacts); deactivated on the stance foot in single support,
//! * wrench tracking 0.001 and CoP (5.5) 10 on the feet in contact, as walk,
//! * sigmoid high-fly `0.5 |v_xy exp(-gamma |z - s(x)|)|^2` (6.8)-(6.12), gamma 300, on the
//!   flying foot, 1000 / 1000, with the sigmoid of the next contact `r*`:
//!   `h = r_z* + 0.03`, `x_h = r_x* - 0.16`, `w = 0.01` (along world x by default).
//!
//! Default plan: six stairs 30 cm long, the first 6 cm high and the others 10 cm, one footstep
//! per stair alternating the feet (right first) and landing at the stair's centre; DS 1 s,
//! SS 1.5 s. The default warm start is `x0` with each knot's quasi-static control.

use super::common::{add, check_horizon, check_positive, limits_cost, xreg_cost, StateWeights};
use super::gait::{Foot, Footstep, KnotCosts, KnotInfo, LocomotionHorizon, Schedule, Steps};
use super::walk::{assemble_locomotion, check_weights, knots_of, loco_base, ContactCostParams, ContactCosts, LocomotionOcp};
use crate::activation::Activation;
use crate::cost::{CostModelResidual, CostModelSum};
use crate::error::{check_vec, MpcError, Result};
use crate::residual::{ResidualControl, ResidualFramePlacement, ResidualHighFly};
use memmo_dynamics::spatial::{Mat3, Vec3};
use memmo_dynamics::{FrameIndex, Model, SE3};
use std::sync::Arc;

/// Weights of the stairs OCP (Table 6.2; 0 leaves a term out).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StairsWeights {
    /// `l^x` (Sec. 5.2 value).
    pub xreg: f64,
    /// Terminal `l^x`.
    pub xreg_terminal: f64,
    /// `l^u`.
    pub ureg: f64,
    /// `l^b`.
    pub limits: f64,
    /// Next-contact placement `l^p`.
    pub foot: f64,
    /// Terminal `l^p`.
    pub foot_terminal: f64,
    /// Wrench tracking.
    pub wrench: f64,
    /// CoP.
    pub cop: f64,
    /// Sigmoid high-fly.
    pub high_fly: f64,
    /// Terminal high-fly.
    pub high_fly_terminal: f64,
}

impl Default for StairsWeights {
    fn default() -> Self {
        Self {
            xreg: 0.1,
            xreg_terminal: 0.1,
            ureg: 0.005,
            limits: 1000.0,
            foot: 200.0,
            foot_terminal: 200.0,
            wrench: 0.001,
            cop: 10.0,
            high_fly: 1000.0,
            high_fly_terminal: 1000.0,
        }
    }
}

/// A staircase.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Staircase {
    /// Number of stairs (6).
    pub n_stairs: usize,
    /// Height of the first stair (0.06 m).
    pub first_height: f64,
    /// Height of the others (0.10 m).
    pub height: f64,
    /// Tread length (0.30 m).
    pub length: f64,
    /// First swing foot (right).
    pub first_swing: Foot,
}

impl Default for Staircase {
    fn default() -> Self {
        Self { n_stairs: 6, first_height: 0.06, height: 0.10, length: 0.30, first_swing: Foot::Right }
    }
}

/// One footstep per stair, alternating the feet: footstep `k` (1-based) lands at
/// `x = x_feet + k length`, the foot's initial `y`, `z = ground + first_height + (k - 1) height`,
/// identity rotation (`x_feet` the mean initial sole x).
pub fn stairs_footsteps(initial_feet: &[SE3; 2], ground: f64, s: &Staircase) -> Result<Vec<Footstep>> {
    for (n, v) in [("first_height", s.first_height), ("height", s.height), ("length", s.length)] {
        if !v.is_finite() {
            return Err(MpcError::NonFinite { what: format!("staircase {n}"), index: 0 });
        }
    }
    let x0 = 0.5 * (initial_feet[0].translation.x + initial_feet[1].translation.x);
    Ok((1..=s.n_stairs)
        .map(|k| {
            let foot = if k % 2 == 1 { s.first_swing } else { s.first_swing.other() };
            let y = initial_feet[foot.index()].translation.y;
            let z = ground + s.first_height + (k - 1) as f64 * s.height;
            Footstep { foot, placement: SE3::new(Mat3::identity(), Vec3::new(x0 + k as f64 * s.length, y, z)) }
        })
        .collect())
}

/// Parameters of [`stairs`] (defaults: thesis Sec. 6.2.2 and 6.3.2).
#[derive(Clone, Debug)]
pub struct StairsParams {
    /// A model to use instead of loading `talos-legs14`.
    pub model: Option<Arc<Model>>,
    /// Initial state (default `(half_sitting, 0)`).
    pub x0: Option<Vec<f64>>,
    /// Running knots (150).
    pub horizon: usize,
    /// Time step (0.01 s).
    pub dt: f64,
    /// Single-support duration (1.5 s).
    pub t_single: f64,
    /// Double-support duration (1.0 s).
    pub t_double: f64,
    /// The next contacts (a contact planner's); default [`stairs_footsteps`] of `staircase`.
    pub footsteps: Option<Vec<Footstep>>,
    /// The default staircase.
    pub staircase: Staircase,
    /// Standing knots before the first step's double support (0).
    pub initial_standing_knots: usize,
    /// The placement target is this far above the contact (0).
    pub landing_height: f64,
    /// Cost weights (Table 6.2).
    pub weights: StairsWeights,
    /// `B_x` (Table 5.2).
    pub state_weights: StateWeights,
    /// High-fly sensitivity (300).
    pub gamma: f64,
    /// Sigmoid height above the next contact: `h = r_z* - ground + offset` (0.03 m).
    pub sigmoid_height_offset: f64,
    /// Sigmoid half-height abscissa relative to the next contact: `x_h = r_x* + offset`
    /// (-0.16 m).
    pub sigmoid_x_offset: f64,
    /// Sigmoid width `w` (0.01 m).
    pub sigmoid_width: f64,
    /// Horizontal direction of the stairs (world x).
    pub sigmoid_direction: [f64; 2],
    /// The high-fly clearance `max(z - s, 0)` instead of the thesis' `|z - s|` (false):
    /// see [`ResidualHighFly::one_sided`].
    pub sigmoid_one_sided: bool,
    /// Ground height; default the mean sole height at `x0`.
    pub ground_height: Option<f64>,
    /// `alpha` of the placement `a_L` (0.04).
    pub foot_alpha: f64,
    /// Wrench cone, `f_min`, sole size, CoP form.
    pub contact: ContactCostParams,
    /// Sole frames `[left, right]`.
    pub feet: [String; 2],
    /// Baumgarte gains (`[0, 50]`).
    pub contact_gains: [f64; 2],
    /// Safety margin on the joint position limits (0).
    pub limits_margin: f64,
}

impl Default for StairsParams {
    fn default() -> Self {
        Self {
            model: None,
            x0: None,
            horizon: 150,
            dt: 0.01,
            t_single: 1.5,
            t_double: 1.0,
            footsteps: None,
            staircase: Staircase::default(),
            initial_standing_knots: 0,
            landing_height: 0.0,
            weights: StairsWeights::default(),
            state_weights: StateWeights::table_5_2(),
            gamma: 300.0,
            sigmoid_height_offset: 0.03,
            sigmoid_x_offset: -0.16,
            sigmoid_width: 0.01,
            sigmoid_direction: [1.0, 0.0],
            sigmoid_one_sided: false,
            ground_height: None,
            foot_alpha: 0.04,
            contact: ContactCostParams::default(),
            feet: ["left_sole_link".into(), "right_sole_link".into()],
            contact_gains: [0.0, 50.0],
            limits_margin: 0.0,
        }
    }
}

#[derive(Debug)]
struct StairsCosts {
    model: Arc<Model>,
    xreg: CostModelResidual,
    ureg: CostModelResidual,
    limits: CostModelResidual,
    contact: ContactCosts,
    feet: [FrameIndex; 2],
    w: StairsWeights,
    alpha: f64,
    gamma: f64,
    ground: f64,
    sig: (f64, f64, f64, [f64; 2]),
    one_sided: bool,
}

impl StairsCosts {
    fn placement(&self, c: &mut CostModelSum, foot: Foot, reference: SE3, w: f64) -> Result<()> {
        let r = ResidualFramePlacement::new(&self.model, self.feet[foot.index()], reference)?;
        add(c, &format!("foot_{}", foot.name()), &CostModelResidual::new(Arc::new(r), Activation::QuadFlatLog { alpha: self.alpha })?, w)
    }

    fn high_fly(&self, c: &mut CostModelSum, foot: Foot, target: &SE3, w: f64) -> Result<()> {
        let (dh, dx, width, dir) = self.sig;
        let n = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
        let xi = (dir[0] * target.translation.x + dir[1] * target.translation.y) / n;
        let h = target.translation.z - self.ground + dh;
        let mut r = ResidualHighFly::sigmoid(&self.model, self.feet[foot.index()], self.gamma, h, xi + dx, width, dir, self.ground)?;
        if self.one_sided {
            r = r.one_sided();
        }
        add(c, &format!("high_fly_{}", foot.name()), &CostModelResidual::quad(Arc::new(r)), w)
    }

    fn feet_terms(&self, c: &mut CostModelSum, info: &KnotInfo, w_foot: f64, w_fly: f64) -> Result<()> {
        match (info.swing(), info.step_reference) {
            (Some(swing), Some(target)) => {
                self.placement(c, swing, target, w_foot)?;
                self.high_fly(c, swing, &target, w_fly)?;
            }
            _ => {
                for foot in [Foot::Left, Foot::Right] {
                    self.placement(c, foot, info.references[foot.index()], w_foot)?;
                }
            }
        }
        Ok(())
    }
}

impl KnotCosts for StairsCosts {
    fn running(&self, info: &KnotInfo) -> Result<CostModelSum> {
        let w = &self.w;
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &self.xreg, w.xreg)?;
        add(&mut c, "ureg", &self.ureg, w.ureg)?;
        add(&mut c, "limits", &self.limits, w.limits)?;
        self.feet_terms(&mut c, info, w.foot, w.high_fly)?;
        self.contact.add(&mut c, info, w.wrench, w.cop)?;
        Ok(c)
    }
    fn terminal(&self, info: &KnotInfo) -> Result<CostModelSum> {
        let w = &self.w;
        let mut c = CostModelSum::new();
        add(&mut c, "xreg", &self.xreg, w.xreg_terminal)?;
        self.feet_terms(&mut c, info, w.foot_terminal, w.high_fly_terminal)?;
        Ok(c)
    }
}

/// The stairs OCP of thesis Sec. 6.2.2 and its receding-horizon helper.
pub fn stairs(p: &StairsParams) -> Result<LocomotionOcp> {
    check_horizon(p.horizon, p.dt)?;
    let w = &p.weights;
    check_weights(&[
        ("xreg", w.xreg),
        ("xreg_terminal", w.xreg_terminal),
        ("ureg", w.ureg),
        ("limits", w.limits),
        ("foot", w.foot),
        ("foot_terminal", w.foot_terminal),
        ("wrench", w.wrench),
        ("cop", w.cop),
        ("high_fly", w.high_fly),
        ("high_fly_terminal", w.high_fly_terminal),
    ])?;
    check_positive("foot_alpha", p.foot_alpha)?;
    check_positive("sigmoid_width", p.sigmoid_width)?;
    check_vec("sigmoid offsets", &[p.sigmoid_height_offset, p.sigmoid_x_offset], 2)?;
    check_vec("sigmoid_direction", &p.sigmoid_direction, 2)?;
    if !(p.sigmoid_direction[0].hypot(p.sigmoid_direction[1]) > 1e-12) {
        return Err(MpcError::InvalidArgument("the sigmoid direction must be a non-zero horizontal vector".into()));
    }
    if !(p.gamma >= 0.0 && p.gamma.is_finite()) {
        return Err(MpcError::InvalidArgument(format!("gamma must be finite and >= 0, got {}", p.gamma)));
    }
    let base = loco_base(&p.model, &p.x0, &p.feet, p.contact_gains)?;
    let model = base.model.clone();
    let ground = match p.ground_height {
        Some(g) => {
            check_vec("ground_height", &[g], 1)?;
            g
        }
        None => 0.5 * (base.feet0[0].translation.z + base.feet0[1].translation.z),
    };
    let footsteps = match &p.footsteps {
        Some(l) => l.clone(),
        None => stairs_footsteps(&base.feet0, ground, &p.staircase)?,
    };
    let schedule = Schedule {
        initial_feet: base.feet0,
        steps: Steps::Planned(footsteps),
        n_initial: p.initial_standing_knots,
        n_double: knots_of(p.dt, p.t_double, "double-support")?,
        n_single: knots_of(p.dt, p.t_single, "single-support")?,
        landing_height: p.landing_height,
        swing_apex: 0.0,
        weight: base.weight,
        f_min: p.contact.f_min,
    };
    schedule.check()?;
    let fids = [base.feet[0].1, base.feet[1].1];
    let wx = p.state_weights.vector(&model)?;
    let costs = StairsCosts {
        model: model.clone(),
        xreg: xreg_cost(&base.state, &base.x0, &wx)?,
        ureg: CostModelResidual::quad(Arc::new(ResidualControl::new(base.u_qs.as_slice())?)),
        limits: limits_cost(&base.state, p.limits_margin, 0.0)?,
        contact: ContactCosts::new(&model, fids, p.contact)?,
        feet: fids,
        w: *w,
        alpha: p.foot_alpha,
        gamma: p.gamma,
        ground,
        sig: (p.sigmoid_height_offset, p.sigmoid_x_offset, p.sigmoid_width, p.sigmoid_direction),
        one_sided: p.sigmoid_one_sided,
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
    let mut w = assemble_locomotion(base, horizon, p.horizon, p.dt)?;
    // The warm start's controls are quasi-static for each knot's own contacts (as Crocoddyl's
    // `problem.quasiStatic(xs)`): with the double-support torque held through a 1.5 s single
    // support, the free leg falls (gaps of 2.4 at the lift-off) and FDDP stalls in the first
    // iterations; from this start one whole step onto a stair converges.
    let xs = w.ocp.xs[..p.horizon].to_vec();
    w.ocp.us = w.ocp.problem.quasi_static(&xs)?;
    Ok(w)
}
