//! Differential action models: continuous-time dynamics `a = f(x, u)` with its derivatives and
//! the running cost (Crocoddyl's free and contact forward-dynamics DAMs).

use crate::actuation::Actuation;
use crate::contact::{ActiveContacts, ContactModelMultiple, ContactsView};
use crate::cost::{CostModelSum, CostSumData};
use crate::error::{check_vec, MpcError, Result};
use crate::residual::{com_from_placements, jcom_from_jacobians};
use crate::residual::{GravityTerms, Knot, Requirements};
use crate::state::StateMultibody;
use memmo_dynamics as md;
use memmo_dynamics::{Data, Model};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// What the residuals read at a knot, borrowed field by field from the action data (so the
/// cost buffers stay mutably borrowable).
macro_rules! knot {
    ($dam:expr, $d:expr, $m:expr, $x:expr, $u:expr) => {
        Knot {
            model: $m,
            pin: &$d.pin,
            x: $x,
            u: $u.unwrap_or($d.zeros_nu.as_slice()),
            tau: $d.tau.as_slice(),
            actuation: $dam.actuation,
            contacts: $d.contacts.as_ref().filter(|_| $u.is_some()).map(|a| ContactsView { active: a, actuation: $dam.actuation }),
            gravity: $d.gravity.as_ref(),
            terminal: $u.is_none(),
        }
    };
}

/// The dynamics of a differential action model.
#[derive(Debug)]
pub enum Dynamics {
    /// Free forward dynamics (ABA).
    Free,
    /// Contact-constrained forward dynamics with a set of rigid contacts.
    Contact {
        /// The contacts.
        contacts: Arc<ContactModelMultiple>,
        /// Damping of the contact KKT solve (0 = exact; a small damping is applied
        /// automatically when the contact Jacobian is rank deficient).
        damping: f64,
    },
}

/// A differential action model.
#[derive(Debug)]
pub struct DifferentialActionModel {
    /// State space.
    pub state: StateMultibody,
    /// Actuation.
    pub actuation: Actuation,
    /// Costs.
    pub costs: Arc<CostModelSum>,
    /// Dynamics.
    pub dynamics: Dynamics,
    nu: usize,
}

/// Buffers of a differential action model.
#[derive(Clone, Debug)]
pub struct DamData {
    /// Rigid-body workspace.
    pub pin: Data,
    /// Contact state (contact dynamics only).
    pub contacts: Option<ActiveContacts>,
    /// Joint torques `S^T u`.
    pub tau: DVector<f64>,
    /// Joint accelerations.
    pub xout: DVector<f64>,
    /// d a / d x (nv x ndx).
    pub fx: DMatrix<f64>,
    /// d a / d u (nv x nu).
    pub fu: DMatrix<f64>,
    /// Cost.
    pub cost: f64,
    /// Cost gradient w.r.t. x.
    pub lx: DVector<f64>,
    /// Cost gradient w.r.t. u.
    pub lu: DVector<f64>,
    /// Cost Hessian xx.
    pub lxx: DMatrix<f64>,
    /// Cost Hessian xu.
    pub lxu: DMatrix<f64>,
    /// Cost Hessian uu.
    pub luu: DMatrix<f64>,
    /// Cost buffers.
    pub costs: CostSumData,
    /// Gravity terms (when a cost needs them).
    pub gravity: Option<GravityTerms>,
    grav_pin: Option<Data>,
    grav_work: Option<GravityWork>,
    zeros_nv: DVector<f64>,
    zeros_nu: DVector<f64>,
}

impl DifferentialActionModel {
    /// Free forward dynamics.
    pub fn free(state: StateMultibody, actuation: Actuation, costs: Arc<CostModelSum>) -> Result<Self> {
        let nu = actuation.nu(state.nv);
        Self::check_actuation(&state, actuation)?;
        Ok(Self { state, actuation, costs, dynamics: Dynamics::Free, nu })
    }

    /// Contact forward dynamics.
    pub fn contact(state: StateMultibody, actuation: Actuation, contacts: Arc<ContactModelMultiple>, costs: Arc<CostModelSum>, damping: f64) -> Result<Self> {
        let nu = actuation.nu(state.nv);
        Self::check_actuation(&state, actuation)?;
        if !(damping >= 0.0 && damping.is_finite()) {
            return Err(MpcError::InvalidArgument(format!("the contact damping must be >= 0, got {damping}")));
        }
        Ok(Self { state, actuation, costs, dynamics: Dynamics::Contact { contacts, damping }, nu })
    }

    fn check_actuation(state: &StateMultibody, actuation: Actuation) -> Result<()> {
        if actuation == Actuation::FloatingBase && !state.model().has_free_flyer() {
            return Err(MpcError::InvalidArgument("floating-base actuation needs a free-flyer model".into()));
        }
        Ok(())
    }

