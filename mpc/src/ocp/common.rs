//! Pieces shared by the OCP builders: state weights by body part, joint-limit bounds, model and
//! initial-state handling, cost handles over every knot, and the returned [`Ocp`].

use crate::activation::Activation;
use crate::actuation::Actuation;
use crate::contact::ContactModelMultiple;
use crate::cost::{CostModelResidual, CostModelSum};
use crate::dam::DifferentialActionModel;
use crate::error::{check_vec, MpcError, Result};
use crate::integrator::IntegratedActionModelEuler;
use crate::problem::ShootingProblem;
use crate::residual::ResidualState;
use crate::state::StateMultibody;
use memmo_dynamics as md;
use memmo_dynamics::{Contact, Data, FrameIndex, JointType, Model, Preset, SE3};
use nalgebra::DVector;
use std::sync::Arc;

/// Diagonal weights of one half (positions or velocities) of the state-regularisation matrix
/// `B_x`, by body part (thesis Tables 4.2, 5.2, 7.2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyWeights {
    /// Free-flyer translation (linear velocity in the velocity half).
    pub base_position: f64,
    /// Free-flyer orientation (angular velocity in the velocity half).
    pub base_orientation: f64,
    /// `leg_*` joints.
    pub legs: f64,
    /// `torso_*` joints.
    pub torso: f64,
    /// `arm_left_*` joints.
    pub left_arm: f64,
    /// `arm_right_*` joints.
    pub right_arm: f64,
    /// Any other joint (head, grippers, wrists in larger models).
    pub other: f64,
}

impl BodyWeights {
    /// The same weight everywhere.
    pub fn uniform(w: f64) -> Self {
        Self { base_position: w, base_orientation: w, legs: w, torso: w, left_arm: w, right_arm: w, other: w }
    }
    fn check(&self, what: &str) -> Result<()> {
        let v = [self.base_position, self.base_orientation, self.legs, self.torso, self.left_arm, self.right_arm, self.other];
        if v.iter().any(|w| !(w.is_finite() && *w >= 0.0)) {
            return Err(MpcError::InvalidArgument(format!("{what} state weights must be finite and >= 0, got {v:?}")));
        }
        Ok(())
    }
}

/// The diagonal of `B_x` by body part.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateWeights {
    /// Configuration (tangent) part.
    pub position: BodyWeights,
    /// Velocity part.
    pub velocity: BodyWeights,
}

impl StateWeights {
    /// Thesis Table 4.2 (reach).
    pub fn table_4_2() -> Self {
        Self {
            position: BodyWeights {
                base_position: 100.0,
                base_orientation: 10000.0,
                legs: 500.0,
                torso: 500.0,
                left_arm: 50.0,
                right_arm: 500.0,
                other: 500.0,
            },
            velocity: BodyWeights { base_position: 10.0, base_orientation: 10.0, legs: 10.0, torso: 10.0, left_arm: 1.0, right_arm: 10.0, other: 10.0 },
        }
    }
    /// Thesis Table 7.2 (avoid).
    pub fn table_7_2() -> Self {
        Self {
            position: BodyWeights {
                base_position: 100.0,
                base_orientation: 500.0,
                legs: 500.0,
                torso: 10000.0,
                left_arm: 20.0,
                right_arm: 500.0,
                other: 500.0,
            },
            velocity: BodyWeights {
                base_position: 100.0,
                base_orientation: 100.0,
                legs: 100.0,
                torso: 100.0,
                left_arm: 1000.0,
                right_arm: 100.0,
                other: 100.0,
            },
        }
    }
    /// Thesis Table 5.2 (walk; also push and stairs, Sec. 6.2.3).
    pub fn table_5_2() -> Self {
        Self {
            position: BodyWeights { base_position: 0.0, base_orientation: 10000.0, legs: 10.0, torso: 100.0, left_arm: 10.0, right_arm: 10.0, other: 10.0 },
            velocity: BodyWeights::uniform(10.0),
        }
    }

