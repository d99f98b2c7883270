//! The immutable multibody [`Model`]: kinematic tree, joints, inertias, limits and frames, with
//! Pinocchio's ordering and bookkeeping so that indices agree with Pinocchio for the same URDF.

use crate::error::{DynamicsError, Result};
use crate::joint::JointType;
use crate::spatial::{Inertia, Motion, Vec3, SE3};
use nalgebra::DVector;
use std::collections::BTreeMap;

/// Index of a joint in [`Model::joints`] (0 is the universe).
pub type JointIndex = usize;
/// Index of a frame in [`Model::frames`].
pub type FrameIndex = usize;

/// Frame kinds, as Pinocchio's `FrameType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameType {
    /// Operational frame added by the user.
    OpFrame,
    /// The frame of a (moving) joint.
    Joint,
    /// A fixed joint (URDF `fixed`, or a joint locked by model reduction).
    FixedJoint,
    /// A body (URDF link).
    Body,
    /// A sensor.
    Sensor,
}

impl FrameType {
    /// Pinocchio's name of the type.
    pub fn name(&self) -> &'static str {
        match self {
            FrameType::OpFrame => "OP_FRAME",
            FrameType::Joint => "JOINT",
            FrameType::FixedJoint => "FIXED_JOINT",
            FrameType::Body => "BODY",
            FrameType::Sensor => "SENSOR",
        }
    }
}

/// A frame attached to a joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Name (URDF link or joint name).
    pub name: String,
    /// Joint the frame moves with.
    pub parent_joint: JointIndex,
    /// Previous frame in the tree.
    pub parent_frame: FrameIndex,
    /// Placement relative to the parent joint frame.
    pub placement: SE3,
    /// Kind of frame.
    pub frame_type: FrameType,
    /// Inertia carried by the frame (the body it stands for), in the frame.
    pub inertia: Inertia,
}

/// One joint of the model.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Kind and axis.
    pub kind: JointType,
    /// First index in the configuration vector.
    pub idx_q: usize,
    /// First index in the velocity vector.
    pub idx_v: usize,
}

impl Joint {
    /// Configuration dimension.
    #[inline]
    pub fn nq(&self) -> usize {
        self.kind.nq()
    }
    /// Tangent dimension.
    #[inline]
    pub fn nv(&self) -> usize {
        self.kind.nv()
    }
}

/// Per-joint limits given when a joint is added.
#[derive(Clone, Debug)]
pub struct JointLimits {
    /// Maximal effort, length nv.
    pub effort: Vec<f64>,
    /// Maximal velocity, length nv.
    pub velocity: Vec<f64>,
    /// Lower configuration bound, length nq.
    pub lower: Vec<f64>,
    /// Upper configuration bound, length nq.
    pub upper: Vec<f64>,
    /// Dry friction, length nv.
    pub friction: Vec<f64>,
    /// Viscous damping, length nv.
    pub damping: Vec<f64>,
}

impl JointLimits {
    /// Unbounded limits for a joint kind (Pinocchio's defaults for URDF joints without limits).
    pub fn unbounded(kind: &JointType) -> Self {
        let (nq, nv) = (kind.nq(), kind.nv());
        let inf = f64::INFINITY;
        let (lower, upper) = match kind {
            JointType::FreeFlyer => {
                let mut lo = vec![-inf; 7];
                let mut hi = vec![inf; 7];
                for k in 3..7 {
                    lo[k] = -1.01;
                    hi[k] = 1.01;
                }
                (lo, hi)
            }
            JointType::RevoluteUnbounded(_) => (vec![-1.01; 2], vec![1.01; 2]),
            _ => (vec![-inf; nq], vec![inf; nq]),
        };
        Self { effort: vec![inf; nv], velocity: vec![inf; nv], lower, upper, friction: vec![0.0; nv], damping: vec![0.0; nv] }
    }
}

