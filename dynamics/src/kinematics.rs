//! Forward kinematics, frame placements, frame velocities and accelerations.

use crate::data::Data;
use crate::error::{DynamicsError, Result};
use crate::model::{check_vector, FrameIndex, JointIndex, Model};
use crate::spatial::{Motion, SE3};

/// The frame in which a velocity, acceleration or Jacobian is expressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// The moving frame itself.
    Local,
    /// The world frame (quantities at the world origin).
    World,
    /// At the frame origin, with the world's orientation.
    LocalWorldAligned,
}

impl std::str::FromStr for ReferenceFrame {
    type Err = DynamicsError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "local" => Ok(ReferenceFrame::Local),
            "world" => Ok(ReferenceFrame::World),
            "local_world_aligned" | "lwa" => Ok(ReferenceFrame::LocalWorldAligned),
            _ => Err(DynamicsError::InvalidArgument(format!("unknown reference frame '{s}' (expected local, world or local_world_aligned)"))),
        }
    }
}

/// Checks that `data` was built for `model`.
pub(crate) fn check_data(model: &Model, data: &Data) -> Result<()> {
    if data.fits(model) {
        Ok(())
    } else {
        Err(DynamicsError::InvalidArgument("data was created for another model".into()))
    }
}

/// Checks a frame index.
pub(crate) fn check_frame(model: &Model, frame: FrameIndex) -> Result<()> {
    if frame < model.nframes() {
        Ok(())
    } else {
        Err(DynamicsError::FrameIndex { index: frame, nframes: model.nframes() })
    }
}

/// Placement of joint `i` relative to its parent, `joint_placements[i] * M_J(q)`.
#[inline(always)]
pub(crate) fn joint_li(model: &Model, i: JointIndex, q: &[f64]) -> SE3 {
    let j = &model.joints[i];
    j.kind.transform(&model.joint_placements[i], &q[j.idx_q..])
}

/// `S qd` of joint `i` (local frame).
#[inline(always)]
pub(crate) fn joint_motion(model: &Model, i: JointIndex, v: &[f64]) -> Motion {
    let j = &model.joints[i];
    j.kind.velocity(&v[j.idx_v..])
}

/// Joint placements only (no checks).
pub(crate) fn fk_placements(model: &Model, data: &mut Data, q: &[f64]) {
    for i in 1..model.njoints() {
        let li = joint_li(model, i, q);
        let p = model.parents[i];
        data.o_mi[i] = if p > 0 { data.o_mi[p].mul(&li) } else { li };
        data.li_mi[i] = li;
    }
}

/// Joint placements and local velocities (no checks).
pub(crate) fn fk_velocities(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) {
    for i in 1..model.njoints() {
        let li = joint_li(model, i, q);
        let p = model.parents[i];
        let vj = joint_motion(model, i, v);
        if p > 0 {
            data.o_mi[i] = data.o_mi[p].mul(&li);
            data.v[i] = li.act_inv_motion(&data.v[p]) + vj;
        } else {
            data.o_mi[i] = li;
            data.v[i] = vj;
        }
        data.li_mi[i] = li;
    }
}

/// Joint placements, velocities and accelerations (no checks).
pub(crate) fn fk_accelerations(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) {
    for i in 1..model.njoints() {
        let li = joint_li(model, i, q);
        let p = model.parents[i];
        let vj = joint_motion(model, i, v);
        let aj = joint_motion(model, i, a);
        if p > 0 {
            data.o_mi[i] = data.o_mi[p].mul(&li);
            let vi = li.act_inv_motion(&data.v[p]) + vj;
            data.a[i] = li.act_inv_motion(&data.a[p]) + aj + vi.cross(&vj);
            data.v[i] = vi;
        } else {
            data.o_mi[i] = li;
            data.v[i] = vj;
            data.a[i] = aj + vj.cross(&vj);
        }
        data.li_mi[i] = li;
    }
}

