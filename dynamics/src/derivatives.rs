//! Analytical derivatives: RNEA (inverse dynamics), ABA (forward dynamics), forward
//! kinematics, and frame velocities / accelerations. World-frame recursions of Carpentier &
//! Mansard (2018), as in Pinocchio.

use crate::crba::{add_armature, minv_from_cholesky, udut_factor, udut_solve};
use crate::data::{col_motion, cols6, cols6_mut, set_col_motion, Data};
use crate::error::{DynamicsError, Result};
use crate::kinematics::{check_data, check_frame, ReferenceFrame};
use crate::linalg::gemm_sparse_b;
use crate::model::{check_vector, FrameIndex, JointIndex, Model};
use crate::rnea::check_fext;
use crate::spatial::{cross, Force, Motion, Vec3, SE3};
use crate::world;
use nalgebra::DMatrix;

/// RNEA derivatives core without checks. Fills `data.tau`, `data.dtau_dq`, `data.dtau_dv`,
/// `data.m` (= dtau/da, full), and the world-frame kinematic derivatives (gravity removed).
pub(crate) fn rnea_derivatives_impl(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64], fext: Option<&[Force]>) {
    world::forward::<true, true>(model, data, q, v, Some(a), fext, true);
    world::backward(model, data, world::Outputs { mass_matrix: true, tau: true, derivatives: true, second_pass: false });
    // Remove gravity from the acceleration derivatives (they are kinematic quantities).
    let gl = model.gravity.linear;
    let (jc, daq) = (cols6(&data.j), cols6_mut(&mut data.dadq));
    for (dk, jk) in daq.iter_mut().zip(jc.iter()) {
        let c = cross(&gl, &Vec3::new(jk[3], jk[4], jk[5]));
        dk[0] += c.x;
        dk[1] += c.y;
        dk[2] += c.z;
    }
    for ((t, arm), ak) in data.tau.iter_mut().zip(model.armature.iter()).zip(a.iter()) {
        *t += arm * ak;
    }
    add_armature(model, &mut data.m);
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
    fma_dispatch!(aba_derivatives_body(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()>)
}

#[inline(always)]
fn aba_derivatives_body(model: &Model, data: &mut Data, q: &[f64], v: &[f64], tau: &[f64], fext: Option<&[Force]>) -> Result<()> {
    // 1. Kinematics, M and b(q, v) in one world-frame pass (the articulated-body recursion is
    //    not needed: the tree-sparse factorisation of M gives ddq and M^-1).
    world::forward::<true, true>(model, data, q, v, None, fext, true);
    world::backward(model, data, world::Outputs { mass_matrix: true, tau: true, derivatives: false, second_pass: false });
    add_armature(model, &mut data.m);
    let Data { m, chol_u, chol_ut, chol_d, chol_dinv, tmp_nv, ddq, tau: nle, .. } = data;
    udut_factor(model, m.as_slice(), chol_u.as_mut_slice(), chol_ut.as_mut_slice(), chol_d.as_mut_slice(), chol_dinv.as_mut_slice(), tmp_nv.as_mut_slice())?;
    for ((x, t), b) in ddq.iter_mut().zip(tau.iter()).zip(nle.iter()) {
        *x = t - b;
    }
    udut_solve(model, chol_u.as_slice(), chol_ut.as_slice(), chol_dinv.as_slice(), ddq.as_mut_slice());
    // 2. Accelerations, then the derivative backward pass on the composite inertias of step 1.
    world::forward_accelerations(model, data);
    world::backward(model, data, world::Outputs { mass_matrix: false, tau: true, derivatives: true, second_pass: true });
    for ((t, arm), ak) in data.tau.iter_mut().zip(model.armature.iter()).zip(data.ddq.iter()) {
        *t += arm * ak;
    }
    // 3. M^-1 and the products with the (tree-sparse) torque derivatives.
    minv_from_cholesky(model, data);
    let Data { minv, dtau_dq, dtau_dv, ddq_dq, ddq_dv, pattern, .. } = data;
    let nv = model.nv;
    gemm_sparse_b(nv, nv, nv, -1.0, minv.as_slice(), dtau_dq.as_slice(), 0.0, ddq_dq.as_mut_slice(), |j| pattern.column(j));
    gemm_sparse_b(nv, nv, nv, -1.0, minv.as_slice(), dtau_dv.as_slice(), 0.0, ddq_dv.as_mut_slice(), |j| pattern.column(j));
    Ok(())
}

/// Kinematic derivatives at `(q, v, a)` (world frame): `data.dvdq`, `data.dadq`, `data.dadv`,
/// with `data.j`, `data.dj`, `data.ov`, `data.oa` as by-products.
pub fn compute_forward_kinematics_derivatives(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    world::forward::<true, true>(model, data, q, v, Some(a), None, false);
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
    let v_last_l = o_last.act_inv_motion(&v_last_w);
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
pub(crate) fn joint_to_frame_derivatives(
    model: &Model,
    data: &Data,
    joint: JointIndex,
    placement: &SE3,
    rf: ReferenceFrame,
    out: &mut FrameAccelerationDerivatives,
) {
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
pub fn frame_acceleration_derivatives(model: &Model, data: &Data, frame: FrameIndex, rf: ReferenceFrame, out: &mut FrameAccelerationDerivatives) -> Result<()> {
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
