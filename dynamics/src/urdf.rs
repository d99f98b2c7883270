//! URDF to [`Model`], reproducing Pinocchio's parser: depth-first traversal from the root link
//! with children ordered by joint name (urdfdom keeps joints in a sorted map), fixed joints
//! merged into their parent body while keeping their frames, and the same frame order.

use crate::error::{DynamicsError, Result};
use crate::joint::{Axis, JointType};
use crate::model::{Frame, FrameType, JointLimits, Model};
use crate::spatial::{quat_to_matrix, Inertia, Mat3, Vec3, SE3};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

/// Rotation of URDF `rpy` angles, computed through urdfdom's quaternion.
fn rpy_rotation(rpy: &[f64; 3]) -> Mat3 {
    let (phi, the, psi) = (rpy[0] / 2.0, rpy[1] / 2.0, rpy[2] / 2.0);
    let (sp, cp) = phi.sin_cos();
    let (st, ct) = the.sin_cos();
    let (ss, cs) = psi.sin_cos();
    let mut x = sp * ct * cs - cp * st * ss;
    let mut y = cp * st * cs + sp * ct * ss;
    let mut z = cp * ct * ss - sp * st * cs;
    let mut w = cp * ct * cs + sp * st * ss;
    let n = (x * x + y * y + z * z + w * w).sqrt();
    x /= n;
    y /= n;
    z /= n;
    w /= n;
    quat_to_matrix(x, y, z, w)
}

fn pose(p: &urdf_rs::Pose) -> SE3 {
    SE3::new(rpy_rotation(&p.rpy.0), Vec3::new(p.xyz.0[0], p.xyz.0[1], p.xyz.0[2]))
}

fn finite(what: &str, xs: &[f64]) -> Result<()> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DynamicsError::Urdf(format!("{what} has a non-finite value")))
    }
}

fn link_inertia(link: &urdf_rs::Link) -> Result<Inertia> {
    let i = &link.inertial;
    let v = [i.inertia.ixx, i.inertia.ixy, i.inertia.ixz, i.inertia.iyy, i.inertia.iyz, i.inertia.izz];
    finite(&format!("inertia of link '{}'", link.name), &v)?;
    finite(&format!("inertial origin of link '{}'", link.name), &i.origin.xyz.0)?;
    finite(&format!("inertial origin of link '{}'", link.name), &i.origin.rpy.0)?;
    if !i.mass.value.is_finite() || i.mass.value < 0.0 {
        return Err(DynamicsError::Urdf(format!("link '{}' has an invalid mass {}", link.name, i.mass.value)));
    }
    let m = Mat3::new(v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5]);
    let r = rpy_rotation(&i.origin.rpy.0);
    Ok(Inertia::new(i.mass.value, Vec3::new(i.origin.xyz.0[0], i.origin.xyz.0[1], i.origin.xyz.0[2]), r * m * r.transpose()))
}

/// What the dynamics read of a URDF: for each `<link>` its `<inertial>`, for each `<joint>` its
/// kinematic elements. Everything else (visual, collision, material, texture, Gazebo, sensor and
/// transmission extensions, unknown tags) is dropped before urdf-rs parses the text, so that an
/// element urdf-rs would reject there (a `<texture/>` without a file, as in iCub's URDF) never
/// stops a model from loading, while a kinematic or inertial error still does, as in Pinocchio.
fn kinematic_urdf(doc: &roxmltree::Document<'_>) -> String {
    const LINK: &[&str] = &["inertial"];
    const JOINT: &[&str] = &["origin", "parent", "child", "axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"];
    let robot = doc.root_element();
    let mut out = String::with_capacity(doc.input_text().len() / 2);
    out.push_str("<robot");
    write_attributes(&robot, &mut out);
    out.push('>');
    for n in robot.children().filter(|n| n.is_element() && n.tag_name().namespace().is_none()) {
        let keep: &[&str] = match n.tag_name().name() {
            "link" => LINK,
            "joint" => JOINT,
            _ => continue,
        };
        out.push('<');
        out.push_str(n.tag_name().name());
        write_attributes(&n, &mut out);
        out.push('>');
        for c in n.children().filter(|c| c.is_element() && c.tag_name().namespace().is_none() && keep.contains(&c.tag_name().name())) {
            write_element(&c, &mut out);
        }
        out.push_str("</");
        out.push_str(n.tag_name().name());
        out.push('>');
    }
    out.push_str("</robot>");
    out
}

