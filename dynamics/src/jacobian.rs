//! Joint and frame Jacobians.

use crate::data::{col_motion, set_col_motion, Data};
use crate::error::{DynamicsError, Result};
use crate::joint::JointType;
use crate::kinematics::joint_li;
use crate::kinematics::{check_data, check_frame, fk_placements, ReferenceFrame};
use crate::model::{check_vector, FrameIndex, JointIndex, Model};
use crate::spatial::{cross, m3col, m3tv, Motion, Vec3, SE3};
use nalgebra::DMatrix;

/// Writes the world-frame motion subspace columns of joint `i` into `data.j`.
#[inline]
pub(crate) fn fill_joint_columns(model: &Model, data: &mut Data, i: JointIndex) {
    let j = &model.joints[i];
    let m = &data.o_mi[i];
    match j.kind {
        JointType::FreeFlyer => {
            // S = I: the columns are the action matrix of oMi.
            for k in 0..3 {
                let c = m3col(&m.rotation, k);
                set_col_motion(&mut data.j, j.idx_v + k, &Motion::new(c, Vec3::zeros()));
                set_col_motion(&mut data.j, j.idx_v + 3 + k, &Motion::new(cross(&m.translation, &c), c));
            }
        }
        _ => {
            let s = j.kind.world_axis(m);
            set_col_motion(&mut data.j, j.idx_v, &s);
        }
    }
}

/// Forward kinematics and every joint's Jacobian columns in the world frame (`data.j`).
pub fn compute_joint_jacobians(model: &Model, data: &mut Data, q: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    fk_placements(model, data, q);
    for i in 1..model.njoints() {
        fill_joint_columns(model, data, i);
    }
    Ok(())
}

/// Expresses the supporting columns of `data.j` for a point attached to `joint` at `placement`
/// in the requested frame; other columns are zero.
pub(crate) fn jacobian_from_world(model: &Model, data: &Data, joint: JointIndex, placement: &SE3, rf: ReferenceFrame, out: &mut DMatrix<f64>) {
    out.as_mut_slice().fill(0.0);
    if joint == 0 {
        return;
    }
    let o_mf = data.o_mi[joint].mul(placement);
    let last = model.joints[joint].idx_v + model.joints[joint].nv() - 1;
    let mut col = Some(last);
    while let Some(c) = col {
        let jw = col_motion(&data.j, c);
        let m = match rf {
            ReferenceFrame::World => jw,
            ReferenceFrame::Local => o_mf.act_inv_motion(&jw),
            ReferenceFrame::LocalWorldAligned => Motion::new(jw.linear - o_mf.translation.cross(&jw.angular), jw.angular),
        };
        set_col_motion(out, c, &m);
        col = model.parents_from_row[c];
    }
}

/// Jacobian of a frame, from `data.j` and `data.o_mi` (call [`compute_joint_jacobians`] first).
/// `out` must be 6 x nv.
pub fn frame_jacobian(model: &Model, data: &Data, frame: FrameIndex, rf: ReferenceFrame, out: &mut DMatrix<f64>) -> Result<()> {
    check_data(model, data)?;
    check_frame(model, frame)?;
    check_jacobian_shape(model, out)?;
    let f = &model.frames[frame];
    jacobian_from_world(model, data, f.parent_joint, &f.placement, rf, out);
    Ok(())
}

/// Jacobian of a joint frame, from `data.j` (call [`compute_joint_jacobians`] first).
pub fn joint_jacobian(model: &Model, data: &Data, joint: JointIndex, rf: ReferenceFrame, out: &mut DMatrix<f64>) -> Result<()> {
    check_data(model, data)?;
    if joint >= model.njoints() {
        return Err(DynamicsError::InvalidArgument(format!("joint index {joint} out of range")));
    }
    check_jacobian_shape(model, out)?;
    jacobian_from_world(model, data, joint, &SE3::identity(), rf, out);
    Ok(())
}

/// Kinematics plus the Jacobian of one frame. Only the joints supporting the frame are
/// visited (as Pinocchio's `computeFrameJacobian`): `data.o_mi` and `data.li_mi` are updated
/// along that chain only, and `data.j` is left untouched.
pub fn compute_frame_jacobian(model: &Model, data: &mut Data, q: &[f64], frame: FrameIndex, rf: ReferenceFrame, out: &mut DMatrix<f64>) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_frame(model, frame)?;
    check_jacobian_shape(model, out)?;
    let f = &model.frames[frame];
    let jid = f.parent_joint;
    out.as_mut_slice().fill(0.0);
    if jid == 0 {
        return Ok(());
    }
    let support = &model.supports[jid];
    for &i in &support[1..] {
        let li = joint_li(model, i, q);
        let p = model.parents[i];
        data.o_mi[i] = if p > 0 { data.o_mi[p].mul(&li) } else { li };
        data.li_mi[i] = li;
    }
    let o_mf = data.o_mi[jid].mul(&f.placement);
    match rf {
        ReferenceFrame::World => chain_columns::<0>(model, data, support, &o_mf, out),
        ReferenceFrame::LocalWorldAligned => chain_columns::<1>(model, data, support, &o_mf, out),
        ReferenceFrame::Local => chain_columns::<2>(model, data, support, &o_mf, out),
    }
    Ok(())
}

/// World motion `(p x ang + lin, ang)` of a joint at `p`, expressed in the frame `o_mf`
/// (`RF`: 0 world, 1 local-world-aligned, 2 local).
#[inline(always)]
fn express<const RF: u8>(lin: &Vec3, ang: &Vec3, p: &Vec3, o_mf: &SE3) -> Motion {
    match RF {
        0 => Motion::new(cross(p, ang) + lin, *ang),
        1 => Motion::new(cross(&(p - o_mf.translation), ang) + lin, *ang),
        _ => {
            let d = p - o_mf.translation;
            Motion::new(m3tv(&o_mf.rotation, &(cross(&d, ang) + lin)), m3tv(&o_mf.rotation, ang))
        }
    }
}

/// Jacobian columns of the joints in `support` (universe first) for a frame at `o_mf`.
#[inline(always)]
fn chain_columns<const RF: u8>(model: &Model, data: &Data, support: &[JointIndex], o_mf: &SE3, out: &mut DMatrix<f64>) {
    let (cols, _) = out.as_mut_slice().as_chunks_mut::<6>();
    let z = Vec3::zeros();
    for &i in &support[1..] {
        let j = &model.joints[i];
        let o = &data.o_mi[i];
        let iv = j.idx_v;
        match j.kind {
            JointType::FreeFlyer => {
                for k in 0..3 {
                    let c = m3col(&o.rotation, k);
                    express::<RF>(&c, &z, &z, o_mf).write(&mut cols[iv + k]);
                    express::<RF>(&z, &c, &o.translation, o_mf).write(&mut cols[iv + 3 + k]);
                }
            }
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => {
                let w = crate::joint::rotate_axis(&o.rotation, &a);
                express::<RF>(&z, &w, &o.translation, o_mf).write(&mut cols[iv]);
            }
            JointType::Prismatic(a) => {
                let l = crate::joint::rotate_axis(&o.rotation, &a);
                express::<RF>(&l, &z, &z, o_mf).write(&mut cols[iv]);
            }
        }
    }
}

fn check_jacobian_shape(model: &Model, out: &DMatrix<f64>) -> Result<()> {
    if out.nrows() != 6 || out.ncols() != model.nv {
        return Err(DynamicsError::DimensionMismatch { what: "jacobian (6 x nv)", expected: 6 * model.nv, got: out.len() });
    }
    Ok(())
}