/// The multibody model. Immutable once built; all algorithms take it by reference together with
/// a mutable [`crate::Data`] workspace.
#[derive(Clone, Debug)]
pub struct Model {
    /// Model name (URDF robot name).
    pub name: String,
    /// Configuration dimension.
    pub nq: usize,
    /// Tangent dimension.
    pub nv: usize,
    /// Joint names; `names[0] == "universe"`.
    pub names: Vec<String>,
    /// Joints; `joints[0]` is a placeholder for the universe and never used.
    pub joints: Vec<Joint>,
    /// Parent joint of each joint.
    pub parents: Vec<JointIndex>,
    /// Children of each joint.
    pub children: Vec<Vec<JointIndex>>,
    /// Placement of each joint frame in its parent joint frame.
    pub joint_placements: Vec<SE3>,
    /// Inertia of the bodies rigidly attached to each joint, in the joint frame.
    pub inertias: Vec<Inertia>,
    /// Lower configuration bounds.
    pub lower_position_limit: DVector<f64>,
    /// Upper configuration bounds.
    pub upper_position_limit: DVector<f64>,
    /// Velocity limits.
    pub velocity_limit: DVector<f64>,
    /// Effort limits.
    pub effort_limit: DVector<f64>,
    /// Dry friction.
    pub friction: DVector<f64>,
    /// Viscous damping.
    pub damping: DVector<f64>,
    /// Joint armature (added to the mass matrix diagonal).
    pub armature: DVector<f64>,
    /// Rotor inertia (SRDF rotor parameters).
    pub rotor_inertia: DVector<f64>,
    /// Rotor gear ratio (SRDF rotor parameters).
    pub rotor_gear_ratio: DVector<f64>,
    /// Gravity as a spatial acceleration (default `[0, 0, -9.81, 0, 0, 0]`).
    pub gravity: Motion,
    /// Frames.
    pub frames: Vec<Frame>,
    /// Named reference configurations (SRDF group states).
    pub reference_configurations: BTreeMap<String, DVector<f64>>,
    /// Joints of each subtree (the joint itself first).
    pub subtrees: Vec<Vec<JointIndex>>,
    /// Joints from the root to each joint (universe first).
    pub supports: Vec<Vec<JointIndex>>,
    /// Tangent dimension of each subtree.
    pub nv_subtree: Vec<usize>,
    /// For each velocity index, the previous velocity index along the chain to the root.
    pub parents_from_row: Vec<Option<usize>>,
    /// For each velocity index, the joint it belongs to.
    pub joint_of_dof: Vec<JointIndex>,
}

impl Default for Model {
    fn default() -> Self {
        Self::new("")
    }
}

impl Model {
    /// An empty model holding only the universe joint and frame.
    pub fn new(name: &str) -> Self {
        let universe = Frame {
            name: "universe".into(),
            parent_joint: 0,
            parent_frame: 0,
            placement: SE3::identity(),
            frame_type: FrameType::FixedJoint,
            inertia: Inertia::zero(),
        };
        Model {
            name: name.into(),
            nq: 0,
            nv: 0,
            names: vec!["universe".into()],
            joints: vec![Joint { kind: JointType::Prismatic(crate::joint::Axis::X), idx_q: 0, idx_v: 0 }],
            parents: vec![0],
            children: vec![vec![]],
            joint_placements: vec![SE3::identity()],
            inertias: vec![Inertia::zero()],
            lower_position_limit: DVector::zeros(0),
            upper_position_limit: DVector::zeros(0),
            velocity_limit: DVector::zeros(0),
            effort_limit: DVector::zeros(0),
            friction: DVector::zeros(0),
            damping: DVector::zeros(0),
            armature: DVector::zeros(0),
            rotor_inertia: DVector::zeros(0),
            rotor_gear_ratio: DVector::zeros(0),
            gravity: Motion::new(Vec3::new(0.0, 0.0, -9.81), Vec3::zeros()),
            frames: vec![universe],
            reference_configurations: BTreeMap::new(),
            subtrees: vec![vec![0]],
            supports: vec![vec![0]],
            nv_subtree: vec![0],
            parents_from_row: vec![],
            joint_of_dof: vec![],
        }
    }

    /// Number of joints, the universe included.
    #[inline]
    pub fn njoints(&self) -> usize {
        self.joints.len()
    }

    /// Number of frames.
    #[inline]
    pub fn nframes(&self) -> usize {
        self.frames.len()
    }

