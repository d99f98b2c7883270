//! The collision model of a (reduced) Talos: the URDF collision geometries, attached to the
//! joints that move them, the pole, the OCP's forearm capsule, and the lists of pairs to check.
//!
//! A configuration is in collision when one of the pole bodies is closer than `pole_margin` to
//! the pole, or one of the self pairs overlaps (closer than `self_margin`). Pairs come from the
//! groups of the model (left arm vs the rest, and for the free flyer also the right arm vs the
//! rest and the left leg vs the right leg), less the SRDF's disabled pairs, the pairs on the same
//! joint and the pairs already in collision at `half_sitting` (listed in
//! [`CollisionModel::dropped_pairs`]).
//!
//! Which geometry decides is [`CollisionGeometry`]: by default the URDF's meshes, checked by
//! Coal (`crate::coal`) as the Pinocchio + Coal baseline checks them; or their convex hulls; or
//! one conservative capsule per geometry (see [`crate::mesh::fit_capsule`]), the fast model.
//! Every body keeps its capsule in all three: a capsule contains its mesh, so two capsules
//! farther apart than the margin prove that the meshes are too, and Coal is asked only about
//! the pairs whose capsules are close (a broad phase that never changes an answer).

use crate::coal::Geometry;
use crate::error::{PlannerError, Result};
use crate::geometry::{capsule_distance, capsules_within, point_segment_distance_sq, Capsule};
use crate::mesh::{box_points, cylinder_points, fit_capsule, read_stl_mesh};
use memmo_dynamics::spatial::{Mat3, Vec3};
use memmo_dynamics::{Data, FrameType, JointIndex, Model, RobotFiles, SE3};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The geometry that decides a collision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CollisionGeometry {
    /// The URDF collision meshes (BVH of OBBRSS), through Coal.
    #[default]
    Meshes,
    /// The convex hulls of the meshes (qhull), through Coal: conservative, faster queries.
    Hulls,
    /// One conservative capsule per geometry, analytic distances in Rust (no Coal).
    Capsules,
}

impl std::str::FromStr for CollisionGeometry {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "meshes" => Ok(CollisionGeometry::Meshes),
            "hulls" => Ok(CollisionGeometry::Hulls),
            "capsules" => Ok(CollisionGeometry::Capsules),
            other => Err(PlannerError::InvalidArgument(format!("collision must be meshes, hulls or capsules, got '{other}'"))),
        }
    }
}

impl std::fmt::Display for CollisionGeometry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CollisionGeometry::Meshes => "meshes",
            CollisionGeometry::Hulls => "hulls",
            CollisionGeometry::Capsules => "capsules",
        })
    }
}

/// A Coal geometry rigidly attached to a joint.
#[derive(Debug)]
pub struct Shape {
    /// The geometry.
    pub geometry: Geometry,
    /// The mesh's convex hull when the geometry is the mesh itself: a hull contains its mesh,
    /// so a free hull proves a free mesh and the (slower) mesh query is skipped.
    pub hull: Option<Geometry>,
    /// Its placement in the joint frame.
    pub local: SE3,
    /// The mesh in the joint frame (vertices and triangles; empty for a primitive), for bounds
    /// that must hold for the geometry itself.
    pub vertices: Vec<Vec3>,
    /// The mesh's triangles (indices into `vertices`).
    pub triangles: Vec<[u32; 3]>,
}

/// One capsule of the collision model, rigidly attached to a joint.
#[derive(Clone, Debug)]
pub struct CollisionBody {
    /// Geometry name (`<link>_<k>` as Pinocchio names them, or `forearm`).
    pub name: String,
    /// URDF link it belongs to.
    pub link: String,
    /// Joint that moves it (0: the universe / fixed base).
    pub joint: JointIndex,
    /// The capsule in the joint frame (it contains the geometry).
    pub local: Capsule,
    /// The Coal geometry, with the mesh and hull models (`None` with capsules, and for the
    /// forearm capsule, which is its own geometry).
    pub shape: Option<Arc<Shape>>,
}

