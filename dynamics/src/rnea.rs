//! Recursive Newton-Euler algorithm: inverse dynamics, generalised gravity, nonlinear effects.

use crate::data::Data;
use crate::error::{DynamicsError, Result};
use crate::kinematics::{check_data, joint_li, joint_motion};
use crate::model::{check_vector, Model};
use crate::spatial::{Force, Motion};
use nalgebra::DVector;

/// Inverse dynamics core (no checks). `a = None` means zero acceleration; `with_v = false`
/// means zero velocity. External forces are given per joint in the joint frame. Updates
/// `data.li_mi`, `data.v`, `data.a_gf`, `data.f` and `data.tau` (not the world placements,
/// as Pinocchio's `rnea`).
pub(crate) fn rnea_impl(model: &Model, data: &mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>, fext: Option<&[Force]>) {
    match (v, a) {
        (Some(v), Some(a)) => rnea_pass::<true, true>(model, data, q, v, a, fext),
        (Some(v), None) => rnea_pass::<true, false>(model, data, q, v, &[], fext),
        (None, Some(a)) => rnea_pass::<false, true>(model, data, q, &[], a, fext),
        (None, None) => rnea_pass::<false, false>(model, data, q, &[], &[], fext),
    }
}

fn rnea_pass<const V: bool, const A: bool>(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64], fext: Option<&[Force]>) {
    data.a_gf[0] = -model.gravity;
    for i in 1..model.njoints() {
        let li = joint_li(model, i, q);
        let p = model.parents[i];
        let y = &model.inertias[i];
        let mut agf = li.act_inv_motion(&data.a_gf[p]);
        if A {
            agf += joint_motion(model, i, a);
        }
        let mut f;
        if V {
            let vj = joint_motion(model, i, v);
            let vi = if p > 0 { li.act_inv_motion(&data.v[p]) + vj } else { vj };
            agf += vi.cross(&vj);
            f = y.mul_motion(&agf);
            f += vi.cross_force(&y.mul_motion(&vi));
            data.v[i] = vi;
        } else {
            data.v[i] = Motion::zero();
            f = y.mul_motion(&agf);
        }
        if let Some(fe) = fext {
            f -= fe[i];
        }
        data.a_gf[i] = agf;
        data.f[i] = f;
        data.li_mi[i] = li;
    }
    let tau = data.tau.as_mut_slice();
    for i in (1..model.njoints()).rev() {
        let j = &model.joints[i];
        let fi = data.f[i];
        j.kind.st_force(&fi, &mut tau[j.idx_v..]);
        let p = model.parents[i];
        if p > 0 {
            let fp = data.li_mi[i].act_force(&fi);
            data.f[p] += fp;
        }
    }
    if A {
        for ((t, arm), ak) in tau.iter_mut().zip(model.armature.iter()).zip(a.iter()) {
            *t += arm * ak;
        }
    }
}

pub(crate) fn check_fext(model: &Model, fext: &[Force]) -> Result<()> {
    if fext.len() != model.njoints() {
        return Err(DynamicsError::DimensionMismatch { what: "fext (one force per joint)", expected: model.njoints(), got: fext.len() });
    }
    if fext.iter().any(|f| !(f.linear.iter().chain(f.angular.iter()).all(|x| x.is_finite()))) {
        return Err(DynamicsError::NonFinite { what: "fext", index: 0 });
    }
    Ok(())
}

/// Inverse dynamics `tau = M(q) a + b(q, v)` (armature included), into `data.tau`.
pub fn rnea<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<&'d DVector<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    rnea_impl(model, data, q, Some(v), Some(a), None);
    Ok(&data.tau)
}

/// Inverse dynamics with external forces `fext` (one per joint, in the joint frame):
/// `tau = M a + b - sum J_i^T fext_i`.
pub fn rnea_fext<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], a: &[f64], fext: &[Force]) -> Result<&'d DVector<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    check_fext(model, fext)?;
    rnea_impl(model, data, q, Some(v), Some(a), Some(fext));
    Ok(&data.tau)
}

/// Generalised gravity `g(q)`, into `data.g`.
pub fn compute_generalized_gravity<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DVector<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    rnea_impl(model, data, q, None, None, None);
    data.g.copy_from(&data.tau);
    Ok(&data.g)
}

/// Nonlinear effects `b(q, v)` (Coriolis, centrifugal and gravity), into `data.nle`.
pub fn nonlinear_effects<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64]) -> Result<&'d DVector<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    rnea_impl(model, data, q, Some(v), None, None);
    data.nle.copy_from(&data.tau);
    Ok(&data.nle)
}