    /// Adds a joint below `parent` and returns its index.
    pub fn add_joint(&mut self, parent: JointIndex, kind: JointType, placement: SE3, name: &str, limits: &JointLimits) -> Result<JointIndex> {
        if parent >= self.njoints() {
            return Err(DynamicsError::InvalidModel(format!("joint {name}: parent index {parent} does not exist")));
        }
        if self.names.iter().any(|n| n == name) {
            return Err(DynamicsError::InvalidModel(format!("joint {name} is defined twice")));
        }
        let (nq, nv) = (kind.nq(), kind.nv());
        let sizes_ok = limits.effort.len() == nv
            && limits.velocity.len() == nv
            && limits.friction.len() == nv
            && limits.damping.len() == nv
            && limits.lower.len() == nq
            && limits.upper.len() == nq;
        if !sizes_ok {
            return Err(DynamicsError::InvalidModel(format!("joint {name}: limit vectors of the wrong size")));
        }
        let id = self.njoints();
        self.joints.push(Joint { kind, idx_q: self.nq, idx_v: self.nv });
        self.names.push(name.to_string());
        self.parents.push(parent);
        self.children.push(vec![]);
        self.children[parent].push(id);
        self.joint_placements.push(placement);
        self.inertias.push(Inertia::zero());
        let extend = |v: &mut DVector<f64>, vals: &[f64]| {
            let old = v.len();
            let mut nvv = DVector::zeros(old + vals.len());
            nvv.rows_mut(0, old).copy_from(v);
            for (k, x) in vals.iter().enumerate() {
                nvv[old + k] = *x;
            }
            *v = nvv;
        };
        extend(&mut self.lower_position_limit, &limits.lower);
        extend(&mut self.upper_position_limit, &limits.upper);
        extend(&mut self.velocity_limit, &limits.velocity);
        extend(&mut self.effort_limit, &limits.effort);
        extend(&mut self.friction, &limits.friction);
        extend(&mut self.damping, &limits.damping);
        extend(&mut self.armature, &vec![0.0; nv]);
        extend(&mut self.rotor_inertia, &vec![0.0; nv]);
        extend(&mut self.rotor_gear_ratio, &vec![1.0; nv]);
        self.nq += nq;
        self.nv += nv;
        self.subtrees.push(vec![id]);
        let mut p = parent;
        loop {
            self.subtrees[p].push(id);
            if p == 0 {
                break;
            }
            p = self.parents[p];
        }
        let mut sup = self.supports[parent].clone();
        sup.push(id);
        self.supports.push(sup);
        self.nv_subtree.push(0);
        self.update_topology();
        Ok(id)
    }

    fn update_topology(&mut self) {
        let n = self.njoints();
        self.nv_subtree = vec![0; n];
        for i in (1..n).rev() {
            self.nv_subtree[i] += self.joints[i].nv();
            let p = self.parents[i];
            if p > 0 {
                let s = self.nv_subtree[i];
                self.nv_subtree[p] += s;
            }
        }
        self.parents_from_row = vec![None; self.nv];
        self.joint_of_dof = vec![0; self.nv];
        for i in 1..n {
            let j = &self.joints[i];
            let p = self.parents[i];
            let parent_last = if p > 0 { Some(self.joints[p].idx_v + self.joints[p].nv() - 1) } else { None };
            for k in 0..j.nv() {
                let row = j.idx_v + k;
                self.joint_of_dof[row] = i;
                self.parents_from_row[row] = if k == 0 { parent_last } else { Some(row - 1) };
            }
        }
    }

    /// Adds `y` (given in `placement` relative to the joint) to the joint's inertia.
    pub fn append_body_to_joint(&mut self, joint: JointIndex, y: &Inertia, placement: &SE3) {
        let yf = placement.act_inertia(y);
        self.inertias[joint] = self.inertias[joint].add(&yf);
    }

    /// Adds a frame unless a frame of the same name and type exists, and returns its index.
    /// With `append_inertia`, the frame's inertia is added to its parent joint.
    pub fn add_frame(&mut self, frame: Frame, append_inertia: bool) -> Result<FrameIndex> {
        if frame.parent_joint >= self.njoints() {
            return Err(DynamicsError::InvalidModel(format!("frame {}: parent joint does not exist", frame.name)));
        }
        if let Some(id) = self.find_frame(&frame.name, Some(frame.frame_type)) {
            return Ok(id);
        }
        if append_inertia {
            let yf = frame.placement.act_inertia(&frame.inertia);
            self.inertias[frame.parent_joint] = self.inertias[frame.parent_joint].add(&yf);
        }
        self.frames.push(frame);
        Ok(self.frames.len() - 1)
    }

    /// Adds the frame of joint `joint` after frame `previous` (default: the parent joint's frame).
    pub fn add_joint_frame(&mut self, joint: JointIndex, previous: Option<FrameIndex>) -> Result<FrameIndex> {
        let prev = match previous {
            Some(p) => p,
            None => {
                let pname = self.names[self.parents[joint]].clone();
                self.find_frame_of_types(&pname, &[FrameType::Joint, FrameType::FixedJoint]).unwrap_or(0)
            }
        };
        self.add_frame(
            Frame {
                name: self.names[joint].clone(),
                parent_joint: joint,
                parent_frame: prev,
                placement: SE3::identity(),
                frame_type: FrameType::Joint,
                inertia: Inertia::zero(),
            },
            true,
        )
    }