fn write_attributes(n: &roxmltree::Node<'_, '_>, out: &mut String) {
    // Namespaced attributes (xacro leftovers) mean nothing to the dynamics.
    for a in n.attributes().filter(|a| a.namespace().is_none()) {
        out.push(' ');
        out.push_str(a.name());
        out.push_str("=\"");
        for ch in a.value().chars() {
            match ch {
                '&' => out.push_str("&amp;"),
                '<' => out.push_str("&lt;"),
                '"' => out.push_str("&quot;"),
                c => out.push(c),
            }
        }
        out.push('"');
    }
}

/// An element with its attributes and child elements (the kinematic elements carry no text).
fn write_element(n: &roxmltree::Node<'_, '_>, out: &mut String) {
    out.push('<');
    out.push_str(n.tag_name().name());
    write_attributes(n, out);
    out.push('>');
    for c in n.children().filter(|c| c.is_element() && c.tag_name().namespace().is_none()) {
        write_element(&c, out);
    }
    out.push_str("</");
    out.push_str(n.tag_name().name());
    out.push('>');
}

/// Parses the XML, checks the root and returns the kinematic URDF and the joints that carry a
/// `<limit>` element (urdf-rs fills absent limits with zeros).
fn prepare_urdf(xml: &str) -> Result<(String, HashSet<String>)> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| DynamicsError::Urdf(e.to_string()))?;
    if !doc.root_element().has_tag_name("robot") {
        return Err(DynamicsError::Urdf(format!("the root element is <{}>, not <robot>", doc.root_element().tag_name().name())));
    }
    Ok((kinematic_urdf(&doc), joints_with_limit_element(&doc)))
}

fn joints_with_limit_element(doc: &roxmltree::Document<'_>) -> HashSet<String> {
    let mut out = HashSet::new();
    for j in doc.root_element().children().filter(|n| n.has_tag_name("joint")) {
        if j.children().any(|c| c.has_tag_name("limit")) {
            if let Some(name) = j.attribute("name") {
                out.insert(name.to_string());
            }
        }
    }
    out
}

