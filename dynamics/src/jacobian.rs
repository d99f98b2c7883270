//! Joint and frame Jacobians.

use crate::data::{col_motion, set_col_motion, Data};
use crate::error::{DynamicsError, Result};
use crate::kinematics::{check_data, check_frame, fk_placements, ReferenceFrame};
use crate::model::{check_vector, FrameIndex, JointIndex, Model};
use crate::spatial::{Motion, SE3};
use nalgebra::DMatrix;

/// Writes the world-frame motion subspace columns of joint `i` into `data.j`.
#[inline]
pub(crate) fn fill_joint_columns(model: &Model, data: &mut Data, i: JointIndex) {
    let j = &model.joints[i];
    let m = data.o_mi[i];
    match j.kind {
        crate::joint::JointType::FreeFlyer => {
            // S = I: the columns are the action matrix of oMi.
            for k in 0..6 {
                let mut e = [0.0; 6];
                e[k] = 1.0;
                set_col_motion(&mut data.j, j.idx_v + k, &m.act_motion(&Motion::from_slice(&e)));
            }
        }
        _ => {
            let s = j.kind.axis_motion();
            set_col_motion(&mut data.j, j.idx_v, &m.act_motion(&s));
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
pub(crate) fn jacobian_from_world(
    model: &Model,
    data: &Data,
    joint: JointIndex,
    placement: &SE3,
    rf: ReferenceFrame,
    out: &mut DMatrix<f64>,
) {
    out.fill(0.0);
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
            ReferenceFrame::LocalWorldAligned => {
                Motion::new(jw.linear - o_mf.translation.cross(&jw.angular), jw.angular)
            }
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

/// Kinematics plus the Jacobian of one frame (only the supporting chain is computed).
pub fn compute_frame_jacobian(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    frame: FrameIndex,
    rf: ReferenceFrame,
    out: &mut DMatrix<f64>,
) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_frame(model, frame)?;
    check_jacobian_shape(model, out)?;
    fk_placements(model, data, q);
    let f = &model.frames[frame];
    let mut i = f.parent_joint;
    while i > 0 {
        fill_joint_columns(model, data, i);
        i = model.parents[i];
    }
    jacobian_from_world(model, data, f.parent_joint, &f.placement, rf, out);
    Ok(())
}

fn check_jacobian_shape(model: &Model, out: &DMatrix<f64>) -> Result<()> {
    if out.nrows() != 6 || out.ncols() != model.nv {
        return Err(DynamicsError::DimensionMismatch { what: "jacobian (6 x nv)", expected: 6 * model.nv, got: out.len() });
    }
    Ok(())
}
