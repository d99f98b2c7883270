//! Articulated-body algorithm (forward dynamics), in local frames.

use crate::data::Data;
use crate::error::{DynamicsError, Result};
use crate::joint::JointType;
use crate::kinematics::check_data;
use crate::model::{check_vector, Model};
use crate::rnea::check_fext;
use crate::spatial::{ArticulatedInertia, Force, Mat3, Mat6, Motion, Vec3};
use nalgebra::{DVector, Vector6};

#[inline]
fn force_from_vec(v: &Vector6<f64>) -> Force {
    Force::new(Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5]))
}

/// ABA core without checks; writes `data.ddq`.
pub(crate) fn aba_impl(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()> {
    fma_dispatch!(aba_body(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()>)
}

#[inline(always)]
fn aba_body(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()> {
    let n = model.njoints();
    for i in 1..n {
        let j = &model.joints[i];
        let jm = j.kind.placement(&q[j.idx_q..j.idx_q + j.nq()]);
        let li = model.joint_placements[i].mul(&jm);
        let p = model.parents[i];
        let vj = j.kind.velocity(&v[j.idx_v..j.idx_v + j.nv()]);
        let vi = if p > 0 { li.act_inv_motion(&data.v[p]) + vj } else { vj };
        data.o_mi[i] = if p > 0 { data.o_mi[p].mul(&li) } else { li };
        data.c[i] = vi.cross(&vj);
        let y = &model.inertias[i];
        data.y_aba[i] = ArticulatedInertia::from_inertia(y);
        let mut pa = vi.cross_force(&y.mul_motion(&vi));
        if let Some(fe) = fext {
            pa -= fe[i];
        }
        data.p_a[i] = pa;
        data.v[i] = vi;
        data.li_mi[i] = li;
    }
    for i in (1..n).rev() {
        let j = &model.joints[i];
        let iv = j.idx_v;
        let p = model.parents[i];
        let ia = data.y_aba[i];
        match j.kind {
            JointType::FreeFlyer => {
                let mut d = ia.matrix();
                for k in 0..6 {
                    d[(k, k)] += model.armature[iv + k];
                }
                let dinv = d.try_inverse().ok_or_else(|| DynamicsError::Numerical("singular articulated inertia".into()))?;
                let pa = data.p_a[i].to_vector();
                let mut u = Vector6::zeros();
                for k in 0..6 {
                    u[k] = tau[iv + k] - pa[k];
                    data.u[iv + k] = u[k];
                }
                data.dinv[i] = dinv;
                if p > 0 {
                    // Ia - U D^-1 U^T with U = Ia: Ia (I - D^-1 Ia)
                    let iam = ia.matrix();
                    let udinv = iam * dinv;
                    let ia_new = iam - udinv * iam.transpose();
                    let c = data.c[i].to_vector();
                    let pa_new = pa + ia_new * c + udinv * u;
                    let ia_new = ArticulatedInertia::from_matrix(&ia_new);
                    let tf = ia_new.transformed(&data.li_mi[i]);
                    data.y_aba[p].add_assign(&tf);
                    let fp = data.li_mi[i].act_force(&force_from_vec(&pa_new));
                    data.p_a[p] += fp;
                }
            }
            _ => {
                let s = j.kind.axis_motion();
                let uf = ia.mul_motion(&s);
                let d = uf.dot(&s) + model.armature[iv];
                if !(d > 0.0) {
                    return Err(DynamicsError::Numerical(format!("non-positive articulated inertia at joint '{}'", model.names[i])));
                }
                let dinv = 1.0 / d;
                let u = tau[iv] - data.p_a[i].dot(&s);
                data.u[iv] = u;
                data.dinv[i][(0, 0)] = dinv;
                data.u_cols.as_mut_slice()[6 * iv..6 * iv + 6].copy_from_slice(uf.to_vector().as_slice());
                if p > 0 {
                    let (ul, ua) = (uf.linear * dinv.sqrt(), uf.angular * dinv.sqrt());
                    let mut ian = ia;
                    ian.a -= ul * ul.transpose();
                    ian.b -= ul * ua.transpose();
                    ian.d -= ua * ua.transpose();
                    let c = &data.c[i];
                    let mut pa = data.p_a[i] + ian.mul_motion(c);
                    pa.linear += uf.linear * (dinv * u);
                    pa.angular += uf.angular * (dinv * u);
                    let tf = ian.transformed(&data.li_mi[i]);
                    data.y_aba[p].add_assign(&tf);
                    let fp = data.li_mi[i].act_force(&pa);
                    data.p_a[p] += fp;
                }
            }
        }
    }
    let minus_g = -model.gravity;
    for i in 1..n {
        let j = &model.joints[i];
        let iv = j.idx_v;
        let p = model.parents[i];
        let a_parent = if p > 0 { data.a[p] } else { minus_g };
        let mut ai = data.li_mi[i].act_inv_motion(&a_parent) + data.c[i];
        match j.kind {
            JointType::FreeFlyer => {
                let iam = data.y_aba[i].matrix();
                let av = ai.to_vector();
                let mut rhs = Vector6::zeros();
                for k in 0..6 {
                    rhs[k] = data.u[iv + k];
                }
                let dd = data.dinv[i] * (rhs - iam.transpose() * av);
                for k in 0..6 {
                    data.ddq[iv + k] = dd[k];
                }
                ai += Motion::new(Vec3::new(dd[0], dd[1], dd[2]), Vec3::new(dd[3], dd[4], dd[5]));
            }
            _ => {
                let s = j.kind.axis_motion();
                let ucol = &data.u_cols.as_slice()[6 * iv..6 * iv + 6];
                let ut_a = Force::from_slice(ucol).dot(&ai);
                let dd = data.dinv[i][(0, 0)] * (data.u[iv] - ut_a);
                data.ddq[iv] = dd;
                ai += s.scale(dd);
            }
        }
        data.a[i] = ai;
    }
    Ok(())
}

/// Forward dynamics `ddq = M^-1 (tau - b)` by the articulated-body algorithm, into `data.ddq`.
pub fn aba<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], tau: &[f64]) -> Result<&'d DVector<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("tau", tau, model.nv)?;
    aba_impl(model, data, q, v, tau, None)?;
    Ok(&data.ddq)
}

/// Forward dynamics with external forces (one per joint, in the joint frame).
pub fn aba_fext<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: &[Force]) -> Result<&'d DVector<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("tau", tau, model.nv)?;
    check_fext(model, fext)?;
    aba_impl(model, data, q, v, tau, Some(fext))?;
    Ok(&data.ddq)
}

#[allow(dead_code)]
fn _unused(_: Mat3, _: Mat6) {}