    /// Control dimension.
    pub fn nu(&self) -> usize {
        self.nu
    }

    /// The contacts, for contact dynamics.
    pub fn contacts(&self) -> Option<&ContactModelMultiple> {
        match &self.dynamics {
            Dynamics::Contact { contacts, .. } => Some(contacts.as_ref()),
            Dynamics::Free => None,
        }
    }

    fn model(&self) -> &Arc<Model> {
        self.state.model()
    }

    /// Buffers for this model.
    pub fn create_data(&self) -> DamData {
        let m = self.model();
        let (nv, ndx, nu) = (m.nv, self.state.ndx, self.nu);
        let req = self.costs.requirements();
        DamData {
            pin: Data::new(m),
            contacts: self.contacts().map(|c| ActiveContacts::new(m, c)),
            tau: DVector::zeros(nv),
            xout: DVector::zeros(nv),
            fx: DMatrix::zeros(nv, ndx),
            fu: DMatrix::zeros(nv, nu),
            cost: 0.0,
            lx: DVector::zeros(ndx),
            lu: DVector::zeros(nu),
            lxx: DMatrix::zeros(ndx, ndx),
            lxu: DMatrix::zeros(ndx, nu),
            luu: DMatrix::zeros(nu, nu),
            costs: self.costs.create_data(m, nu),
            gravity: req.gravity.then(|| GravityTerms { g: DVector::zeros(nv), dg_dq: DMatrix::zeros(nv, nv) }),
            grav_pin: (req.gravity && !GravityWork::applies(m)).then(|| Data::new(m)),
            grav_work: (req.gravity && GravityWork::applies(m)).then(|| GravityWork::new(m)),
            zeros_nv: DVector::zeros(nv),
            zeros_nu: DVector::zeros(nu),
        }
    }

    fn requirements(&self) -> Requirements {
        self.costs.requirements()
    }

    /// Dynamics and cost at `(x, u)`; `u = None` at the terminal knot (kinematics and cost only).
    pub fn calc(&self, d: &mut DamData, x: &[f64], u: Option<&[f64]>) -> Result<()> {
        let m: &Model = self.model();
        let (nq, nv) = (m.nq, m.nv);
        check_vec("x", x, nq + nv)?;
        let (q, v) = (&x[..nq], &x[nq..]);
        if let Some(u) = u {
            check_vec("u", u, self.nu)?;
            self.actuation.tau(u, d.tau.as_mut_slice());
        } else {
            d.tau.as_mut_slice().fill(0.0);
        }
        let req = self.requirements();
        match (&self.dynamics, u) {
            (Dynamics::Free, Some(_)) => {
                md::aba(m, &mut d.pin, q, v, d.tau.as_slice())?;
                d.xout.copy_from(&d.pin.ddq);
            }
            (Dynamics::Contact { contacts, damping }, Some(_)) => {
                let ac = d.contacts.get_or_insert_with(|| ActiveContacts::new(m, contacts));
                ac.sync(m, contacts);
                if ac.contacts.is_empty() {
                    md::aba(m, &mut d.pin, q, v, d.tau.as_slice())?;
                    d.xout.copy_from(&d.pin.ddq);
                } else {
                    md::contact_dynamics(m, &mut d.pin, &ac.contacts, &mut ac.data, q, v, d.tau.as_slice(), *damping)?;
                    d.xout.copy_from(&ac.data.ddq);
                }
            }
            (_, None) => {
                md::forward_kinematics_v(m, &mut d.pin, q, v)?;
                d.xout.as_mut_slice().fill(0.0);
            }
        }
        if req.com {
            com_from_placements(m, &mut d.pin);
        }
        // the placements at q are in d.pin (ABA or kinematics above)
        self.gravity_terms(d, q, false)?;
        let k = knot!(self, d, m, x, u);
        d.cost = self.costs.calc(&mut d.costs, &k);
        Ok(())
    }

    /// [`Self::calc`] then [`Self::calc_diff`] at a running knot. For free dynamics one pass
    /// of the ABA derivatives gives the acceleration as well (from the factorised mass matrix,
    /// equal to the ABA's to rounding), so the separate ABA of `calc` is skipped.
    pub fn calc_and_diff(&self, d: &mut DamData, x: &[f64], u: &[f64]) -> Result<()> {
        if !matches!(self.dynamics, Dynamics::Free) {
            self.calc(d, x, Some(u))?;
            return self.calc_diff(d, x, Some(u));
        }
        let m: &Model = self.model();
        let (nq, nv) = (m.nq, m.nv);
        check_vec("x", x, nq + nv)?;
        check_vec("u", u, self.nu)?;
        let (q, v) = (&x[..nq], &x[nq..]);
        self.actuation.tau(u, d.tau.as_mut_slice());
        let req = self.requirements();
        self.free_derivatives(d, q, v)?;
        d.xout.copy_from(&d.pin.ddq);
        if req.com {
            com_from_placements(m, &mut d.pin);
        }
        self.gravity_terms(d, q, true)?;
        let u = Some(u);
        let k = knot!(self, d, m, x, u);
        d.cost = self.costs.calc(&mut d.costs, &k);
        if req.com {
            jcom_from_jacobians(m, &mut d.pin);
        }
        let k = knot!(self, d, m, x, u);
        self.costs.calc_diff(&mut d.costs, &k, &mut d.lx, &mut d.lu, &mut d.lxx, &mut d.lxu, &mut d.luu);
        Ok(())
    }

