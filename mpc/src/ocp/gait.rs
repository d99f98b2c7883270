//! Contact schedules of the walking OCPs (thesis Sec. 5.2.4, Alg. 2, Fig. 5.1 and 5.3): double and
//! single support phases, footsteps, minimum-jerk Bezier swing references, the normal-force
//! reference `f*(t)`, and the receding-horizon helper that builds the running model of any future
//! knot.
//!
//! Timeline (knot `k`, `T_d` / `T_s` knots of double / single support):
//! `[standing DS x n0] [DS_0 SS_0] [DS_1 SS_1] ... [DS_{N-1} SS_{N-1}] [final DS] [standing ...]`
//! where `SS_j` lifts the swing foot of footstep `j` and `DS_j` precedes it. With an unbounded
//! number of steps the walking cycle `DS SS DS SS` (Alg. 2's `2 T_d DS + 2 T_s SS`) repeats
//! forever; [`LocomotionHorizon::stop`] ends it after the current step (Alg. 2's `IsWalking`
//! flag), after which the preview fills with standing double-support models (Alg. 2's standing
//! horizon).
//!
//! Normal-force reference (Fig. 5.1): `m g` on the stance foot in single support; in a double
//! support between two steps it goes linearly from `(m g - f_min, f_min)` (previous stance,
//! landed foot) to `(f_min, m g - f_min)` (next swing foot, next stance); `m g / 2` on each foot
//! when standing; the first and last double supports ramp from / to `m g / 2`.

use super::common::{action_model, CostHandles};
use crate::actuation::Actuation;
use crate::contact::ContactModelMultiple;
use crate::cost::CostModelSum;
use crate::error::{MpcError, Result};
use crate::integrator::IntegratedActionModelEuler;
use crate::problem::ShootingProblem;
use crate::state::StateMultibody;
use memmo_dynamics::spatial::{exp3, log3, Mat3, Vec3};
use memmo_dynamics::{Contact, FrameIndex, SE3};
use std::sync::Arc;

/// A knot's action model and the handle on its costs.
pub type KnotModel = (Arc<IntegratedActionModelEuler>, Arc<CostModelSum>);

/// A foot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase", try_from = "String")]
pub enum Foot {
    /// Left foot (index 0).
    Left,
    /// Right foot (index 1).
    Right,
}

impl Foot {
    /// The other foot.
    pub fn other(self) -> Foot {
        match self {
            Foot::Left => Foot::Right,
            Foot::Right => Foot::Left,
        }
    }
    /// 0 for the left foot, 1 for the right one.
    pub fn index(self) -> usize {
        match self {
            Foot::Left => 0,
            Foot::Right => 1,
        }
    }
    /// `"left"` or `"right"`.
    pub fn name(self) -> &'static str {
        match self {
            Foot::Left => "left",
            Foot::Right => "right",
        }
    }
    /// From `"left"` / `"right"` (or `"l"` / `"r"`).
    pub fn parse(s: &str) -> Result<Foot> {
        match s.to_ascii_lowercase().as_str() {
            "left" | "l" => Ok(Foot::Left),
            "right" | "r" => Ok(Foot::Right),
            _ => Err(MpcError::InvalidArgument(format!("unknown foot '{s}' (expected 'left' or 'right')"))),
        }
    }
}

/// The serde form reads what [`Foot::parse`] reads.
impl TryFrom<String> for Foot {
    type Error = MpcError;
    fn try_from(s: String) -> Result<Foot> {
        Foot::parse(&s)
    }
}

/// A footstep: which foot lands, and its contact placement (sole frame, world).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footstep {
    /// The swing foot.
    pub foot: Foot,
    /// Its landing (contact) placement.
    pub placement: SE3,
}

/// Gait timings and step geometry (thesis Table 5.3).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gait {
    /// Forward step length `dx`: the swing foot lands `dx` ahead of the stance foot.
    pub step_length: f64,
    /// Lateral distance between the feet `dy`.
    pub step_width: f64,
    /// Single-support duration (s).
    pub t_single: f64,
    /// Double-support duration (s).
    pub t_double: f64,
}