impl CollisionBody {
    /// `(r, e)` such that the body reaches within `e - r` of `point` (joint frame) in a way a
    /// collision check sees: a capsule's radius and core-segment distance; for a mesh, `r = 0`
    /// and `e` the distance to its surface when `point` is outside, or `r` the depth of `point`
    /// inside it and `e = 0` (a segment through the mesh crosses its surface). `None` for a
    /// primitive shape.
    pub fn reach_bound(&self, point: &Vec3) -> Option<(f64, f64)> {
        match self.shape.as_deref() {
            Some(s) if !s.triangles.is_empty() => {
                let (d, inside) = crate::mesh::point_mesh_depth(point, &s.vertices, &s.triangles);
                Some(if inside { (d, 0.0) } else { (0.0, d) })
            }
            Some(_) => None,
            None => Some((self.local.radius, point_segment_distance_sq(point, &self.local.a, &self.local.b).sqrt())),
        }
    }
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
    /// Add the OCP's forearm capsule (elbow to hand) to the pole bodies. `None`: with the
    /// capsule model only, whose capsules are the OCP's kind of geometry; the meshes and hulls
    /// cover the forearm themselves (the baseline checks its meshes only).
    pub forearm_capsule: Option<bool>,
    /// Radius of that capsule.
    pub forearm_radius: f64,
    /// Check self-collisions.
    pub self_collision: bool,
    /// The geometry that decides (default: the meshes, through Coal).
    pub geometry: CollisionGeometry,
}

impl Default for CollisionOptions {
    fn default() -> Self {
        CollisionOptions {
            pole_margin: 0.01,
            self_margin: 0.0,
            forearm_capsule: None,
            forearm_radius: 0.05,
            self_collision: true,
            geometry: CollisionGeometry::default(),
        }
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
    /// The pole capsule in the world frame, if any (set it with [`CollisionModel::set_pole`]).
    pub pole: Option<Capsule>,
    /// The pole as a Coal capsule and its world placement (mesh and hull models).
    pole_shape: Option<(Arc<Geometry>, SE3)>,
    /// The geometry that decides.
    pub geometry: CollisionGeometry,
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
    /// World placements of the bodies' Coal geometries (identity for a body without one).
    poses: Vec<SE3>,
}

fn rpy(r: &[f64; 3]) -> Mat3 {
    let (sr, cr) = r[0].sin_cos();
    let (sp, cp) = r[1].sin_cos();
    let (sy, cy) = r[2].sin_cos();
    Mat3::new(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, -sp, cp * sr, cp * cr)
}

impl CollisionData {
    /// World placement of body `i`'s Coal geometry (after [`CollisionModel::update`]).
    pub fn pose(&self, i: usize) -> &SE3 {
        &self.poses[i]
    }
}

/// A frame whose z axis runs from `a` to `b`, centred between them, and the distance |b - a|
/// (Coal's capsules and cylinders are centred on z).
fn segment_frame(a: &Vec3, b: &Vec3) -> (SE3, f64) {
    let d = b - a;
    let len = d.norm();
    let z = if len > 1e-12 { d / len } else { Vec3::z() };
    // any unit vector not parallel to z, then an orthonormal frame
    let helper = if z.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    let x = helper.cross(&z).normalize();
    let y = z.cross(&x);
    (SE3::new(Mat3::from_columns(&[x, y, z]), 0.5 * (a + b)), len)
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

/// Loads the URDF collision geometry of `model`'s links, in the frames of the joints that move
/// them: one conservative capsule each, and with `geometry` meshes or hulls the Coal geometry.
pub fn load_collision_bodies(model: &Model, urdf: &Path, geometry: CollisionGeometry) -> Result<Vec<CollisionBody>> {
    let coal = geometry != CollisionGeometry::Capsules;
    let hull = geometry == CollisionGeometry::Hulls;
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
            let m = frame.placement.mul(&origin);
            let mut exact_hull = None;
            let mut tris = Vec::new();
            let (pts, geom, is_mesh) = match &col.geometry {
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let s = scale.map(|s| Vec3::new(s.0[0], s.0[1], s.0[2])).unwrap_or(Vec3::new(1.0, 1.0, 1.0));
                    let path = resolve_mesh(filename, &share, &urdf_dir);
                    let (v, t) = read_stl_mesh(&path, s).map_err(|e| match e {
                        PlannerError::Io(why) => PlannerError::Io(format!("the collision mesh of link '{}': {why}", link.name)),
                        other => other,
                    })?;
                    let g = if coal { Some(Geometry::mesh(&v, &t, hull)?) } else { None };
                    exact_hull = if geometry == CollisionGeometry::Meshes { Some(Geometry::mesh(&v, &t, true)?) } else { None };
                    tris = t;
                    (v, g, true)
                }
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    (cylinder_points(*radius, *length), coal.then(|| Geometry::cylinder(*radius, *length)).transpose()?, false)
                }
                urdf_rs::Geometry::Box { size } => {
                    let size = Vec3::new(size.0[0], size.0[1], size.0[2]);
                    (box_points(size), coal.then(|| Geometry::cuboid(size)).transpose()?, false)
                }
                urdf_rs::Geometry::Sphere { radius } => {
                    (vec![Vec3::new(-radius, 0.0, 0.0), Vec3::new(*radius, 0.0, 0.0)], coal.then(|| Geometry::sphere(*radius)).transpose()?, false)
                }
                urdf_rs::Geometry::Capsule { radius, length } => {
                    let mut v = cylinder_points(*radius, *length);
                    v.push(Vec3::new(0.0, 0.0, 0.5 * length + radius));
                    v.push(Vec3::new(0.0, 0.0, -0.5 * length - radius));
                    (v, coal.then(|| Geometry::capsule(*radius, *length)).transpose()?, false)
                }
            };
            let in_joint: Vec<Vec3> = pts.iter().map(|p| m.act_point(p)).collect();
            let cap = fit_capsule(&in_joint)?;
            let shape = geom.map(|geometry| {
                Arc::new(Shape { geometry, hull: exact_hull, local: m, vertices: if is_mesh { in_joint } else { Vec::new() }, triangles: tris })
            });
            out.push(CollisionBody { name: format!("{}_{k}", link.name), link: link.name.clone(), joint: frame.parent_joint, local: cap, shape });
        }
    }
    Ok(out)
}