    /// The `2 nv` diagonal for `model` (joints classified by name: `leg_`, `torso_`,
    /// `arm_left_`, `arm_right_`; the free flyer by type).
    pub fn vector(&self, model: &Model) -> Result<DVector<f64>> {
        self.position.check("position")?;
        self.velocity.check("velocity")?;
        let nv = model.nv;
        let mut w = DVector::zeros(2 * nv);
        for (i, j) in model.joints.iter().enumerate().skip(1) {
            let name = &model.names[i];
            for (half, bw) in [(0, &self.position), (nv, &self.velocity)] {
                if matches!(j.kind, JointType::FreeFlyer) {
                    for k in 0..3 {
                        w[half + j.idx_v + k] = bw.base_position;
                        w[half + j.idx_v + 3 + k] = bw.base_orientation;
                    }
                    continue;
                }
                let v = if name.starts_with("leg_") {
                    bw.legs
                } else if name.starts_with("torso_") {
                    bw.torso
                } else if name.starts_with("arm_left_") {
                    bw.left_arm
                } else if name.starts_with("arm_right_") {
                    bw.right_arm
                } else {
                    bw.other
                };
                for k in 0..j.nv() {
                    w[half + j.idx_v + k] = v;
                }
            }
        }
        Ok(w)
    }
}

/// Bounds `[lb, ub]` on `x (-) (neutral, 0)` for the kinematic-limit cost `l^b` (Sec. 4.3.1):
/// joint position limits shrunk by `margin` (rad or m) and velocity limits shrunk by
/// `velocity_margin`; the free flyer and unbounded joints get +-1e10 (as the anchors).
pub fn state_limits(model: &Model, margin: f64, velocity_margin: f64) -> Result<(DVector<f64>, DVector<f64>)> {
    if !(margin.is_finite() && margin >= 0.0 && velocity_margin.is_finite() && velocity_margin >= 0.0) {
        return Err(MpcError::InvalidArgument(format!("limit margins must be finite and >= 0, got {margin} and {velocity_margin}")));
    }
    const BIG: f64 = 1e10;
    let nv = model.nv;
    let neutral = md::neutral(model);
    let mut lb = DVector::from_element(2 * nv, -BIG);
    let mut ub = DVector::from_element(2 * nv, BIG);
    let fin = |x: f64| if x.is_finite() { x.clamp(-BIG, BIG) } else { x.signum() * BIG };
    for j in model.joints.iter().skip(1) {
        if j.nq() == j.nv() && !matches!(j.kind, JointType::FreeFlyer) {
            for k in 0..j.nv() {
                let (iq, iv) = (j.idx_q + k, j.idx_v + k);
                let (lo, hi) = (fin(model.lower_position_limit[iq]), fin(model.upper_position_limit[iq]));
                let (lo, hi) = if lo.abs() < BIG && hi.abs() < BIG && hi - lo > 2.0 * margin { (lo + margin, hi - margin) } else { (lo, hi) };
                lb[iv] = lo - neutral[iq];
                ub[iv] = hi - neutral[iq];
            }
        }
        for k in 0..j.nv() {
            let iv = j.idx_v + k;
            let vl = fin(model.velocity_limit[iv]).abs();
            let vl = if vl < BIG && vl > velocity_margin { vl - velocity_margin } else { vl };
            lb[nv + iv] = -vl;
            ub[nv + iv] = vl;
        }
    }
    Ok((lb, ub))
}

/// The model of a builder: the given one, or the preset loaded from example-robot-data.
pub(crate) fn load_model(preset: Preset, model: &Option<Arc<Model>>) -> Result<Arc<Model>> {
    match model {
        Some(m) => Ok(m.clone()),
        None => Ok(Arc::new(md::load_preset(preset, None)?)),
    }
}