impl Gait {
    /// Table 5.3, gait 1: 10 cm steps, 20 cm width, SS 1.1 s, DS 0.3 s.
    pub fn gait1() -> Self {
        Self { step_length: 0.10, step_width: 0.20, t_single: 1.1, t_double: 0.3 }
    }
    /// Table 5.3, gait 2: 20 cm steps, SS 1.5 s, DS 0.75 s.
    pub fn gait2() -> Self {
        Self { step_length: 0.20, step_width: 0.20, t_single: 1.5, t_double: 0.75 }
    }
    /// Table 5.3, stairstep: 30 cm steps, SS 3 s, DS 2 s.
    pub fn stairstep() -> Self {
        Self { step_length: 0.30, step_width: 0.20, t_single: 3.0, t_double: 2.0 }
    }
    /// A gait by name (`gait1`, `gait2`, `stairstep`).
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "gait1" | "1" => Ok(Self::gait1()),
            "gait2" | "2" => Ok(Self::gait2()),
            "stairstep" => Ok(Self::stairstep()),
            _ => Err(MpcError::InvalidArgument(format!("unknown gait '{name}' (gait1, gait2, stairstep)"))),
        }
    }
}

/// Where the footsteps come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Steps {
    /// A given list (a contact planner's).
    Planned(Vec<Footstep>),
    /// Alternating steps: the swing foot lands at the stance foot's placement plus
    /// `(step_length, +-step_width, 0)` (+ for the left foot), identity rotation; `count` steps,
    /// or forever.
    Periodic {
        /// `dx`.
        step_length: f64,
        /// `dy`.
        step_width: f64,
        /// The first swing foot.
        first: Foot,
        /// Number of steps (`None`: walk until [`LocomotionHorizon::stop`]).
        count: Option<usize>,
    },
}

/// The phase of a knot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Double support, no step coming (initial or final standing).
    Standing,
    /// Double support before footstep `step`.
    Double {
        /// The coming footstep.
        step: usize,
    },
    /// Single support of footstep `step`.
    Single {
        /// The footstep being made.
        step: usize,
        /// Its swing foot.
        swing: Foot,
    },
    /// Double support after the last footstep, ramping to standing.
    FinalDouble,
}

/// Everything a knot's model needs.
#[derive(Clone, Debug, PartialEq)]
pub struct KnotInfo {
    /// Knot index on the timeline.
    pub knot: usize,
    /// Phase.
    pub phase: Phase,
    /// Contact status `[left, right]`.
    pub contacts: [bool; 2],
    /// Progress in the phase, in [0, 1].
    pub progress: f64,
    /// Nominal contact placements of the feet (the swing foot: its take-off placement).
    pub feet: [SE3; 2],
    /// Placement references of the feet (the landing references of landed feet are
    /// `landing_height` above the contact; the swing foot follows its Bezier curve).
    pub references: [SE3; 2],
    /// The footstep of the current double (coming) or single (current) support.
    pub step: Option<Footstep>,
    /// Landing reference of the coming / current step (contact + `landing_height`).
    pub step_reference: Option<SE3>,
    /// Normal-force references `f*` `[left, right]` (N; 0 for a foot not in contact).
    pub force: [f64; 2],
}

impl KnotInfo {
    /// The swing foot in single support.
    pub fn swing(&self) -> Option<Foot> {
        match self.phase {
            Phase::Single { swing, .. } => Some(swing),
            _ => None,
        }
    }
    /// True in double support (any kind).
    pub fn is_double(&self) -> bool {
        self.contacts[0] && self.contacts[1]
    }
}

/// Bernstein basis value `C(n, i) t^i (1 - t)^(n - i)`.
fn bernstein(n: usize, i: usize, t: f64) -> f64 {
    let mut c = 1.0;
    for k in 0..i {
        c = c * (n - k) as f64 / (k + 1) as f64;
    }
    c * t.powi(i as i32) * (1.0 - t).powi((n - i) as i32)
}

/// The minimum-jerk swing translation: a degree-8 Bezier curve with 4 control points at the
/// take-off position, 4 at the landing one (zero velocity, acceleration and jerk at both ends:
/// the foot leaves and lands along the contact normal) and the middle one raised so that the curve
/// passes `apex` above the midpoint of the chord at `tau = 1/2`.
pub fn bezier_swing(p0: &Vec3, p1: &Vec3, apex: f64, tau: f64) -> Vec3 {
    let tau = tau.clamp(0.0, 1.0);
    let mid = (p0 + p1) * 0.5 + Vec3::new(0.0, 0.0, apex * 256.0 / 70.0);
    let mut out = Vec3::zeros();
    for i in 0..=8 {
        let cp = if i < 4 {
            *p0
        } else if i == 4 {
            mid
        } else {
            *p1
        };
        out += cp * bernstein(8, i, tau);
    }
    out
}