/// Builds a model from URDF text. With `free_flyer`, the root link is attached to the world by a
/// free-flyer joint named `root_joint`; otherwise the root link is fixed to the world.
pub fn model_from_urdf_str(xml: &str, free_flyer: bool) -> Result<Model> {
    // roxmltree first: it rejects malformed XML with a precise message before urdf-rs sees it.
    let (kinematic, with_limit) = prepare_urdf(xml)?;
    let robot = std::panic::catch_unwind(|| urdf_rs::read_from_string(&kinematic))
        .map_err(|_| DynamicsError::Urdf("the URDF parser failed on this input".into()))?
        .map_err(|e| DynamicsError::Urdf(e.to_string()))?;

    let mut links: HashMap<&str, &urdf_rs::Link> = HashMap::new();
    for l in &robot.links {
        if links.insert(l.name.as_str(), l).is_some() {
            return Err(DynamicsError::Urdf(format!("link '{}' is defined twice", l.name)));
        }
    }
    if links.is_empty() {
        return Err(DynamicsError::Urdf("the robot has no link".into()));
    }
    let mut joint_names = HashSet::new();
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    // Children per parent link, ordered by joint name as urdfdom does.
    let mut children: BTreeMap<&str, Vec<&urdf_rs::Joint>> = BTreeMap::new();
    let mut sorted: Vec<&urdf_rs::Joint> = robot.joints.iter().collect();
    sorted.sort_by(|a, b| a.name.as_bytes().cmp(b.name.as_bytes()));
    for j in sorted {
        if !joint_names.insert(j.name.as_str()) {
            return Err(DynamicsError::Urdf(format!("joint '{}' is defined twice", j.name)));
        }
        if !links.contains_key(j.parent.link.as_str()) {
            return Err(DynamicsError::Urdf(format!("joint '{}': parent link '{}' not found", j.name, j.parent.link)));
        }
        if !links.contains_key(j.child.link.as_str()) {
            return Err(DynamicsError::Urdf(format!("joint '{}': child link '{}' not found", j.name, j.child.link)));
        }
        if parent_joint.insert(j.child.link.as_str(), j).is_some() {
            return Err(DynamicsError::Urdf(format!("link '{}' has two parent joints", j.child.link)));
        }
        children.entry(j.parent.link.as_str()).or_default().push(j);
    }
    let roots: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).filter(|n| !parent_joint.contains_key(n)).collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => return Err(DynamicsError::Urdf("no root link (the kinematic graph has a cycle)".into())),
        _ => return Err(DynamicsError::Urdf(format!("several root links: {}", roots.join(", ")))),
    };

    let mut model = Model::new(&robot.name);
    let root_link = links[root];
    let root_y = link_inertia(root_link)?;
    if free_flyer {
        let max = f64::MAX;
        let limits = JointLimits {
            effort: vec![max; 6],
            velocity: vec![max; 6],
            lower: vec![-max; 7],
            upper: vec![max; 7],
            friction: vec![0.0; 6],
            damping: vec![0.0; 6],
        };
        let id = model.add_joint(0, JointType::FreeFlyer, SE3::identity(), "root_joint", &limits)?;
        let fid = model.add_joint_frame(id, Some(0))?;
        append_body(&mut model, fid, &root_y, root)?;
    } else {
        model.add_frame(
            Frame { name: root.to_string(), parent_joint: 0, parent_frame: 0, placement: SE3::identity(), frame_type: FrameType::Body, inertia: root_y },
            true,
        )?;
    }

    // Pre-order depth-first traversal with an explicit stack (deep trees must not overflow).
    let mut stack: Vec<&urdf_rs::Joint> = children.get(root).map(|c| c.iter().rev().copied().collect()).unwrap_or_default();
    let mut visited = 1usize;
    while let Some(j) = stack.pop() {
        visited += 1;
        add_urdf_joint(&mut model, j, links[j.child.link.as_str()], with_limit.contains(&j.name))?;
        if let Some(c) = children.get(j.child.link.as_str()) {
            stack.extend(c.iter().rev().copied());
        }
    }
    if visited != links.len() {
        return Err(DynamicsError::Urdf("some links are not connected to the root (cycle in the kinematic graph)".into()));
    }
    Ok(model)
}

fn append_body(model: &mut Model, fid: usize, y: &Inertia, body: &str) -> Result<()> {
    let frame = model.frames[fid].clone();
    if !y.is_zero() {
        model.append_body_to_joint(frame.parent_joint, y, &frame.placement);
    }
    model.add_body_frame(body, frame.parent_joint, frame.placement, fid)?;
    Ok(())
}