/// The initial state: the given one (checked) or `(half_sitting, 0)`.
pub(crate) fn initial_state(model: &Model, x0: &Option<Vec<f64>>) -> Result<DVector<f64>> {
    let nx = model.nq + model.nv;
    match x0 {
        Some(x) => {
            check_vec("x0", x, nx)?;
            if !md::is_normalized(model, &x[..model.nq], 1e-6) {
                return Err(MpcError::InvalidArgument("x0: the configuration is not normalized (free-flyer quaternion or unbounded joint)".into()));
            }
            Ok(DVector::from_column_slice(x))
        }
        None => {
            let q = model
                .reference_configuration("half_sitting")
                .map_err(|_| MpcError::InvalidArgument("the model has no 'half_sitting' reference configuration: pass x0".into()))?;
            let mut x = DVector::zeros(nx);
            x.rows_mut(0, model.nq).copy_from(q);
            Ok(x)
        }
    }
}

pub(crate) fn check_horizon(horizon: usize, dt: f64) -> Result<()> {
    if horizon == 0 {
        return Err(MpcError::InvalidArgument("the horizon must have at least one knot".into()));
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(MpcError::InvalidArgument(format!("the time step dt must be positive, got {dt}")));
    }
    Ok(())
}

pub(crate) fn check_weight(name: &str, w: f64) -> Result<()> {
    if w.is_finite() && w >= 0.0 {
        Ok(())
    } else {
        Err(MpcError::InvalidArgument(format!("the weight of '{name}' must be finite and >= 0, got {w}")))
    }
}

pub(crate) fn check_positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(MpcError::InvalidArgument(format!("{name} must be positive and finite, got {v}")))
    }
}

/// Kinematics at a configuration (joint and frame placements).
pub(crate) fn kinematics(model: &Model, q: &[f64]) -> Result<Data> {
    let mut d = Data::new(model);
    md::frames_forward_kinematics(model, &mut d, q)?;
    Ok(d)
}

/// The shared state-regularisation term: `x (-) x_ref` with `0.5 r^T diag(w) r`.
pub(crate) fn xreg_cost(state: &StateMultibody, xref: &DVector<f64>, w: &DVector<f64>) -> Result<CostModelResidual> {
    CostModelResidual::new(Arc::new(ResidualState::new(state, xref.as_slice())?), Activation::WeightedQuad(w.clone()))
}

/// The shared kinematic-limit term (quadratic barrier on `x (-) (neutral, 0)`).
pub(crate) fn limits_cost(state: &StateMultibody, margin: f64, velocity_margin: f64) -> Result<CostModelResidual> {
    let model = state.model();
    let (lb, ub) = state_limits(model, margin, velocity_margin)?;
    let mut xn = DVector::zeros(state.nx);
    xn.rows_mut(0, state.nq).copy_from(&md::neutral(model));
    CostModelResidual::new(Arc::new(ResidualState::new(state, xn.as_slice())?), Activation::QuadraticBarrier { lb, ub })
}

/// Rigid 6D contacts on `frames` at the placements `refs`, active as given.
pub(crate) fn six_d_contacts(model: &Model, frames: &[(String, FrameIndex, SE3, bool)], gains: [f64; 2]) -> Result<Arc<ContactModelMultiple>> {
    if !gains.iter().all(|g| g.is_finite() && *g >= 0.0) {
        return Err(MpcError::InvalidArgument(format!("contact Baumgarte gains must be finite and >= 0, got {gains:?}")));
    }
    let mut cm = ContactModelMultiple::new();
    for (name, f, m, active) in frames {
        cm.add_contact(model, name, Contact::six_d(name, *f, *m, gains), *active)?;
    }
    Ok(Arc::new(cm))
}

