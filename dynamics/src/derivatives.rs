//! Analytical derivatives: RNEA (inverse dynamics), ABA (forward dynamics), forward
//! kinematics, and frame velocities / accelerations. World-frame recursions of Carpentier &
//! Mansard (2018), as in Pinocchio.

use crate::crba::{cholesky_decompose, minv_from_cholesky, symmetrize_upper};
use crate::data::{col_force, col_motion, set_col_force, set_col_motion, Data};
use crate::error::{DynamicsError, Result};
use crate::jacobian::fill_joint_columns;
use crate::kinematics::{check_data, check_frame, ReferenceFrame};
use crate::model::{check_vector, FrameIndex, JointIndex, Model};
use crate::rnea::check_fext;
use crate::spatial::{skew, Force, Mat6, Motion, SE3};
use nalgebra::{DMatrix, Vector6};

#[inline]
fn mat6_mul_motion(m: &Mat6, x: &Motion) -> Force {
    let v: Vector6<f64> = m * x.to_vector();
    Force::from_slice(v.as_slice())
}

#[inline]
fn mat6_tr_mul_motion(m: &Mat6, x: &Motion) -> Force {
    let v: Vector6<f64> = m.tr_mul(&x.to_vector());
    Force::from_slice(v.as_slice())
}

/// Adds Pinocchio's "force cross matrix" of `f` to `m`.
#[inline]
fn add_force_cross_matrix(f: &Force, m: &mut Mat6) {
    let sl = skew(&(-f.linear));
    let sa = skew(&(-f.angular));
    for r in 0..3 {
        for c in 0..3 {
            m[(r, 3 + c)] += sl[(r, c)];
            m[(3 + r, c)] += sl[(r, c)];
            m[(3 + r, 3 + c)] += sa[(r, c)];
        }
    }
}

/// Forward pass shared by the RNEA derivatives and the kinematics derivatives: world-frame
/// velocities/accelerations and the kinematic partials `dJ, dVdq, dAdq, dAdv` (with `-g` folded
/// into `oa_gf[0]` when `with_gravity`).
fn kinematics_derivatives_forward(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64], with_gravity: bool) {
    data.oa_gf[0] = if with_gravity { -model.gravity } else { Motion::zero() };
    data.ov[0] = Motion::zero();
    data.oa[0] = Motion::zero();
    for i in 1..model.njoints() {
        let j = &model.joints[i];
        let jm = j.kind.placement(&q[j.idx_q..j.idx_q + j.nq()]);
        let li = model.joint_placements[i].mul(&jm);
        let p = model.parents[i];
        let vj = j.kind.velocity(&v[j.idx_v..j.idx_v + j.nv()]);
        let aj = j.kind.velocity(&a[j.idx_v..j.idx_v + j.nv()]);
        let (om, vi, ai) = if p > 0 {
            let vi = li.act_inv_motion(&data.v[p]) + vj;
            (data.o_mi[p].mul(&li), vi, li.act_inv_motion(&data.a[p]) + aj + vi.cross(&vj))
        } else {
            (li, vj, aj + vj.cross(&vj))
        };
        data.li_mi[i] = li;
        data.o_mi[i] = om;
        data.v[i] = vi;
        data.a[i] = ai;
        let ov = om.act_motion(&vi);
        let oa = om.act_motion(&ai);
        data.ov[i] = ov;
        data.oa[i] = oa;
        data.oa_gf[i] = if with_gravity { oa - model.gravity } else { oa };
        fill_joint_columns(model, data, i);
        let (ovp, oagfp) = (data.ov[p], data.oa_gf[p]);
        for k in j.idx_v..j.idx_v + j.nv() {
            let jk = col_motion(&data.j, k);
            let djk = ov.cross(&jk);
            set_col_motion(&mut data.dj, k, &djk);
            let mut dadq = oagfp.cross(&jk);
            let mut dadv = djk;
            if p > 0 {
                let dvdq = ovp.cross(&jk);
                set_col_motion(&mut data.dvdq, k, &dvdq);
                dadq += ovp.cross(&dvdq);
                dadv += dvdq;
            } else {
                set_col_motion(&mut data.dvdq, k, &Motion::zero());
            }
            set_col_motion(&mut data.dadq, k, &dadq);
            set_col_motion(&mut data.dadv, k, &dadv);
        }
    }
}