fn add_urdf_joint(model: &mut Model, j: &urdf_rs::Joint, child: &urdf_rs::Link, has_limit: bool) -> Result<()> {
    finite(&format!("origin of joint '{}'", j.name), &j.origin.xyz.0)?;
    finite(&format!("origin of joint '{}'", j.name), &j.origin.rpy.0)?;
    let parent_fid = model
        .find_frame(&j.parent.link, Some(FrameType::Body))
        .ok_or_else(|| DynamicsError::Urdf(format!("joint '{}': parent body '{}' not in the model", j.name, j.parent.link)))?;
    let parent_frame = model.frames[parent_fid].clone();
    let placement = pose(&j.origin);
    let y = link_inertia(child)?;
    let axis_vec = Vec3::new(j.axis.xyz.0[0], j.axis.xyz.0[1], j.axis.xyz.0[2]);
    let axis = || -> Result<Axis> {
        if !axis_vec.iter().all(|x| x.is_finite()) || axis_vec.norm() < 1e-12 {
            return Err(DynamicsError::Urdf(format!("joint '{}' has an invalid axis", j.name)));
        }
        Ok(Axis::from_vector(&axis_vec))
    };
    let (friction, damping) = match &j.dynamics {
        Some(d) => (d.friction, d.damping),
        None => (0.0, 0.0),
    };
    let lim = &j.limit;
    let one_dof_limits = |kind: &str| -> Result<JointLimits> {
        if !has_limit {
            return Err(DynamicsError::Urdf(format!("{kind} joint '{}' has no <limit>", j.name)));
        }
        if lim.lower.is_nan() || lim.upper.is_nan() || lim.effort.is_nan() || lim.velocity.is_nan() {
            return Err(DynamicsError::Urdf(format!("joint '{}' has a NaN limit", j.name)));
        }
        Ok(JointLimits {
            effort: vec![lim.effort],
            velocity: vec![lim.velocity],
            lower: vec![lim.lower],
            upper: vec![lim.upper],
            friction: vec![friction],
            damping: vec![damping],
        })
    };
    let kind_and_limits = match j.joint_type {
        urdf_rs::JointType::Revolute => Some((JointType::Revolute(axis()?), one_dof_limits("revolute")?)),
        urdf_rs::JointType::Prismatic => Some((JointType::Prismatic(axis()?), one_dof_limits("prismatic")?)),
        urdf_rs::JointType::Continuous => {
            let (effort, velocity) = if has_limit { (lim.effort, lim.velocity) } else { (f64::INFINITY, f64::INFINITY) };
            if effort.is_nan() || velocity.is_nan() {
                return Err(DynamicsError::Urdf(format!("joint '{}' has a NaN limit", j.name)));
            }
            Some((
                JointType::RevoluteUnbounded(axis()?),
                JointLimits {
                    effort: vec![effort],
                    velocity: vec![velocity],
                    lower: vec![-1.01; 2],
                    upper: vec![1.01; 2],
                    friction: vec![friction],
                    damping: vec![damping],
                },
            ))
        }
        urdf_rs::JointType::Floating => Some((JointType::FreeFlyer, JointLimits::unbounded(&JointType::FreeFlyer))),
        urdf_rs::JointType::Fixed => None,
        urdf_rs::JointType::Planar | urdf_rs::JointType::Spherical => {
            return Err(DynamicsError::Urdf(format!("joint '{}': planar and spherical joints are not supported", j.name)));
        }
    };
    match kind_and_limits {
        Some((kind, limits)) => {
            let id = model.add_joint(parent_frame.parent_joint, kind, parent_frame.placement.mul(&placement), &j.name, &limits)?;
            let fid = model.add_joint_frame(id, Some(parent_fid))?;
            append_body(model, fid, &y, &child.name)
        }
        None => {
            let p = parent_frame.placement.mul(&placement);
            let fid = model.add_frame(
                Frame {
                    name: j.name.clone(),
                    parent_joint: parent_frame.parent_joint,
                    parent_frame: parent_fid,
                    placement: p,
                    frame_type: FrameType::FixedJoint,
                    inertia: y,
                },
                true,
            )?;
            model.add_body_frame(&child.name, parent_frame.parent_joint, p, fid)?;
            Ok(())
        }
    }
}

/// Builds a model from a URDF file.
pub fn model_from_urdf_file(path: &Path, free_flyer: bool) -> Result<Model> {
    let text = std::fs::read_to_string(path).map_err(|e| DynamicsError::Io { path: path.display().to_string(), reason: e.to_string() })?;
    model_from_urdf_str(&text, free_flyer)
}