/// The quasi-static control at `x0` for a dynamics (contacts or not, no costs involved).
pub(crate) fn quasi_static(
    state: &StateMultibody,
    actuation: Actuation,
    contacts: Option<Arc<ContactModelMultiple>>,
    x0: &DVector<f64>,
) -> Result<DVector<f64>> {
    let costs = Arc::new(CostModelSum::new());
    let dam = match contacts {
        Some(c) => DifferentialActionModel::contact(state.clone(), actuation, c, costs, 0.0)?,
        None => DifferentialActionModel::free(state.clone(), actuation, costs)?,
    };
    let iam = IntegratedActionModelEuler::new(Arc::new(dam), 0.01)?;
    let mut d = iam.create_data();
    iam.quasi_static(&mut d, x0.as_slice(), 100, 1e-10)
}

/// Named handles on the cost sums of every knot of a problem: switch terms on and off, change
/// weights and references without rebuilding anything. Residuals shared between knots (state,
/// control and limit regularisations, and the hand target of reach/avoid) change everywhere at
/// once through [`CostHandles::set_reference`].
#[derive(Clone, Debug)]
pub struct CostHandles {
    /// Running cost sums, one per knot.
    pub running: Vec<Arc<CostModelSum>>,
    /// Terminal cost sum.
    pub terminal: Arc<CostModelSum>,
}

impl CostHandles {
    fn knots(&self) -> impl Iterator<Item = &Arc<CostModelSum>> {
        self.running.iter().chain(std::iter::once(&self.terminal))
    }

    fn knot(&self, t: usize) -> Result<&Arc<CostModelSum>> {
        if t < self.running.len() {
            Ok(&self.running[t])
        } else if t == self.running.len() {
            Ok(&self.terminal)
        } else {
            Err(MpcError::InvalidArgument(format!("knot {t} out of range (T = {}, the terminal knot is T)", self.running.len())))
        }
    }

    /// Names of the terms present at one knot or more (first-seen order).
    pub fn names(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for c in self.knots() {
            for i in c.items() {
                if !out.contains(&i.name) {
                    out.push(i.name.clone());
                }
            }
        }
        out
    }

    /// Names of the terms of knot `t` (`t = T` is the terminal knot).
    pub fn names_at(&self, t: usize) -> Result<Vec<String>> {
        Ok(self.knot(t)?.items().iter().map(|i| i.name.clone()).collect())
    }

    fn for_all(&self, name: &str, mut f: impl FnMut(&CostModelSum) -> Result<()>) -> Result<usize> {
        let mut n = 0;
        for c in self.knots() {
            if c.item(name).is_ok() {
                f(c)?;
                n += 1;
            }
        }
        if n == 0 {
            return Err(MpcError::UnknownName { kind: "cost", name: name.into() });
        }
        Ok(n)
    }

    /// Switches the term on or off at every knot that has it; returns how many knots.
    pub fn set_active(&self, name: &str, active: bool) -> Result<usize> {
        self.for_all(name, |c| c.change_cost_status(name, active))
    }

    /// Switches the term on or off at knot `t` (`t = T` is the terminal knot).
    pub fn set_active_at(&self, t: usize, name: &str, active: bool) -> Result<()> {
        self.knot(t)?.change_cost_status(name, active)
    }

    /// Whether the term is active at knot `t`.
    pub fn is_active_at(&self, t: usize, name: &str) -> Result<bool> {
        Ok(self.knot(t)?.item(name)?.active())
    }

    /// Sets the term's weight at every knot that has it.
    pub fn set_weight(&self, name: &str, weight: f64) -> Result<usize> {
        self.for_all(name, |c| c.set_weight(name, weight))
    }

    /// Sets the term's weight at knot `t`.
    pub fn set_weight_at(&self, t: usize, name: &str, weight: f64) -> Result<()> {
        self.knot(t)?.set_weight(name, weight)
    }

    /// The term's weight at knot `t`.
    pub fn weight_at(&self, t: usize, name: &str) -> Result<f64> {
        Ok(self.knot(t)?.item(name)?.weight())
    }