/// RNEA derivatives core without checks. Fills `data.tau`, `data.dtau_dq`, `data.dtau_dv`,
/// `data.m` (= dtau/da, full), and the kinematic derivatives (gravity removed).
pub(crate) fn rnea_derivatives_impl(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64], fext: Option<&[Force]>) {
    kinematics_derivatives_forward(model, data, q, v, a, true);
    for i in 1..model.njoints() {
        let om = data.o_mi[i];
        let y = om.act_inertia(&model.inertias[i]);
        data.o_ycrb[i] = y;
        let ov = data.ov[i];
        let oh = y.mul_motion(&ov);
        data.oh[i] = oh;
        let mut of = y.mul_motion(&data.oa_gf[i]) + ov.cross_force(&oh);
        if let Some(fe) = fext {
            of -= om.act_force(&fe[i]);
        }
        data.of[i] = of;
        let mut dy = y.variation(&ov);
        add_force_cross_matrix(&oh, &mut dy);
        data.do_ycrb[i] = dy;
    }
    data.dtau_dq.as_mut_slice().fill(0.0);
    data.dtau_dv.as_mut_slice().fill(0.0);
    data.m.as_mut_slice().fill(0.0);
    for i in (1..model.njoints()).rev() {
        let j = &model.joints[i];
        let (iv, nvj) = (j.idx_v, j.nv());
        let nsub = model.nv_subtree[i];
        let p = model.parents[i];
        let y = data.o_ycrb[i];
        let dy = data.do_ycrb[i];
        let of = data.of[i];
        for k in iv..iv + nvj {
            let jk = col_motion(&data.j, k);
            data.tau[k] = of.dot(&jk);
            set_col_force(&mut data.dfda, k, &y.mul_motion(&jk));
            let mut dfdq = y.mul_motion(&col_motion(&data.dadq, k));
            if p > 0 {
                dfdq += mat6_mul_motion(&dy, &col_motion(&data.dvdq, k));
            }
            set_col_force(&mut data.dfdq, k, &dfdq);
            // dYtJ^T = J^T dY: stored as forces in fcrb[0]
            set_col_force(&mut data.fcrb[0], k, &mat6_tr_mul_motion(&dy, &jk));
        }
        for k in iv..iv + nvj {
            let jk = col_motion(&data.j, k);
            for c in iv..iv + nsub {
                data.m[(k, c)] = col_force(&data.dfda, c).dot(&jk);
            }
        }
        // Rows of the strict subtree, columns of this joint.
        for k in iv..iv + nvj {
            let dadq = col_motion(&data.dadq, k);
            let dvdq = col_motion(&data.dvdq, k);
            let dadv = col_motion(&data.dadv, k);
            let jk = col_motion(&data.j, k);
            for r in iv + nvj..iv + nsub {
                let fa = col_force(&data.dfda, r);
                let dyj = col_force(&data.fcrb[0], r);
                data.dtau_dq[(r, k)] = fa.dot(&dadq) + dyj.dot(&dvdq);
                data.dtau_dv[(r, k)] = fa.dot(&dadv) + dyj.dot(&jk);
            }
        }
        for k in iv..iv + nvj {
            let jk = col_motion(&data.j, k);
            for c in iv..iv + nsub {
                data.dtau_dq[(k, c)] = col_force(&data.dfdq, c).dot(&jk);
            }
        }
        for k in iv..iv + nvj {
            let jk = col_motion(&data.j, k);
            let f = col_force(&data.dfdq, k) + jk.cross_force(&of);
            set_col_force(&mut data.dfdq, k, &f);
            let fv = mat6_mul_motion(&dy, &jk) + y.mul_motion(&col_motion(&data.dadv, k));
            set_col_force(&mut data.dfdv, k, &fv);
        }
        for k in iv..iv + nvj {
            let jk = col_motion(&data.j, k);
            for c in iv..iv + nsub {
                data.dtau_dv[(k, c)] = col_force(&data.dfdv, c).dot(&jk);
            }
        }
        if p > 0 {
            data.o_ycrb[p] = data.o_ycrb[p].add(&y);
            data.do_ycrb[p] += dy;
            data.of[p] += of;
        }
    }
    // Remove gravity from the acceleration derivatives (they are kinematic quantities).
    for k in 0..model.nv {
        let jk = col_motion(&data.j, k);
        let mut m = col_motion(&data.dadq, k);
        m.linear += model.gravity.linear.cross(&jk.angular);
        set_col_motion(&mut data.dadq, k, &m);
    }
    for k in 0..model.nv {
        data.tau[k] += model.armature[k] * a[k];
        data.m[(k, k)] += model.armature[k];
    }
    symmetrize_upper(&mut data.m);
}

