//! Reduced models: joints locked at a reference configuration become fixed frames and their
//! bodies merge into the parent joint. Same algorithm and frame order as Pinocchio's
//! `buildReducedModel`, so frame indices agree.

use crate::error::{DynamicsError, Result};
use crate::model::{check_vector, Frame, FrameType, JointIndex, JointLimits, Model};
use crate::spatial::SE3;
use nalgebra::DVector;

fn copy_frame(input: &Model, reduced: &mut Model, f: &Frame, locked: &[JointIndex]) -> Result<()> {
    let support_name = &input.names[f.parent_joint];
    let parent_frame_name = &input.frames[f.parent_frame].name;
    let mut rf = f.clone();
    if locked.binary_search(&f.parent_joint).is_ok() {
        if f.frame_type == FrameType::Joint && reduced.exist_frame(&f.name) && support_name == &f.name {
            // The joint itself has already become a fixed frame.
            return Ok(());
        }
        let jf = reduced.frame_id(support_name)?;
        let joint_frame = reduced.frames[jf].clone();
        rf.placement = joint_frame.placement.mul(&f.placement);
        rf.parent_joint = joint_frame.parent_joint;
    } else {
        rf.parent_joint = reduced.joint_id(support_name)?;
    }
    rf.parent_frame = reduced.find_frame(parent_frame_name, None).unwrap_or(reduced.nframes());
    reduced.add_frame(rf, false)?;
    Ok(())
}

/// Locks the joints `locked` at `q_ref` (a configuration of `input`) and returns the reduced
/// model. Reference configurations are carried over.
pub fn build_reduced_model(input: &Model, locked: &[JointIndex], q_ref: &[f64]) -> Result<Model> {
    check_vector("reference configuration", q_ref, input.nq)?;
    let mut locked: Vec<JointIndex> = locked.to_vec();
    locked.sort_unstable();
    for w in locked.windows(2) {
        if w[0] == w[1] {
            return Err(DynamicsError::InvalidArgument(format!("joint '{}' is locked twice", input.names[w[0]])));
        }
    }
    if let Some(&bad) = locked.iter().find(|&&j| j == 0 || j >= input.njoints()) {
        return Err(DynamicsError::InvalidArgument(format!("cannot lock joint index {bad}")));
    }

    let mut reduced = Model::new(&input.name);
    reduced.gravity = input.gravity;
    reduced.inertias[0] = input.inertias[0];
    let mut frame_it = 0usize;
    let mut current = 0usize;
    for jid in 1..input.njoints() {
        let to_lock = locked.get(current).copied().unwrap_or(0);
        let joint_name = input.names[jid].clone();
        let parent_name = &input.names[input.parents[jid]];
        let (red_parent, parent_placement, red_prev) = if reduced.exist_joint(parent_name) {
            (reduced.joint_id(parent_name)?, SE3::identity(), 0)
        } else {
            let f = reduced.frame_id(parent_name)?;
            (reduced.frames[f].parent_joint, reduced.frames[f].placement, f)
        };
        let joint = &input.joints[jid];
        if jid == to_lock {
            while input.frames[frame_it].name != joint_name {
                frame_it += 1;
                let f = input.frames.get(frame_it).ok_or_else(|| DynamicsError::InvalidModel(format!("no frame for joint '{joint_name}'")))?;
                if f.name == joint_name {
                    break;
                }
                copy_frame(input, &mut reduced, f, &locked)?;
            }
            let jm = joint.kind.placement(&q_ref[joint.idx_q..joint.idx_q + joint.nq()]);
            let li_mi = parent_placement.mul(&input.joint_placements[jid]).mul(&jm);
            let fid = reduced.add_frame(
                Frame {
                    name: joint_name,
                    parent_joint: red_parent,
                    parent_frame: red_prev,
                    placement: li_mi,
                    frame_type: FrameType::FixedJoint,
                    inertia: input.inertias[jid],
                },
                true,
            )?;
            reduced.frames[fid].parent_frame = fid;
            current += 1;
        } else {
            let (iq, iv, nq, nv) = (joint.idx_q, joint.idx_v, joint.nq(), joint.nv());
            let sl = |v: &DVector<f64>, i: usize, n: usize| v.as_slice()[i..i + n].to_vec();
            let limits = JointLimits {
                effort: sl(&input.effort_limit, iv, nv),
                velocity: sl(&input.velocity_limit, iv, nv),
                lower: sl(&input.lower_position_limit, iq, nq),
                upper: sl(&input.upper_position_limit, iq, nq),
                friction: sl(&input.friction, iv, nv),
                damping: sl(&input.damping, iv, nv),
            };
            let placement = parent_placement.mul(&input.joint_placements[jid]);
            let new_id = reduced.add_joint(red_parent, joint.kind, placement, &joint_name, &limits)?;
            reduced.append_body_to_joint(new_id, &input.inertias[jid], &SE3::identity());
            let niv = reduced.joints[new_id].idx_v;
            for k in 0..nv {
                reduced.rotor_inertia[niv + k] = input.rotor_inertia[iv + k];
                reduced.rotor_gear_ratio[niv + k] = input.rotor_gear_ratio[iv + k];
                reduced.armature[niv + k] = input.armature[iv + k];
            }
        }
    }
    for (name, qin) in &input.reference_configurations {
        let mut qr = DVector::zeros(reduced.nq);
        for rj in 1..reduced.njoints() {
            let ij = input.joint_id(&reduced.names[rj])?;
            let (a, b) = (&input.joints[ij], &reduced.joints[rj]);
            for k in 0..a.nq() {
                qr[b.idx_q + k] = qin[a.idx_q + k];
            }
        }
        reduced.reference_configurations.insert(name.clone(), qr);
    }
    for f in input.frames[frame_it..].iter() {
        copy_frame(input, &mut reduced, f, &locked)?;
    }
    Ok(reduced)
}

/// Convenience: locks joints given by name at the named reference configuration.
pub fn lock_joints_by_name(input: &Model, names: &[&str], reference: &str) -> Result<Model> {
    let q = input.reference_configuration(reference)?.clone();
    let ids = names.iter().map(|n| input.joint_id(n)).collect::<Result<Vec<_>>>()?;
    build_reduced_model(input, &ids, q.as_slice())
}