    /// Adds a body frame.
    pub fn add_body_frame(&mut self, name: &str, joint: JointIndex, placement: SE3, previous: FrameIndex) -> Result<FrameIndex> {
        self.add_frame(
            Frame { name: name.into(), parent_joint: joint, parent_frame: previous, placement, frame_type: FrameType::Body, inertia: Inertia::zero() },
            true,
        )
    }

    /// First frame with this name (and type, when given).
    pub fn find_frame(&self, name: &str, ty: Option<FrameType>) -> Option<FrameIndex> {
        self.frames.iter().position(|f| f.name == name && ty.is_none_or(|t| t == f.frame_type))
    }

    fn find_frame_of_types(&self, name: &str, types: &[FrameType]) -> Option<FrameIndex> {
        self.frames.iter().position(|f| f.name == name && types.contains(&f.frame_type))
    }

    /// Index of the frame called `name` (first match, any type).
    pub fn frame_id(&self, name: &str) -> Result<FrameIndex> {
        self.find_frame(name, None).ok_or_else(|| DynamicsError::UnknownFrame(name.into()))
    }

    /// True when a frame of this name exists.
    pub fn exist_frame(&self, name: &str) -> bool {
        self.find_frame(name, None).is_some()
    }

    /// Index of the joint called `name`.
    pub fn joint_id(&self, name: &str) -> Result<JointIndex> {
        self.names.iter().position(|n| n == name).ok_or_else(|| DynamicsError::UnknownJoint(name.into()))
    }

    /// True when a joint of this name exists.
    pub fn exist_joint(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }

    /// Total mass (the universe's inertia excluded, as in Pinocchio).
    pub fn total_mass(&self) -> f64 {
        self.inertias.iter().skip(1).map(|y| y.mass).sum()
    }

    /// True when the root joint is a free flyer.
    pub fn has_free_flyer(&self) -> bool {
        self.njoints() > 1 && self.joints[1].kind == JointType::FreeFlyer
    }

    /// The reference configuration called `name`.
    pub fn reference_configuration(&self, name: &str) -> Result<&DVector<f64>> {
        self.reference_configurations.get(name).ok_or_else(|| DynamicsError::UnknownConfiguration(name.into()))
    }

    /// Checks a configuration vector: length and finiteness.
    pub fn check_q(&self, q: &[f64]) -> Result<()> {
        check_vector("q", q, self.nq)
    }

    /// Checks a tangent vector: length and finiteness.
    pub fn check_v(&self, name: &'static str, v: &[f64]) -> Result<()> {
        check_vector(name, v, self.nv)
    }

    /// A fingerprint of everything that affects the dynamics (FNV-1a over the model's numbers
    /// and names), to tie files produced with a model to that model.
    pub fn fingerprint(&self) -> u64 {
        let mut h: u64 = 0xcbf29ce484222325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h ^= *b as u64;
                h = h.wrapping_mul(0x100000001b3);
            }
        };
        for n in &self.names {
            eat(n.as_bytes());
        }
        let mut eat_f = |x: f64| eat(&x.to_bits().to_le_bytes());
        for (i, j) in self.joints.iter().enumerate().skip(1) {
            eat_f(j.nq() as f64);
            eat_f(self.parents[i] as f64);
            let m = &self.joint_placements[i];
            m.rotation.iter().chain(m.translation.iter()).for_each(|x| eat_f(*x));
            let y = &self.inertias[i];
            eat_f(y.mass);
            y.lever.iter().chain(y.inertia.iter()).for_each(|x| eat_f(*x));
        }
        for x in self.armature.iter().chain(self.lower_position_limit.iter()).chain(self.upper_position_limit.iter()) {
            eat_f(*x);
        }
        h
    }
}

/// Checks a vector's length and that every entry is finite.
pub fn check_vector(name: &'static str, x: &[f64], expected: usize) -> Result<()> {
    if x.len() != expected {
        return Err(DynamicsError::DimensionMismatch { what: name, expected, got: x.len() });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(DynamicsError::NonFinite { what: name, index: i });
    }
    Ok(())
}