/// The swing placement at `tau`: Bezier translation, rotation interpolated along the geodesic.
pub fn swing_placement(m0: &SE3, m1: &SE3, apex: f64, tau: f64) -> SE3 {
    let t = tau.clamp(0.0, 1.0);
    let w = log3(&(m0.rotation.transpose() * m1.rotation));
    SE3::new(m0.rotation * exp3(&(w * t)), bezier_swing(&m0.translation, &m1.translation, apex, t))
}

/// A contact schedule.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// Initial placements of the soles `[left, right]`.
    pub initial_feet: [SE3; 2],
    /// The footsteps.
    pub steps: Steps,
    /// Standing double-support knots before the first step's double support.
    pub n_initial: usize,
    /// Knots of each double support (>= 1).
    pub n_double: usize,
    /// Knots of each single support (>= 1).
    pub n_single: usize,
    /// The landing reference is this far above the contact (thesis: 1 cm).
    pub landing_height: f64,
    /// Apex of the swing curve above the chord (m).
    pub swing_apex: f64,
    /// Robot weight `m g` (N).
    pub weight: f64,
    /// The minimal normal-force reference `f_min` (N).
    pub f_min: f64,
}

impl Schedule {
    /// Checks the schedule.
    pub fn check(&self) -> Result<()> {
        if self.n_double == 0 || self.n_single == 0 {
            return Err(MpcError::InvalidArgument(format!(
                "double and single supports need at least one knot each (got {} and {}); check the phase durations against dt",
                self.n_double, self.n_single
            )));
        }
        for (n, v) in [("landing_height", self.landing_height), ("swing_apex", self.swing_apex), ("weight", self.weight), ("f_min", self.f_min)] {
            if !v.is_finite() {
                return Err(MpcError::NonFinite { what: n.into(), index: 0 });
            }
        }
        if !(self.f_min >= 0.0 && 2.0 * self.f_min <= self.weight) {
            return Err(MpcError::InvalidArgument(format!("f_min must be in [0, m g / 2] = [0, {:.1}] N, got {}", self.weight / 2.0, self.f_min)));
        }
        match &self.steps {
            Steps::Planned(list) => {
                for (i, s) in list.iter().enumerate() {
                    if !s.placement.is_finite() {
                        return Err(MpcError::NonFinite { what: format!("footstep {i}"), index: 0 });
                    }
                }
            }
            Steps::Periodic { step_length, step_width, .. } => {
                if !(step_length.is_finite() && step_width.is_finite()) {
                    return Err(MpcError::NonFinite { what: "step length / width".into(), index: 0 });
                }
            }
        }
        Ok(())
    }

    /// Number of footsteps (`None`: unbounded).
    pub fn n_steps(&self) -> Option<usize> {
        match &self.steps {
            Steps::Planned(l) => Some(l.len()),
            Steps::Periodic { count, .. } => *count,
        }
    }

    fn step_given(&self, i: usize, feet: &[SE3; 2]) -> Footstep {
        match &self.steps {
            Steps::Planned(l) => l[i.min(l.len().saturating_sub(1))],
            Steps::Periodic { step_length, step_width, first, .. } => {
                let foot = if i.is_multiple_of(2) { *first } else { first.other() };
                let stance = feet[foot.other().index()];
                let side = if foot == Foot::Left { 1.0 } else { -1.0 };
                let t = stance.translation + Vec3::new(*step_length, side * step_width, 0.0);
                Footstep { foot, placement: SE3::new(Mat3::identity(), t) }
            }
        }
    }

    /// Feet placements after the first `j` steps, which feet moved, and the last step.
    fn feet_after(&self, j: usize) -> ([SE3; 2], [bool; 2], Option<Footstep>) {
        let mut feet = self.initial_feet;
        let mut moved = [false; 2];
        let mut last = None;
        for i in 0..j {
            let s = self.step_given(i, &feet);
            feet[s.foot.index()] = s.placement;
            moved[s.foot.index()] = true;
            last = Some(s);
        }
        (feet, moved, last)
    }

    /// Footstep `j` (for a planned list, `j` must be in range).
    pub fn footstep(&self, j: usize) -> Result<Footstep> {
        if let Some(n) = self.n_steps() {
            if j >= n {
                return Err(MpcError::InvalidArgument(format!("footstep {j} out of range ({n} steps)")));
            }
        }
        let (feet, _, _) = self.feet_after(j);
        Ok(self.step_given(j, &feet))
    }

