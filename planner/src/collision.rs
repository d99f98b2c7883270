//! The collision model of a (reduced) Talos: one conservative capsule per URDF collision
//! geometry (see [`crate::mesh::fit_capsule`]), attached to the joint that moves it, the pole,
//! the OCP's forearm capsule, and the lists of pairs to check.
//!
//! A configuration is in collision when one of the pole bodies is closer than `pole_margin` to
//! the pole, or one of the self pairs overlaps (closer than `self_margin`). Pairs come from the
//! groups of the model (left arm vs the rest, and for the free flyer also the right arm vs the
//! rest and the left leg vs the right leg), less the SRDF's disabled pairs, the pairs on the same
//! joint and the pairs whose capsules already overlap at `half_sitting` (capsules are fatter than
//! meshes, those pairs are listed in [`CollisionModel::dropped_pairs`]).

use crate::error::{PlannerError, Result};
use crate::geometry::{capsule_distance, capsules_within, Capsule};
use crate::mesh::{box_points, cylinder_points, fit_capsule, read_stl_vertices};
use memmo_dynamics::spatial::{Mat3, Vec3};
use memmo_dynamics::{Data, FrameType, JointIndex, Model, RobotFiles, SE3};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// One capsule of the collision model, rigidly attached to a joint.
#[derive(Clone, Debug)]
pub struct CollisionBody {
    /// Geometry name (`<link>_<k>` as Pinocchio names them, or `forearm`).
    pub name: String,
    /// URDF link it belongs to.
    pub link: String,
    /// Joint that moves it (0: the universe / fixed base).
    pub joint: JointIndex,
    /// The capsule in the joint frame.
    pub local: Capsule,
}

/// The vertical pole of the `avoid` scenario (the scenario crate's, in the frame `base` of the
/// collision model; Coal's `Capsule(radius, length)` has the same core segment).
pub use memmo_scenario::Pole;

/// What a failed check hit.
#[derive(Clone, Debug, PartialEq)]
pub enum Hit {
    /// A body touches the pole.
    Pole(usize),
    /// Two bodies overlap.
    SelfPair(usize, usize),
}

/// Collision groups by link-name prefix.
const LEFT_ARM: [&str; 3] = ["arm_left", "wrist_left", "gripper_left"];
const RIGHT_ARM: [&str; 3] = ["arm_right", "wrist_right", "gripper_right"];
const LEFT_LEG: [&str; 1] = ["leg_left"];
const RIGHT_LEG: [&str; 1] = ["leg_right"];

fn in_group(link: &str, g: &[&str]) -> bool {
    g.iter().any(|p| link.starts_with(p))
}

/// Options of the collision model.
#[derive(Clone, Debug)]
pub struct CollisionOptions {
    /// Security margin on the pole pairs (m).
    pub pole_margin: f64,
    /// Margin on the self pairs (m).
    pub self_margin: f64,
    /// Add the OCP's forearm capsule (elbow to hand) to the pole bodies.
    pub forearm_capsule: bool,
    /// Radius of that capsule.
    pub forearm_radius: f64,
    /// Check self-collisions.
    pub self_collision: bool,
}

impl Default for CollisionOptions {
    fn default() -> Self {
        CollisionOptions { pole_margin: 0.01, self_margin: 0.0, forearm_capsule: true, forearm_radius: 0.05, self_collision: true }
    }
}

/// Capsule collision model of a robot, plus the pole.
#[derive(Clone, Debug)]
pub struct CollisionModel {
    /// Every capsule.
    pub bodies: Vec<CollisionBody>,
    /// Pairs of bodies checked for self-collision.
    pub self_pairs: Vec<(usize, usize)>,
    /// Bodies checked against the pole.
    pub pole_bodies: Vec<usize>,
    /// The pole capsule in the world frame, if any.
    pub pole: Option<Capsule>,
    /// Margin on the pole pairs.
    pub pole_margin: f64,
    /// Margin on the self pairs.
    pub self_margin: f64,
    /// Candidate pairs left out because their capsules overlap at the reference configuration
    /// (link names and capsule distance there).
    pub dropped_pairs: Vec<(String, String, f64)>,
}

/// World-frame capsules of a [`CollisionModel`] for one configuration.
#[derive(Clone, Debug, Default)]
pub struct CollisionData {
    /// One per body.
    pub world: Vec<Capsule>,
    centers: Vec<(Vec3, f64)>,
}

fn rpy(r: &[f64; 3]) -> Mat3 {
    let (sr, cr) = r[0].sin_cos();
    let (sp, cp) = r[1].sin_cos();
    let (sy, cy) = r[2].sin_cos();
    Mat3::new(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, -sp, cp * sr, cp * cr)
}

/// Resolves `package://` and `file://` URIs against the example-robot-data share folder.
fn resolve_mesh(uri: &str, share: &Path, urdf_dir: &Path) -> PathBuf {
    if let Some(rest) = uri.strip_prefix("package://") {
        share.join(rest)
    } else if let Some(rest) = uri.strip_prefix("file://") {
        PathBuf::from(rest)
    } else {
        let p = PathBuf::from(uri);
        if p.is_absolute() {
            p
        } else {
            urdf_dir.join(p)
        }
    }
}