/// Partial derivatives of inverse dynamics at `(q, v, a)`: `data.dtau_dq`, `data.dtau_dv`, and
/// `data.m` (= dtau/da). `data.tau` holds the torque.
pub fn compute_rnea_derivatives(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    rnea_derivatives_impl(model, data, q, v, a, None);
    Ok(())
}

/// RNEA derivatives with external forces held fixed in the joint frames.
pub fn compute_rnea_derivatives_fext(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64], fext: &[Force]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    check_fext(model, fext)?;
    rnea_derivatives_impl(model, data, q, v, a, Some(fext));
    Ok(())
}

/// Partial derivatives of forward dynamics: `data.ddq_dq`, `data.ddq_dv`, and `data.minv`
/// (= dddq/dtau). `data.ddq` holds the acceleration.
pub fn compute_aba_derivatives(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64]) -> Result<()> {
    aba_derivatives_checked(model, data, q, v, tau, None)
}

/// ABA derivatives with external forces (one per joint, in the joint frame).
pub fn compute_aba_derivatives_fext(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: &[Force]) -> Result<()> {
    check_fext(model, fext)?;
    aba_derivatives_checked(model, data, q, v, tau, Some(fext))
}

fn aba_derivatives_checked(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("tau", tau, model.nv)?;
    aba_derivatives_impl(model, data, q, v, tau, fext)
}