    /// Free forward dynamics derivatives (ABA derivatives, which also give `d.pin.ddq`) into
    /// `d.fx`, `d.fu`.
    fn free_derivatives(&self, d: &mut DamData, q: &[f64], v: &[f64]) -> Result<()> {
        let (m, nv, o) = (self.model(), self.state.nv, self.actuation.offset());
        md::compute_aba_derivatives(m, &mut d.pin, q, v, d.tau.as_slice())?;
        d.fx.columns_mut(0, nv).copy_from(&d.pin.ddq_dq);
        d.fx.columns_mut(nv, nv).copy_from(&d.pin.ddq_dv);
        d.fu.copy_from(&d.pin.minv.columns(o, self.nu));
        Ok(())
    }

    /// `g(q)` (and `dg/dq` with `diff`) into `d.gravity` when a cost asked for them; the
    /// closed form reads the placements at `q` already in `d.pin`.
    fn gravity_terms(&self, d: &mut DamData, q: &[f64], diff: bool) -> Result<()> {
        let m: &Model = self.model();
        let Some(g) = d.gravity.as_mut() else { return Ok(()) };
        if let Some(w) = d.grav_work.as_mut() {
            w.compute(m, &d.pin, &mut g.g, diff.then_some(&mut g.dg_dq));
        } else if let Some(gp) = d.grav_pin.as_mut() {
            if diff {
                md::compute_rnea_derivatives(m, gp, q, d.zeros_nv.as_slice(), d.zeros_nv.as_slice())?;
                g.g.copy_from(&gp.tau);
                g.dg_dq.copy_from(&gp.dtau_dq);
            } else {
                g.g.copy_from(md::compute_generalized_gravity(m, gp, q)?);
            }
        }
        Ok(())
    }

    /// Derivatives of the dynamics and cost at `(x, u)` (after [`Self::calc`] at the same point).
    pub fn calc_diff(&self, d: &mut DamData, x: &[f64], u: Option<&[f64]>) -> Result<()> {
        let m: &Model = self.model();
        let (nq, nv) = (m.nq, m.nv);
        check_vec("x", x, nq + nv)?;
        let (q, v) = (&x[..nq], &x[nq..]);
        let o = self.actuation.offset();
        let req = self.requirements();
        match (&self.dynamics, u) {
            (Dynamics::Free, Some(_)) => {
                self.free_derivatives(d, q, v)?;
            }
            (Dynamics::Contact { contacts, .. }, Some(_)) => {
                let ac = d.contacts.get_or_insert_with(|| ActiveContacts::new(m, contacts));
                if ac.contacts.is_empty() {
                    self.free_derivatives(d, q, v)?;
                } else {
                    md::contact_dynamics_derivatives(m, &mut d.pin, &ac.contacts, &mut ac.data, q, v)?;
                    d.fx.columns_mut(0, nv).copy_from(&ac.data.ddq_dq);
                    d.fx.columns_mut(nv, nv).copy_from(&ac.data.ddq_dv);
                    d.fu.copy_from(&ac.data.ddq_dtau.columns(o, self.nu));
                }
            }
            (_, None) => {
                md::compute_forward_kinematics_derivatives(m, &mut d.pin, q, v, d.zeros_nv.as_slice())?;
                d.fx.as_mut_slice().fill(0.0);
                d.fu.as_mut_slice().fill(0.0);
            }
        }
        if req.com {
            jcom_from_jacobians(m, &mut d.pin);
        }
        self.gravity_terms(d, q, true)?;
        let k = knot!(self, d, m, x, u);
        self.costs.calc_diff(&mut d.costs, &k, &mut d.lx, &mut d.lu, &mut d.lxx, &mut d.lxu, &mut d.luu);
        Ok(())
    }
}