/// The folder that `package://example-robot-data/...` URIs resolve against, from the URDF path
/// (`<share>/example-robot-data/robots/talos_data/robots/talos_reduced.urdf`).
pub fn share_dir_of(urdf: &Path) -> Option<PathBuf> {
    urdf.ancestors().nth(5).map(Path::to_path_buf)
}

/// Loads the URDF collision geometry of `model`'s links as one conservative capsule each, in
/// the frames of the joints that move them.
pub fn load_collision_bodies(model: &Model, urdf: &Path) -> Result<Vec<CollisionBody>> {
    let robot = urdf_rs::read_file(urdf).map_err(|e| PlannerError::Geometry(format!("{}: {e}", urdf.display())))?;
    let share = share_dir_of(urdf).ok_or_else(|| PlannerError::Geometry(format!("cannot locate the package folder of {}", urdf.display())))?;
    let urdf_dir = urdf.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut out = Vec::new();
    for link in &robot.links {
        if link.collision.is_empty() {
            continue;
        }
        let Some(fid) = model.find_frame(&link.name, Some(FrameType::Body)) else {
            continue;
        };
        let frame = &model.frames[fid];
        for (k, col) in link.collision.iter().enumerate() {
            let origin = SE3::new(rpy(&col.origin.rpy.0), Vec3::new(col.origin.xyz.0[0], col.origin.xyz.0[1], col.origin.xyz.0[2]));
            let pts = match &col.geometry {
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let s = scale.map(|s| Vec3::new(s.0[0], s.0[1], s.0[2])).unwrap_or(Vec3::new(1.0, 1.0, 1.0));
                    read_stl_vertices(&resolve_mesh(filename, &share, &urdf_dir), s)?
                }
                urdf_rs::Geometry::Cylinder { radius, length } => cylinder_points(*radius, *length),
                urdf_rs::Geometry::Box { size } => box_points(Vec3::new(size.0[0], size.0[1], size.0[2])),
                urdf_rs::Geometry::Sphere { radius } => {
                    vec![Vec3::new(-radius, 0.0, 0.0), Vec3::new(*radius, 0.0, 0.0)]
                }
                urdf_rs::Geometry::Capsule { radius, length } => {
                    let mut v = cylinder_points(*radius, *length);
                    v.push(Vec3::new(0.0, 0.0, 0.5 * length + radius));
                    v.push(Vec3::new(0.0, 0.0, -0.5 * length - radius));
                    v
                }
            };
            let m = frame.placement.mul(&origin);
            let in_joint: Vec<Vec3> = pts.iter().map(|p| m.act_point(p)).collect();
            let cap = fit_capsule(&in_joint)?;
            out.push(CollisionBody { name: format!("{}_{k}", link.name), link: link.name.clone(), joint: frame.parent_joint, local: cap });
        }
    }
    Ok(out)
}