    fn lifted(&self, m: &SE3) -> SE3 {
        SE3::new(m.rotation, m.translation + Vec3::new(0.0, 0.0, self.landing_height))
    }

    fn references(&self, feet: &[SE3; 2], moved: &[bool; 2]) -> [SE3; 2] {
        let r = |i: usize| if moved[i] { self.lifted(&feet[i]) } else { self.initial_feet[i] };
        [r(0), r(1)]
    }

    fn ramp(&self, start: [f64; 2], end: [f64; 2], tau: f64) -> [f64; 2] {
        [start[0] + (end[0] - start[0]) * tau, start[1] + (end[1] - start[1]) * tau]
    }

    /// Forces at the start of the double support that follows `last` (or standing).
    fn ds_start(&self, last: Option<Footstep>) -> [f64; 2] {
        let (mg, fmin) = (self.weight, self.f_min);
        match last {
            None => [mg / 2.0; 2],
            Some(s) => {
                let mut f = [mg - fmin; 2];
                f[s.foot.index()] = fmin;
                f
            }
        }
    }

    fn ds_tau(&self, r: usize) -> f64 {
        if self.n_double > 1 {
            r as f64 / (self.n_double - 1) as f64
        } else {
            1.0
        }
    }

    /// The knot `k` of the timeline.
    pub fn knot(&self, k: usize) -> KnotInfo {
        let (td, ts) = (self.n_double, self.n_single);
        let mg = self.weight;
        let standing = |knot: usize, feet: [SE3; 2], moved: [bool; 2]| KnotInfo {
            knot,
            phase: Phase::Standing,
            contacts: [true, true],
            progress: 0.0,
            feet,
            references: self.references(&feet, &moved),
            step: None,
            step_reference: None,
            force: [mg / 2.0; 2],
        };
        if k < self.n_initial {
            return standing(k, self.initial_feet, [false; 2]);
        }
        let kk = k - self.n_initial;
        let period = td + ts;
        let (j, r) = (kk / period, kk % period);
        if let Some(n) = self.n_steps() {
            if j >= n {
                let (feet, moved, last) = self.feet_after(n);
                let k2 = kk - n * period;
                if n == 0 || k2 >= td {
                    return standing(k, feet, moved);
                }
                let tau = self.ds_tau(k2);
                return KnotInfo {
                    knot: k,
                    phase: Phase::FinalDouble,
                    contacts: [true, true],
                    progress: tau,
                    feet,
                    references: self.references(&feet, &moved),
                    step: None,
                    step_reference: None,
                    force: self.ramp(self.ds_start(last), [mg / 2.0; 2], tau),
                };
            }
        }
        let (feet, moved, last) = self.feet_after(j);
        let step = self.step_given(j, &feet);
        let target = self.lifted(&step.placement);
        let refs = self.references(&feet, &moved);
        if r < td {
            let tau = self.ds_tau(r);
            let mut end = [mg - self.f_min; 2];
            end[step.foot.index()] = self.f_min;
            KnotInfo {
                knot: k,
                phase: Phase::Double { step: j },
                contacts: [true, true],
                progress: tau,
                feet,
                references: refs,
                step: Some(step),
                step_reference: Some(target),
                force: self.ramp(self.ds_start(last), end, tau),
            }
        } else {
            let tau = (r - td) as f64 / ts as f64;
            let s = step.foot.index();
            let mut references = refs;
            references[s] = swing_placement(&refs[s], &target, self.swing_apex, tau);
            let mut contacts = [true, true];
            contacts[s] = false;
            let mut force = [mg; 2];
            force[s] = 0.0;
            KnotInfo {
                knot: k,
                phase: Phase::Single { step: j, swing: step.foot },
                contacts,
                progress: tau,
                feet,
                references,
                step: Some(step),
                step_reference: Some(target),
                force,
            }
        }
    }
}

/// The cost composition of a walking OCP at a knot.
pub(crate) trait KnotCosts: Send + Sync + std::fmt::Debug {
    fn running(&self, info: &KnotInfo) -> Result<CostModelSum>;
    fn terminal(&self, info: &KnotInfo) -> Result<CostModelSum>;
}