pub(crate) fn aba_derivatives_impl(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()> {
    crate::aba::aba_impl(model, data, q, v, tau, fext)?;
    let ddq = std::mem::take(&mut data.ddq);
    rnea_derivatives_impl(model, data, q, v, ddq.as_slice(), fext);
    data.ddq = ddq;
    cholesky_decompose(model, data)?;
    minv_from_cholesky(model, data);
    data.ddq_dq.gemm(-1.0, &data.minv, &data.dtau_dq, 0.0);
    data.ddq_dv.gemm(-1.0, &data.minv, &data.dtau_dv, 0.0);
    Ok(())
}

/// Kinematic derivatives at `(q, v, a)` (world frame): `data.dvdq`, `data.dadq`, `data.dadv`,
/// with `data.j`, `data.dj`, `data.ov`, `data.oa` as by-products.
pub fn compute_forward_kinematics_derivatives(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    kinematics_derivatives_forward(model, data, q, v, a, false);
    Ok(())
}

/// Output blocks of [`frame_acceleration_derivatives`], each 6 x nv.
#[derive(Clone, Debug)]
pub struct FrameAccelerationDerivatives {
    /// d(velocity)/dq.
    pub v_dq: DMatrix<f64>,
    /// d(acceleration)/dq.
    pub a_dq: DMatrix<f64>,
    /// d(acceleration)/dv.
    pub a_dv: DMatrix<f64>,
    /// d(acceleration)/da (the frame Jacobian).
    pub a_da: DMatrix<f64>,
}

impl FrameAccelerationDerivatives {
    /// Zeroed blocks for a model.
    pub fn new(model: &Model) -> Self {
        let z = || DMatrix::zeros(6, model.nv);
        Self { v_dq: z(), a_dq: z(), a_dv: z(), a_da: z() }
    }
}

/// Joint-level acceleration derivatives (Pinocchio's `getJointAccelerationDerivatives`) of a
/// point attached to `joint`, written into `out`; requires the kinematic derivatives of
/// [`compute_forward_kinematics_derivatives`] or [`compute_rnea_derivatives`].
pub(crate) fn joint_acceleration_derivatives(model: &Model, data: &Data, joint: JointIndex, rf: ReferenceFrame, out: &mut FrameAccelerationDerivatives) {
    out.v_dq.as_mut_slice().fill(0.0);
    out.a_dq.as_mut_slice().fill(0.0);
    out.a_dv.as_mut_slice().fill(0.0);
    out.a_da.as_mut_slice().fill(0.0);
    let o_last = data.o_mi[joint];
    let (v_last_w, a_last_w) = (data.ov[joint], data.oa[joint]);
    let v_last_l = data.v[joint];
    let translate = |m: &Motion| Motion::new(m.linear - o_last.translation.cross(&m.angular), m.angular);
    let mut i = joint;
    while i > 0 {
        let j = &model.joints[i];
        let p = model.parents[i];
        for k in j.idx_v..j.idx_v + j.nv() {
            let jk = col_motion(&data.j, k);
            let djk = col_motion(&data.dj, k);
            match rf {
                ReferenceFrame::World => {
                    let vtmp = if p > 0 { data.ov[p] - v_last_w } else { -v_last_w };
                    let vdq = vtmp.cross(&jk);
                    let atmp = if p > 0 { data.oa[p] - a_last_w } else { -a_last_w };
                    let mut adq = atmp.cross(&jk);
                    if p > 0 {
                        adq += vtmp.cross(&djk);
                    }
                    set_col_motion(&mut out.a_da, k, &jk);
                    set_col_motion(&mut out.v_dq, k, &vdq);
                    set_col_motion(&mut out.a_dv, k, &(vdq + djk));
                    set_col_motion(&mut out.a_dq, k, &adq);
                }
                ReferenceFrame::LocalWorldAligned => {
                    let ada = translate(&jk);
                    let mut vtmp = if p > 0 { data.ov[p] - v_last_w } else { -v_last_w };
                    vtmp.linear += vtmp.angular.cross(&o_last.translation);
                    let vdq = vtmp.cross(&ada);
                    let adv0 = translate(&djk);
                    let mut atmp = if p > 0 { data.oa[p] - a_last_w } else { -a_last_w };
                    atmp.linear += atmp.angular.cross(&o_last.translation);
                    let mut adq = atmp.cross(&ada);
                    if p > 0 {
                        adq += vtmp.cross(&adv0);
                    }
                    set_col_motion(&mut out.a_da, k, &ada);
                    set_col_motion(&mut out.v_dq, k, &vdq);
                    set_col_motion(&mut out.a_dv, k, &(adv0 + vdq));
                    set_col_motion(&mut out.a_dq, k, &adq);
                }
                ReferenceFrame::Local => {
                    let ada = o_last.act_inv_motion(&jk);
                    set_col_motion(&mut out.a_da, k, &ada);
                    let (vtmp, vdq) = if p > 0 {
                        let vt = o_last.act_inv_motion(&data.ov[p]);
                        let vdq = vt.cross(&ada);
                        set_col_motion(&mut out.v_dq, k, &vdq);
                        (vt - v_last_l, vdq)
                    } else {
                        (-v_last_l, Motion::zero())
                    };
                    let adv = vtmp.cross(&ada) + o_last.act_inv_motion(&djk);
                    set_col_motion(&mut out.a_dv, k, &adv);
                    if p > 0 {
                        let at = o_last.act_inv_motion(&data.oa[p]);
                        let adq = at.cross(&ada) + vtmp.cross(&vdq);
                        set_col_motion(&mut out.a_dq, k, &adq);
                    }
                }
            }
        }
        i = p;
    }
}

/// Moves joint-level derivative columns to a frame at `placement` on the joint.
pub(crate) fn joint_to_frame_derivatives(model: &Model, data: &Data, joint: JointIndex, placement: &SE3, rf: ReferenceFrame, out: &mut FrameAccelerationDerivatives) {
    if joint == 0 {
        return;
    }
    let last = model.joints[joint].idx_v + model.joints[joint].nv() - 1;
    let trans = data.o_mi[joint].rotation * placement.translation;
    let mut col = Some(last);
    while let Some(c) = col {
        for m in [&mut out.v_dq, &mut out.a_dq, &mut out.a_dv, &mut out.a_da] {
            let x = col_motion(m, c);
            let y = match rf {
                ReferenceFrame::World => x,
                ReferenceFrame::Local => placement.act_inv_motion(&x),
                ReferenceFrame::LocalWorldAligned => Motion::new(x.linear - trans.cross(&x.angular), x.angular),
            };
            set_col_motion(m, c, &y);
        }
        col = model.parents_from_row[c];
    }
}

/// Derivatives of a frame's spatial velocity and acceleration with respect to q, v and a, after
/// [`compute_forward_kinematics_derivatives`] (or [`compute_rnea_derivatives`]).
pub fn frame_acceleration_derivatives(
    model: &Model,
    data: &Data,
    frame: FrameIndex,
    rf: ReferenceFrame,
    out: &mut FrameAccelerationDerivatives,
) -> Result<()> {
    check_data(model, data)?;
    check_frame(model, frame)?;
    if out.v_dq.shape() != (6, model.nv) || out.a_dq.shape() != (6, model.nv) || out.a_dv.shape() != (6, model.nv) || out.a_da.shape() != (6, model.nv) {
        return Err(DynamicsError::InvalidArgument("derivative blocks must be 6 x nv".into()));
    }
    let f = &model.frames[frame];
    joint_acceleration_derivatives(model, data, f.parent_joint, rf, out);
    joint_to_frame_derivatives(model, data, f.parent_joint, &f.placement, rf, out);
    Ok(())
}
