//! SRDF: reference configurations (`group_state`), rotor parameters and disabled collision
//! pairs, read as Pinocchio's SRDF loader does.

use crate::config::neutral;
use crate::error::{DynamicsError, Result};
use crate::joint::JointType;
use crate::model::Model;

fn parse(xml: &str) -> Result<roxmltree::Document<'_>> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| DynamicsError::Srdf(e.to_string()))?;
    if !doc.root_element().has_tag_name("robot") {
        return Err(DynamicsError::Srdf("the root element is not <robot>".into()));
    }
    Ok(doc)
}

fn attr<'a>(n: &roxmltree::Node<'a, '_>, name: &str) -> Result<&'a str> {
    n.attribute(name).ok_or_else(|| DynamicsError::Srdf(format!("<{}> at byte {} lacks the '{name}' attribute", n.tag_name().name(), n.range().start)))
}

fn parse_f64(s: &str, ctx: &str) -> Result<f64> {
    let x: f64 = s.trim().parse().map_err(|_| DynamicsError::Srdf(format!("{ctx}: '{s}' is not a number")))?;
    if !x.is_finite() {
        return Err(DynamicsError::Srdf(format!("{ctx}: '{s}' is not finite")));
    }
    Ok(x)
}

/// Loads every `<group_state>` as a reference configuration. Joints of the SRDF that the model
/// does not have are skipped (as Pinocchio does); a value of the wrong size is an error.
pub fn load_reference_configurations(model: &mut Model, xml: &str) -> Result<()> {
    let doc = parse(xml)?;
    for gs in doc.root_element().children().filter(|n| n.has_tag_name("group_state")) {
        let name = attr(&gs, "name")?.to_string();
        let mut q = neutral(model);
        for jt in gs.children().filter(|n| n.has_tag_name("joint")) {
            let jname = attr(&jt, "name")?;
            let Ok(jid) = model.joint_id(jname) else { continue };
            let ctx = format!("group_state '{name}', joint '{jname}'");
            let values = attr(&jt, "value")?.split_whitespace().map(|s| parse_f64(s, &ctx)).collect::<Result<Vec<f64>>>()?;
            let joint = &model.joints[jid];
            match joint.kind {
                JointType::RevoluteUnbounded(_) => {
                    if values.len() != 1 {
                        return Err(DynamicsError::Srdf(format!("{ctx}: expected 1 value, got {}", values.len())));
                    }
                    let (s, c) = values[0].sin_cos();
                    q[joint.idx_q] = c;
                    q[joint.idx_q + 1] = s;
                }
                _ => {
                    if values.len() != joint.nq() {
                        return Err(DynamicsError::Srdf(format!("{ctx}: expected {} values, got {}", joint.nq(), values.len())));
                    }
                    for (k, v) in values.iter().enumerate() {
                        q[joint.idx_q + k] = *v;
                    }
                }
            }
        }
        // The first definition wins, as with std::map::insert.
        model.reference_configurations.entry(name).or_insert(q);
    }
    Ok(())
}

/// Loads `<rotor_params>`: rotor inertia, gear ratio, and armature += inertia x ratio^2.
/// Returns false when the SRDF has no rotor parameters.
pub fn load_rotor_parameters(model: &mut Model, xml: &str) -> Result<bool> {
    let doc = parse(xml)?;
    let Some(rp) = doc.root_element().children().find(|n| n.has_tag_name("rotor_params")) else {
        return Ok(false);
    };
    for jt in rp.children().filter(|n| n.has_tag_name("joint")) {
        let jname = attr(&jt, "name")?;
        let ctx = format!("rotor_params, joint '{jname}'");
        let inertia = parse_f64(attr(&jt, "mass")?, &ctx)?;
        let ratio = parse_f64(attr(&jt, "gear_ratio")?, &ctx)?;
        let Ok(jid) = model.joint_id(jname) else { continue };
        let joint = &model.joints[jid];
        if joint.nv() != 1 {
            return Err(DynamicsError::Srdf(format!("{ctx}: rotor parameters need a 1-DoF joint")));
        }
        let iv = joint.idx_v;
        model.armature[iv] += inertia * ratio * ratio;
        model.rotor_inertia[iv] = inertia;
        model.rotor_gear_ratio[iv] = ratio;
    }
    Ok(true)
}

/// Pairs of links whose collisions the SRDF disables.
pub fn disabled_collision_pairs(xml: &str) -> Result<Vec<(String, String)>> {
    let doc = parse(xml)?;
    doc.root_element()
        .children()
        .filter(|n| n.has_tag_name("disable_collisions"))
        .map(|n| Ok((attr(&n, "link1")?.to_string(), attr(&n, "link2")?.to_string())))
        .collect()
}