/// Generalised gravity `g(q)` and `dg/dq` in closed form for fixed-base chains of revolute
/// joints, from the world placements the action model has already computed at `q` (no second
/// kinematics pass, and no full RNEA derivatives at `v = a = 0`).
///
/// With the world axis `a_i` and origin `p_i` of joint `i`, the subtree mass `M_i` and first
/// moment `h_i`, and `w_i = h_i - M_i p_i`: `g_i = -gamma . (a_i x w_i)` (gamma: gravity), and
/// `dg_i/dq_k = dg_k/dq_i = -gamma . ((a_k x a_i) x w_i + a_i x (a_k x w_i))` for `k`
/// supporting `i`, 0 for joints on different branches.
#[derive(Clone, Debug)]
struct GravityWork {
    /// World joint axes.
    axis: Vec<md::spatial::Vec3>,
    /// `w_i = h_i - M_i p_i`.
    w: Vec<md::spatial::Vec3>,
    /// Subtree first moments `h_i`.
    h: Vec<md::spatial::Vec3>,
    /// Subtree masses.
    mass: Vec<f64>,
}

impl GravityWork {
    /// True for fixed-base models whose joints are all revolute (1 DoF, `q` or `(cos, sin)`).
    fn applies(m: &Model) -> bool {
        !m.has_free_flyer() && m.joints.iter().skip(1).all(|j| matches!(j.kind, md::JointType::Revolute(_) | md::JointType::RevoluteUnbounded(_)))
    }

    fn new(m: &Model) -> Self {
        let n = m.njoints();
        let z = md::spatial::Vec3::zeros();
        Self { axis: vec![z; n], w: vec![z; n], h: vec![z; n], mass: vec![0.0; n] }
    }

    fn compute(&mut self, m: &Model, pin: &Data, g: &mut DVector<f64>, dg: Option<&mut DMatrix<f64>>) {
        let n = m.njoints();
        let gamma = m.gravity.linear;
        for i in 0..n {
            self.h[i] = md::spatial::Vec3::zeros();
            self.mass[i] = 0.0;
        }
        for i in (1..n).rev() {
            let y = &m.inertias[i];
            let c = pin.o_mi[i].act_point(&y.lever);
            self.h[i] += c * y.mass;
            self.mass[i] += y.mass;
            let p = m.parents[i];
            let (hi, mi) = (self.h[i], self.mass[i]);
            self.h[p] += hi;
            self.mass[p] += mi;
            let local = match &m.joints[i].kind {
                md::JointType::Revolute(a) | md::JointType::RevoluteUnbounded(a) => a.vector(),
                _ => md::spatial::Vec3::zeros(),
            };
            self.axis[i] = pin.o_mi[i].rotation * local;
            self.w[i] = hi - pin.o_mi[i].translation * mi;
        }
        for i in 1..n {
            let iv = m.joints[i].idx_v;
            g[iv] = -gamma.dot(&self.axis[i].cross(&self.w[i]));
        }
        let Some(dg) = dg else { return };
        dg.as_mut_slice().fill(0.0);
        for i in 1..n {
            let iv = m.joints[i].idx_v;
            let (ai, wi) = (self.axis[i], self.w[i]);
            // Both expansions reduce (a x (b x c) = b (a.c) - c (a.b)) to
            // -(gamma.a_i)(a_k.w_i) + (gamma.w_i)(a_i.a_k): dg/dq is symmetric.
            let (ga, gw) = (gamma.dot(&ai), gamma.dot(&wi));
            let mut k = i;
            while k > 0 {
                let kv = m.joints[k].idx_v;
                let ak = self.axis[k];
                let v = gw * ai.dot(&ak) - ga * ak.dot(&wi);
                dg[(iv, kv)] = v;
                dg[(kv, iv)] = v;
                k = m.parents[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed-form gravity terms equal the RNEA (and its derivatives) at v = a = 0.
    #[test]
    fn closed_form_gravity_matches_rnea_derivatives() -> Result<()> {
        let m = md::load_preset(md::Preset::TalosArm6, None)?;
        assert!(GravityWork::applies(&m));
        let mut w = GravityWork::new(&m);
        let (mut pin, mut rd) = (Data::new(&m), Data::new(&m));
        let z = vec![0.0; m.nv];
        for s in 0..20 {
            let q: Vec<f64> = (0..m.nq).map(|i| (0.7 * (i + 3 * s) as f64).sin()).collect();
            md::forward_kinematics(&m, &mut pin, &q)?;
            let (mut g, mut dg) = (DVector::zeros(m.nv), DMatrix::zeros(m.nv, m.nv));
            w.compute(&m, &pin, &mut g, Some(&mut dg));
            md::compute_rnea_derivatives(&m, &mut rd, &q, &z, &z)?;
            assert!((&g - &rd.tau).amax() < 1e-10, "g: {}", (&g - &rd.tau).amax());
            assert!((&dg - &rd.dtau_dq).amax() < 1e-10, "dg/dq: {}", (&dg - &rd.dtau_dq).amax());
        }
        Ok(())
    }
}