impl CollisionModel {
    /// Builds the collision model of a Talos preset: capsules from the URDF, pairs by group,
    /// the SRDF's disabled pairs removed, and the pole at `pole` in the frame `pole_frame`.
    pub fn talos(model: &Model, files: &RobotFiles, pole: Option<(Pole, SE3)>, opts: &CollisionOptions) -> Result<Self> {
        let mut bodies = load_collision_bodies(model, &files.urdf, opts.geometry)?;
        if opts.forearm_capsule.unwrap_or(opts.geometry == CollisionGeometry::Capsules) {
            let elbow = model.joint_id("arm_left_4_joint")?;
            let hand = model.frame_id("gripper_left_joint")?;
            let hf = &model.frames[hand];
            if hf.parent_joint == elbow {
                bodies.push(CollisionBody {
                    name: "forearm".into(),
                    link: "arm_left_4_link".into(),
                    joint: elbow,
                    local: Capsule::new(Vec3::zeros(), hf.placement.translation, opts.forearm_radius),
                    shape: None,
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
        let mut cm = CollisionModel {
            bodies,
            self_pairs: cand,
            pole_bodies,
            pole: None,
            pole_shape: None,
            geometry: opts.geometry,
            pole_margin: opts.pole_margin,
            self_margin: opts.self_margin,
            dropped_pairs: Vec::new(),
        };
        cm.set_pole(pole.map(|(p, base)| p.capsule(&base)))?;
        // drop the pairs already in collision at the reference configuration
        let q0 = model.reference_configuration("half_sitting")?.clone();
        let mut data = Data::new(model);
        memmo_dynamics::forward_kinematics(model, &mut data, q0.as_slice())?;
        let mut cd = cm.create_data();
        cm.update(&data, &mut cd);
        let mut kept = Vec::new();
        for &(a, b) in &cm.self_pairs {
            if cm.pair_hits(&cd, a, b) {
                cm.dropped_pairs.push((cm.bodies[a].name.clone(), cm.bodies[b].name.clone(), cm.pair_distance(&cd, a, b)));
            } else {
                kept.push((a, b));
            }
        }
        cm.self_pairs = kept;
        Ok(cm)
    }

    /// Sets (or removes) the pole, a capsule in the world frame.
    pub fn set_pole(&mut self, pole: Option<Capsule>) -> Result<()> {
        self.pole_shape = match (&pole, self.geometry) {
            (Some(p), CollisionGeometry::Meshes | CollisionGeometry::Hulls) => {
                let (frame, length) = segment_frame(&p.a, &p.b);
                Some((Arc::new(Geometry::capsule(p.radius, length)?), frame))
            }
            _ => None,
        };
        self.pole = pole;
        Ok(())
    }

    /// True when the pair `(a, b)` is in collision (closer than the self margin).
    #[inline]
    pub fn pair_hits(&self, cd: &CollisionData, a: usize, b: usize) -> bool {
        let (ca, ra) = cd.centers[a];
        let (cb, rb) = cd.centers[b];
        let rr = ra + rb + self.self_margin;
        if (ca - cb).norm_squared() >= rr * rr || !capsules_within(&cd.world[a], &cd.world[b], self.self_margin) {
            return false;
        }
        match (&self.bodies[a].shape, &self.bodies[b].shape) {
            // a failed query counts as a collision: the check stays on the safe side
            (Some(sa), Some(sb)) => {
                let (pa, pb, m) = (&cd.poses[a], &cd.poses[b], self.self_margin);
                let near = |ga: &Geometry, gb: &Geometry| ga.collide(pa, gb, pb, m).unwrap_or(true);
                match (&sa.hull, &sb.hull) {
                    (None, None) => near(&sa.geometry, &sb.geometry),
                    (ha, hb) => near(ha.as_ref().unwrap_or(&sa.geometry), hb.as_ref().unwrap_or(&sb.geometry)) && near(&sa.geometry, &sb.geometry),
                }
            }
            _ => true,
        }
    }

    /// True when pole body `i` is closer to the pole than the pole margin.
    #[inline]
    fn pole_hits(&self, cd: &CollisionData, i: usize, pole: &Capsule) -> bool {
        let pc = pole.center();
        let pr = pole.bounding_radius() + self.pole_margin;
        let (c, r) = cd.centers[i];
        let rr = r + pr;
        if (c - pc).norm_squared() >= rr * rr || !capsules_within(&cd.world[i], pole, self.pole_margin) {
            return false;
        }
        match (&self.bodies[i].shape, &self.pole_shape) {
            (Some(s), Some((pg, pm))) => {
                let near = |g: &Geometry| g.collide(&cd.poses[i], pg, pm, self.pole_margin).unwrap_or(true);
                s.hull.as_ref().is_none_or(near) && near(&s.geometry)
            }
            _ => true,
        }
    }

    /// True when body `i` is closer to the pole than the pole margin (false without a pole).
    pub fn body_hits_pole(&self, cd: &CollisionData, i: usize) -> bool {
        self.pole.as_ref().is_some_and(|p| self.pole_hits(cd, i, p))
    }

    /// Distance of body `i` to the pole on the deciding geometry (+inf without a pole).
    pub fn pole_distance(&self, cd: &CollisionData, i: usize) -> f64 {
        let Some(p) = &self.pole else {
            return f64::INFINITY;
        };
        let dc = capsule_distance(&cd.world[i], p);
        match (&self.bodies[i].shape, &self.pole_shape) {
            (Some(s), Some((pg, pm))) => s.geometry.distance(&cd.poses[i], pg, pm).unwrap_or(dc),
            _ => dc,
        }
    }

    /// Distance of a pair on the deciding geometry (the capsule distance when Coal fails).
    pub fn pair_distance(&self, cd: &CollisionData, a: usize, b: usize) -> f64 {
        let dc = capsule_distance(&cd.world[a], &cd.world[b]);
        match (&self.bodies[a].shape, &self.bodies[b].shape) {
            (Some(sa), Some(sb)) => sa.geometry.distance(&cd.poses[a], &sb.geometry, &cd.poses[b]).unwrap_or(dc),
            _ => dc,
        }
    }

    /// A workspace for [`CollisionModel::update`].
    pub fn create_data(&self) -> CollisionData {
        CollisionData {
            world: vec![Capsule::new(Vec3::zeros(), Vec3::zeros(), 0.0); self.bodies.len()],
            centers: vec![(Vec3::zeros(), 0.0); self.bodies.len()],
            poses: vec![SE3::identity(); self.bodies.len()],
        }
    }

    /// World capsules from the joint placements of `data` (after forward kinematics).
    #[inline]
    pub fn update(&self, data: &Data, cd: &mut CollisionData) {
        for (k, b) in self.bodies.iter().enumerate() {
            let c = if b.joint == 0 { b.local } else { b.local.transformed(&data.o_mi[b.joint]) };
            cd.world[k] = c;
            cd.centers[k] = (c.center(), c.bounding_radius());
            if let Some(s) = &b.shape {
                cd.poses[k] = if b.joint == 0 { s.local } else { data.o_mi[b.joint].mul(&s.local) };
            }
        }
    }

    /// The first collision of the current configuration, or `None`.
    #[inline]
    pub fn first_hit(&self, cd: &CollisionData) -> Option<Hit> {
        if let Some(pole) = &self.pole {
            for &i in &self.pole_bodies {
                if self.pole_hits(cd, i, pole) {
                    return Some(Hit::Pole(i));
                }
            }
        }
        for &(a, b) in &self.self_pairs {
            if self.pair_hits(cd, a, b) {
                return Some(Hit::SelfPair(a, b));
            }
        }
        None
    }

    /// Smallest signed distance between the pole and the pole bodies; +inf without a pole.
    /// With meshes it is measured on their convex hulls, as the Pinocchio + Coal baseline
    /// measures its `min_clearance` (a lower bound of the mesh distance, and a GJK query instead
    /// of a BVH traversal); with hulls and capsules on those. A capsule's distance bounds its
    /// geometry's from below, so Coal is only asked about the bodies whose capsule is nearer
    /// than the best distance so far.
    pub fn pole_clearance(&self, cd: &CollisionData) -> f64 {
        let Some(p) = &self.pole else {
            return f64::INFINITY;
        };
        let mut best = f64::INFINITY;
        for &i in &self.pole_bodies {
            let dc = capsule_distance(&cd.world[i], p);
            if dc >= best {
                continue;
            }
            let d = match (&self.bodies[i].shape, &self.pole_shape) {
                (Some(s), Some((pg, pm))) => s.hull.as_ref().unwrap_or(&s.geometry).distance(&cd.poses[i], pg, pm).unwrap_or(dc),
                _ => dc,
            };
            best = best.min(d);
        }
        best
    }

    /// Smallest signed distance over the self pairs, on the deciding geometry.
    pub fn min_self_distance(&self, cd: &CollisionData) -> f64 {
        let mut best = f64::INFINITY;
        for &(a, b) in &self.self_pairs {
            if capsule_distance(&cd.world[a], &cd.world[b]) < best {
                best = best.min(self.pair_distance(cd, a, b));
            }
        }
        best
    }

    /// Human-readable description of a hit.
    pub fn describe(&self, hit: &Hit) -> String {
        match hit {
            Hit::Pole(i) => format!("{}/pole", self.bodies.get(*i).map_or("(external backend)", |b| b.name.as_str())),
            Hit::SelfPair(a, b) => format!("{}/{}", self.bodies[*a].name, self.bodies[*b].name),
        }
    }
}