impl CollisionModel {
    /// Builds the collision model of a Talos preset: capsules from the URDF, pairs by group,
    /// the SRDF's disabled pairs removed, and the pole at `pole` in the frame `pole_frame`.
    pub fn talos(model: &Model, files: &RobotFiles, pole: Option<(Pole, SE3)>, opts: &CollisionOptions) -> Result<Self> {
        let mut bodies = load_collision_bodies(model, &files.urdf)?;
        if opts.forearm_capsule {
            let elbow = model.joint_id("arm_left_4_joint")?;
            let hand = model.frame_id("gripper_left_joint")?;
            let hf = &model.frames[hand];
            if hf.parent_joint == elbow {
                bodies.push(CollisionBody {
                    name: "forearm".into(),
                    link: "arm_left_4_link".into(),
                    joint: elbow,
                    local: Capsule::new(Vec3::zeros(), hf.placement.translation, opts.forearm_radius),
                });
            }
        }
        let srdf = std::fs::read_to_string(&files.srdf).map_err(|e| PlannerError::Io(format!("{}: {e}", files.srdf.display())))?;
        let disabled: HashSet<(String, String)> =
            memmo_dynamics::srdf::disabled_collision_pairs(&srdf)?.into_iter().flat_map(|(a, b)| [(a.clone(), b.clone()), (b, a)]).collect();
        let moving = |b: &CollisionBody| b.joint != 0 || model.has_free_flyer();
        let mut groups: Vec<(&[&str], Option<&[&str]>)> = vec![(&LEFT_ARM, None)];
        if model.has_free_flyer() {
            groups.push((&RIGHT_ARM, None));
            groups.push((&LEFT_LEG, Some(&RIGHT_LEG)));
        }
        let mut cand: Vec<(usize, usize)> = Vec::new();
        let mut seen = HashSet::new();
        if opts.self_collision {
            for (ga, gb) in &groups {
                for (i, bi) in bodies.iter().enumerate() {
                    if !in_group(&bi.link, ga) || bi.name == "forearm" {
                        continue;
                    }
                    for (j, bj) in bodies.iter().enumerate() {
                        if i == j || bj.name == "forearm" || in_group(&bj.link, ga) {
                            continue;
                        }
                        if let Some(gb) = gb {
                            if !in_group(&bj.link, gb) {
                                continue;
                            }
                        }
                        if bi.joint == bj.joint || !(moving(bi) || moving(bj)) {
                            continue;
                        }
                        if disabled.contains(&(bi.link.clone(), bj.link.clone())) {
                            continue;
                        }
                        let key = (i.min(j), i.max(j));
                        if seen.insert(key) {
                            cand.push(key);
                        }
                    }
                }
            }
        }
        let pole_bodies: Vec<usize> = bodies.iter().enumerate().filter(|(_, b)| in_group(&b.link, &LEFT_ARM)).map(|(i, _)| i).collect();
        let pole_caps = pole.map(|(p, base)| p.capsule(&base));
        let mut cm = CollisionModel {
            bodies,
            self_pairs: cand,
            pole_bodies,
            pole: pole_caps,
            pole_margin: opts.pole_margin,
            self_margin: opts.self_margin,
            dropped_pairs: Vec::new(),
        };
        // drop the pairs whose capsules overlap at the reference configuration
        let q0 = model.reference_configuration("half_sitting")?.clone();
        let mut data = Data::new(model);
        memmo_dynamics::forward_kinematics(model, &mut data, q0.as_slice())?;
        let mut cd = cm.create_data();
        cm.update(&data, &mut cd);
        let mut kept = Vec::new();
        for &(a, b) in &cm.self_pairs {
            let d = capsule_distance(&cd.world[a], &cd.world[b]);
            if d <= cm.self_margin {
                cm.dropped_pairs.push((cm.bodies[a].name.clone(), cm.bodies[b].name.clone(), d));
            } else {
                kept.push((a, b));
            }
        }
        cm.self_pairs = kept;
        Ok(cm)
    }

    /// A workspace for [`CollisionModel::update`].
    pub fn create_data(&self) -> CollisionData {
        CollisionData {
            world: vec![Capsule::new(Vec3::zeros(), Vec3::zeros(), 0.0); self.bodies.len()],
            centers: vec![(Vec3::zeros(), 0.0); self.bodies.len()],
        }
    }

    /// World capsules from the joint placements of `data` (after forward kinematics).
    #[inline]
    pub fn update(&self, data: &Data, cd: &mut CollisionData) {
        for (k, b) in self.bodies.iter().enumerate() {
            let c = if b.joint == 0 { b.local } else { b.local.transformed(&data.o_mi[b.joint]) };
            cd.world[k] = c;
            cd.centers[k] = (c.center(), c.bounding_radius());
        }
    }

    /// The first collision of the current configuration, or `None`.
    #[inline]
    pub fn first_hit(&self, cd: &CollisionData) -> Option<Hit> {
        if let Some(pole) = &self.pole {
            let pc = pole.center();
            let pr = pole.bounding_radius() + self.pole_margin;
            for &i in &self.pole_bodies {
                let (c, r) = cd.centers[i];
                let rr = r + pr;
                if (c - pc).norm_squared() < rr * rr && capsules_within(&cd.world[i], pole, self.pole_margin) {
                    return Some(Hit::Pole(i));
                }
            }
        }
        for &(a, b) in &self.self_pairs {
            let (ca, ra) = cd.centers[a];
            let (cb, rb) = cd.centers[b];
            let rr = ra + rb + self.self_margin;
            if (ca - cb).norm_squared() < rr * rr && capsules_within(&cd.world[a], &cd.world[b], self.self_margin) {
                return Some(Hit::SelfPair(a, b));
            }
        }
        None
    }

    /// Smallest signed distance between the pole and the pole bodies (capsule model, which
    /// is a lower bound of the mesh distance); +inf without a pole.
    pub fn pole_clearance(&self, cd: &CollisionData) -> f64 {
        match &self.pole {
            None => f64::INFINITY,
            Some(p) => self.pole_bodies.iter().map(|&i| capsule_distance(&cd.world[i], p)).fold(f64::INFINITY, f64::min),
        }
    }

    /// Smallest signed distance over the self pairs.
    pub fn min_self_distance(&self, cd: &CollisionData) -> f64 {
        self.self_pairs.iter().map(|&(a, b)| capsule_distance(&cd.world[a], &cd.world[b])).fold(f64::INFINITY, f64::min)
    }

    /// Human-readable description of a hit.
    pub fn describe(&self, hit: &Hit) -> String {
        match hit {
            Hit::Pole(i) => format!("{}/pole", self.bodies.get(*i).map_or("(external backend)", |b| b.name.as_str())),
            Hit::SelfPair(a, b) => format!("{}/{}", self.bodies[*a].name, self.bodies[*b].name),
        }
    }
}