/// `o * f` for a frame placement `f` on a joint placed at `o`. Joint and body frames are
/// usually attached by a pure translation (or not at all): then the rotation is copied
/// (bit-identical to the full product).
#[inline(always)]
pub(crate) fn place_frame(o: &SE3, f: &SE3) -> SE3 {
    let r = f.rotation.as_slice();
    let identity =
        (r[0] == 1.0) & (r[4] == 1.0) & (r[8] == 1.0) & (r[1] == 0.0) & (r[2] == 0.0) & (r[3] == 0.0) & (r[5] == 0.0) & (r[6] == 0.0) & (r[7] == 0.0);
    if identity {
        SE3 { rotation: o.rotation, translation: o.act_point(&f.translation) }
    } else {
        o.mul(f)
    }
}

/// Forward kinematics of the joint placements (`data.li_mi`, `data.o_mi`).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    fk_placements(model, data, q);
    Ok(())
}

/// Forward kinematics with joint velocities (`data.v`, local frames).
pub fn forward_kinematics_v(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    fk_velocities(model, data, q, v);
    Ok(())
}

/// Forward kinematics with joint velocities and accelerations (`data.v`, `data.a`).
pub fn forward_kinematics_va(model: &Model, data: &mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("a", a, model.nv)?;
    fk_accelerations(model, data, q, v, a);
    Ok(())
}

/// Updates every frame placement `data.o_mf` from the joint placements.
pub fn update_frame_placements(model: &Model, data: &mut Data) {
    for (out, f) in data.o_mf.iter_mut().zip(model.frames.iter()) {
        *out = if f.parent_joint > 0 { place_frame(&data.o_mi[f.parent_joint], &f.placement) } else { f.placement };
    }
}

/// Forward kinematics followed by every frame placement.
pub fn frames_forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) -> Result<()> {
    forward_kinematics(model, data, q)?;
    update_frame_placements(model, data);
    Ok(())
}

/// Updates and returns the placement of one frame.
pub fn update_frame_placement(model: &Model, data: &mut Data, frame: FrameIndex) -> Result<SE3> {
    check_frame(model, frame)?;
    let f = &model.frames[frame];
    let m = if f.parent_joint > 0 { place_frame(&data.o_mi[f.parent_joint], &f.placement) } else { f.placement };
    data.o_mf[frame] = m;
    Ok(m)
}

fn express(model: &Model, data: &Data, joint: JointIndex, placement: &SE3, local: &Motion, rf: ReferenceFrame) -> Motion {
    let _ = model;
    match rf {
        ReferenceFrame::Local => placement.act_inv_motion(local),
        ReferenceFrame::World => {
            if joint > 0 {
                data.o_mi[joint].act_motion(local)
            } else {
                *local
            }
        }
        ReferenceFrame::LocalWorldAligned => {
            let vf = placement.act_inv_motion(local);
            let r = if joint > 0 { data.o_mi[joint].rotation * placement.rotation } else { placement.rotation };
            Motion::new(r * vf.linear, r * vf.angular)
        }
    }
}

/// Spatial velocity of a frame, after forward kinematics with velocities.
pub fn frame_velocity(model: &Model, data: &Data, frame: FrameIndex, rf: ReferenceFrame) -> Result<Motion> {
    check_frame(model, frame)?;
    let f = &model.frames[frame];
    let v = if f.parent_joint > 0 { data.v[f.parent_joint] } else { Motion::zero() };
    Ok(express(model, data, f.parent_joint, &f.placement, &v, rf))
}

/// Spatial acceleration of a frame, after forward kinematics with accelerations.
pub fn frame_acceleration(model: &Model, data: &Data, frame: FrameIndex, rf: ReferenceFrame) -> Result<Motion> {
    check_frame(model, frame)?;
    let f = &model.frames[frame];
    let a = if f.parent_joint > 0 { data.a[f.parent_joint] } else { Motion::zero() };
    Ok(express(model, data, f.parent_joint, &f.placement, &a, rf))
}

/// Classical acceleration of a frame (linear part `a + w x v`), as Pinocchio's
/// `getFrameClassicalAcceleration`.
pub fn frame_classical_acceleration(model: &Model, data: &Data, frame: FrameIndex, rf: ReferenceFrame) -> Result<Motion> {
    let v = frame_velocity(model, data, frame, rf)?;
    let mut a = frame_acceleration(model, data, frame, rf)?;
    a.linear += v.angular.cross(&v.linear);
    Ok(a)
}