/// The receding-horizon helper of Alg. 2: builds the running (and terminal) model of any knot of
/// the timeline, and shifts a problem by one knot.
#[derive(Debug)]
pub struct LocomotionHorizon {
    pub(crate) state: StateMultibody,
    pub(crate) schedule: Schedule,
    pub(crate) costs: Arc<dyn KnotCosts>,
    pub(crate) feet: [(String, FrameIndex); 2],
    pub(crate) gains: [f64; 2],
    pub(crate) dt: f64,
    pub(crate) next: usize,
}

impl LocomotionHorizon {
    /// The schedule.
    pub fn schedule(&self) -> &Schedule {
        &self.schedule
    }

    /// Knot `k` of the timeline.
    pub fn knot(&self, k: usize) -> KnotInfo {
        self.schedule.knot(k)
    }

    /// The timeline knot the next [`Self::recede`] appends.
    pub fn next_knot(&self) -> usize {
        self.next
    }

    fn contacts(&self, info: &KnotInfo) -> Result<Arc<ContactModelMultiple>> {
        let model = self.state.model();
        let mut cm = ContactModelMultiple::new();
        for (i, (name, f)) in self.feet.iter().enumerate() {
            cm.add_contact(model, name, Contact::six_d(name, *f, info.feet[i], self.gains), info.contacts[i])?;
        }
        Ok(Arc::new(cm))
    }

    /// The running model of timeline knot `k` and its cost sum.
    pub fn running_model(&self, k: usize) -> Result<(Arc<IntegratedActionModelEuler>, Arc<CostModelSum>)> {
        let info = self.knot(k);
        action_model(&self.state, Actuation::FloatingBase, Some(self.contacts(&info)?), self.costs.running(&info)?, self.dt)
    }

    /// The terminal model for a horizon ending at timeline knot `k`.
    pub fn terminal_model(&self, k: usize) -> Result<(Arc<IntegratedActionModelEuler>, Arc<CostModelSum>)> {
        let info = self.knot(k);
        action_model(&self.state, Actuation::FloatingBase, Some(self.contacts(&info)?), self.costs.terminal(&info)?, 0.0)
    }

    /// Running models and cost handles of the timeline knots `first .. first + horizon` and the
    /// terminal model of knot `first + horizon`.
    pub fn window(&self, first: usize, horizon: usize) -> Result<(Vec<KnotModel>, KnotModel)> {
        let running = (first..first + horizon).map(|k| self.running_model(k)).collect::<Result<Vec<_>>>()?;
        Ok((running, self.terminal_model(first + horizon)?))
    }

    /// One receding step (Alg. 2, lines 10-25): drops the problem's first knot, appends the
    /// running model of timeline knot [`Self::next_knot`] and replaces the terminal model by the
    /// one of the following knot. Returns the appended knot and the new models' cost sums
    /// (running, terminal).
    pub fn recede(&mut self, problem: &mut ShootingProblem) -> Result<(KnotInfo, Arc<CostModelSum>, Arc<CostModelSum>)> {
        let k = self.next;
        let (m, c) = self.running_model(k)?;
        let (tm, tc) = self.terminal_model(k + 1)?;
        problem.circular_append(m)?;
        problem.set_terminal_model(tm)?;
        self.next += 1;
        Ok((self.knot(k), c, tc))
    }

    /// Advances [`Self::next_knot`] by `n` without touching a problem (for callers that append
    /// the models of [`Self::running_model`] themselves).
    pub fn skip(&mut self, n: usize) {
        self.next += n;
    }

    /// Stops walking (Alg. 2's `IsWalking = false`): the step in progress at the end of the
    /// preview (knot [`Self::next_knot`]) is finished, then the robot stands. A step whose double
    /// support has started but whose foot has not lifted yet is cancelled.
    pub fn stop(&mut self) {
        let k = self.next;
        let n = match self.knot(k).phase {
            Phase::Double { step } => step,
            Phase::Single { step, .. } => step + 1,
            Phase::Standing | Phase::FinalDouble => return,
        };
        match &mut self.schedule.steps {
            Steps::Planned(l) => l.truncate(n),
            Steps::Periodic { count, .. } => *count = Some(n),
        }
    }

    /// Handles of a window's cost sums.
    pub fn handles(
        running: &[(Arc<IntegratedActionModelEuler>, Arc<CostModelSum>)],
        terminal: &(Arc<IntegratedActionModelEuler>, Arc<CostModelSum>),
    ) -> CostHandles {
        CostHandles { running: running.iter().map(|(_, c)| c.clone()).collect(), terminal: terminal.1.clone() }
    }
}