    /// Sets the reference of the term's residual at every knot that has it.
    pub fn set_reference(&self, name: &str, reference: &[f64]) -> Result<usize> {
        self.for_all(name, |c| c.item(name)?.cost.residual.set_reference(reference))
    }

    /// Sets the reference of the term's residual at knot `t`.
    pub fn set_reference_at(&self, t: usize, name: &str, reference: &[f64]) -> Result<()> {
        self.knot(t)?.item(name)?.cost.residual.set_reference(reference)
    }

    /// The reference of the term's residual at knot `t`.
    pub fn reference_at(&self, t: usize, name: &str) -> Result<Option<Vec<f64>>> {
        Ok(self.knot(t)?.item(name)?.cost.residual.reference())
    }
}

/// A built optimal control problem and what a user needs to solve it.
#[derive(Debug)]
pub struct Ocp {
    /// The robot model.
    pub model: Arc<Model>,
    /// The problem (running models share nothing but residuals; each knot has its own cost sum).
    pub problem: ShootingProblem,
    /// Initial state.
    pub x0: DVector<f64>,
    /// Default warm start: `x0` repeated (T + 1).
    pub xs: Vec<DVector<f64>>,
    /// Default warm start: the gravity / quasi-static torque at `x0` repeated (T).
    pub us: Vec<DVector<f64>>,
    /// The torque of the warm start (and the control-regularisation reference where constant).
    pub u_ref: DVector<f64>,
    /// Handles on every knot's costs.
    pub costs: CostHandles,
    /// Frames used by the problem (name, index).
    pub frames: Vec<(String, FrameIndex)>,
    /// Time step.
    pub dt: f64,
}

impl Ocp {
    /// Index of a frame used by the problem.
    pub fn frame(&self, name: &str) -> Option<FrameIndex> {
        self.frames.iter().find(|(n, _)| n == name).map(|(_, f)| *f)
    }

    pub(crate) fn assemble(
        model: Arc<Model>,
        x0: DVector<f64>,
        running: Vec<(Arc<IntegratedActionModelEuler>, Arc<CostModelSum>)>,
        terminal: (Arc<IntegratedActionModelEuler>, Arc<CostModelSum>),
        u_ref: DVector<f64>,
        frames: Vec<(String, FrameIndex)>,
        dt: f64,
    ) -> Result<Self> {
        let t = running.len();
        let (models, sums): (Vec<_>, Vec<_>) = running.into_iter().unzip();
        let problem = ShootingProblem::new(x0.as_slice(), models, terminal.0)?;
        Ok(Self {
            model,
            problem,
            xs: vec![x0.clone(); t + 1],
            us: vec![u_ref.clone(); t],
            x0,
            u_ref,
            costs: CostHandles { running: sums, terminal: terminal.1 },
            frames,
            dt,
        })
    }
}

/// A running or terminal action model from a cost sum.
pub(crate) fn action_model(
    state: &StateMultibody,
    actuation: Actuation,
    contacts: Option<Arc<ContactModelMultiple>>,
    costs: CostModelSum,
    dt: f64,
) -> Result<(Arc<IntegratedActionModelEuler>, Arc<CostModelSum>)> {
    let costs = Arc::new(costs);
    let dam = match contacts {
        Some(c) => DifferentialActionModel::contact(state.clone(), actuation, c, costs.clone(), 0.0)?,
        None => DifferentialActionModel::free(state.clone(), actuation, costs.clone())?,
    };
    Ok((Arc::new(IntegratedActionModelEuler::new(Arc::new(dam), dt)?), costs))
}

/// Adds a term when its weight is positive (a zero weight leaves the term out).
pub(crate) fn add(costs: &mut CostModelSum, name: &str, cost: &CostModelResidual, weight: f64) -> Result<()> {
    check_weight(name, weight)?;
    if weight > 0.0 {
        costs.add_cost(name, cost.clone(), weight)?;
    }
    Ok(())
}
