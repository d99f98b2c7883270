//! Geometric collision residuals: capsule-capsule distance (thesis (7.1)) and point-pair
//! distances for the feet self-collision cost (thesis (6.3)).
//!
//! Both residuals only need the joint placements in `calc` and the world joint Jacobians
//! (`data.j`) in `calc_diff`, which every differential action model computes.

use super::{check_frame, Dependencies, Knot, Reference, ResidualCache, ResidualData, ResidualModel};
use crate::error::{check_vec, MpcError, Result};
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::{Data, FrameIndex, JointIndex, Model};

/// Calls `f(c, lin, ang)` for every velocity column `c` that moves `joint`, with the world
/// Jacobian column split into its linear part (at the world origin) and angular part.
#[inline]
pub(crate) fn for_each_support_column(model: &Model, pin: &Data, joint: JointIndex, mut f: impl FnMut(usize, Vec3, Vec3)) {
    if joint == 0 {
        return;
    }
    let j = &model.joints[joint];
    if j.nv() == 0 {
        return;
    }
    let mut col = Some(j.idx_v + j.nv() - 1);
    while let Some(c) = col {
        let s = &pin.j.as_slice()[6 * c..6 * c + 6];
        f(c, Vec3::new(s[0], s[1], s[2]), Vec3::new(s[3], s[4], s[5]));
        col = model.parents_from_row[c];
    }
}

/// Adds `scale * d(p)/dq` into row `row` of `rx`, for the world point `p` attached to `joint`,
/// projected on `n` (`n^T J_p`). Columns outside the joint's support are left untouched.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn add_point_jacobian_row(
    model: &Model,
    pin: &Data,
    joint: JointIndex,
    p: &Vec3,
    n: &Vec3,
    scale: f64,
    rx: &mut nalgebra::DMatrix<f64>,
    row: usize,
) {
    for_each_support_column(model, pin, joint, |c, lin, ang| {
        let v = lin + ang.cross(p);
        rx[(row, c)] += scale * n.dot(&v);
    });
}

/// Adds `scale * d(p)/dq` (3 rows starting at `row0`) for the world point `p` attached to `joint`.
#[inline]
pub(crate) fn add_point_jacobian(model: &Model, pin: &Data, joint: JointIndex, p: &Vec3, scale: f64, rx: &mut nalgebra::DMatrix<f64>, row0: usize) {
    for_each_support_column(model, pin, joint, |c, lin, ang| {
        let v = lin + ang.cross(p);
        for i in 0..3 {
            rx[(row0 + i, c)] += scale * v[i];
        }
    });
}

/// Where a capsule is attached.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CapsuleAnchor {
    /// Rigidly attached to a joint (its endpoints are expressed in the joint frame).
    Body(JointIndex),
    /// Fixed in the world (endpoints in world coordinates).
    World,
}

/// A capsule: the set of points within `radius` of the segment `[a, b]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// What the capsule is attached to.
    pub anchor: CapsuleAnchor,
    /// First endpoint of the axis (joint frame for a body capsule, world otherwise).
    pub a: Vec3,
    /// Second endpoint of the axis.
    pub b: Vec3,
    /// Radius (>= 0).
    pub radius: f64,
}

fn check_radius(r: f64) -> Result<()> {
    if r >= 0.0 && r.is_finite() {
        Ok(())
    } else {
        Err(MpcError::InvalidArgument(format!("a capsule radius must be finite and >= 0, got {r}")))
    }
}

fn check_point(what: &str, p: &Vec3) -> Result<()> {
    check_vec(what, p.as_slice(), 3)
}

impl Capsule {
    /// A capsule fixed in the world with axis `[a, b]`.
    pub fn fixed(a: [f64; 3], b: [f64; 3], radius: f64) -> Result<Self> {
        let (a, b) = (Vec3::from(a), Vec3::from(b));
        check_point("capsule endpoint a", &a)?;
        check_point("capsule endpoint b", &b)?;
        check_radius(radius)?;
        Ok(Self { anchor: CapsuleAnchor::World, a, b, radius })
    }

    /// The vertical pole of the thesis' obstacle experiments: axis from `(x, y, z_min)` to
    /// `(x, y, z_max)` in the world.
    pub fn vertical_pole(x: f64, y: f64, z_min: f64, z_max: f64, radius: f64) -> Result<Self> {
        if !(z_max >= z_min) {
            return Err(MpcError::InvalidArgument(format!("pole: z_max ({z_max}) must be >= z_min ({z_min})")));
        }
        Self::fixed([x, y, z_min], [x, y, z_max], radius)
    }

    /// A capsule on the body of `frame`, endpoints `a`, `b` given in the frame's coordinates.
    pub fn on_frame(model: &Model, frame: FrameIndex, a: [f64; 3], b: [f64; 3], radius: f64) -> Result<Self> {
        check_frame(model, frame)?;
        let (a, b) = (Vec3::from(a), Vec3::from(b));
        check_point("capsule endpoint a", &a)?;
        check_point("capsule endpoint b", &b)?;
        check_radius(radius)?;
        let f = &model.frames[frame];
        let (pa, pb) = (f.placement.act_point(&a), f.placement.act_point(&b));
        let anchor = if f.parent_joint > 0 { CapsuleAnchor::Body(f.parent_joint) } else { CapsuleAnchor::World };
        Ok(Self { anchor, a: pa, b: pb, radius })
    }

    /// A capsule whose axis joins the origins of two frames of the same body (e.g. the left
    /// forearm: `arm_left_4_joint` to `gripper_left_joint`). The frames must share their parent
    /// joint (the capsule must be rigid).
    pub fn between_frames(model: &Model, fa: FrameIndex, fb: FrameIndex, radius: f64) -> Result<Self> {
        check_frame(model, fa)?;
        check_frame(model, fb)?;
        check_radius(radius)?;
        let (a, b) = (&model.frames[fa], &model.frames[fb]);
        if a.parent_joint != b.parent_joint {
            return Err(MpcError::InvalidArgument(format!(
                "capsule between frames '{}' and '{}': they move with different joints ({} and {}), the capsule would not be rigid",
                a.name, b.name, model.names[a.parent_joint], model.names[b.parent_joint]
            )));
        }
        let anchor = if a.parent_joint > 0 { CapsuleAnchor::Body(a.parent_joint) } else { CapsuleAnchor::World };
        Ok(Self { anchor, a: a.placement.translation, b: b.placement.translation, radius })
    }

    /// World endpoints at the joint placements of `pin`.
    pub fn world_axis(&self, pin: &Data) -> (Vec3, Vec3) {
        match self.anchor {
            CapsuleAnchor::World => (self.a, self.b),
            CapsuleAnchor::Body(j) => (pin.o_mi[j].act_point(&self.a), pin.o_mi[j].act_point(&self.b)),
        }
    }

    fn joint(&self) -> JointIndex {
        match self.anchor {
            CapsuleAnchor::World => 0,
            CapsuleAnchor::Body(j) => j,
        }
    }

    fn check_model(&self, model: &Model, what: &str) -> Result<()> {
        if let CapsuleAnchor::Body(j) = self.anchor {
            if j == 0 || j >= model.njoints() {
                return Err(MpcError::InvalidArgument(format!("{what}: joint index {j} out of range (1..{})", model.njoints())));
            }
        }
        Ok(())
    }
}

/// Closest points of the segments `[p0, p1]` and `[q0, q1]`: parameters `(s, t)` in `[0, 1]`
/// such that `p0 + s (p1 - p0)` and `q0 + t (q1 - q0)` are closest; the scenario crate's one
/// segment-segment routine (`s = 0` for parallel segments, as in the anchor
/// `croc_reach6_collision.cpp`), which the planner's validity checks use too.
pub use memmo_scenario::geometry::segment_segment_params as closest_segment_params;

/// Closest points of two capsules' axes at the placements of `pin`: `(p1, p2)`, with
/// `|p1 - p2| - r1 - r2` the capsules' signed surface distance.
pub fn capsule_closest_points(c1: &Capsule, c2: &Capsule, pin: &Data) -> (Vec3, Vec3) {
    let (a0, a1) = c1.world_axis(pin);
    let (b0, b1) = c2.world_axis(pin);
    let (s, t) = closest_segment_params(&a0, &a1, &b0, &b1);
    (a0 + (a1 - a0) * s, b0 + (b1 - b0) * t)
}

/// Signed surface distance of two capsules (axis distance minus both radii) at the placements of
/// `pin` (after forward kinematics).
pub fn capsule_distance(c1: &Capsule, c2: &Capsule, pin: &Data) -> f64 {
    let (p1, p2) = capsule_closest_points(c1, c2, pin);
    (p1 - p2).norm() - c1.radius - c2.radius
}

/// `r = p1 - p2`, the vector between the closest points of two capsule axes (thesis (7.1), as the
/// "analytic" residual of the anchor `croc_reach6_collision.cpp` and Crocoddyl's
/// `ResidualModelPairCollision`).
///
/// `|r|` is the axis distance; use it with [`crate::Activation::NormBarrier`] of threshold
/// `d_min + r1 + r2` (see [`ResidualCapsulePair::barrier_threshold`]) to get
/// `0.5 (d - d_min)^2` when the surface distance `d` is below `d_min`.
///
/// Jacobian: the closest points are held fixed on their bodies,
/// `Rx = [J_p1 - J_p2, 0]` (world translation Jacobians of the body points). By the envelope
/// theorem this is the exact Jacobian of `|r|` (wherever the closest points are unique), and
/// Crocoddyl's choice for `r` itself.
///
/// The reference of the residual is capsule 2's axis `[a (3), b (3)]` in its anchor's frame, so a
/// fixed obstacle can be moved at run time.
#[derive(Debug)]
pub struct ResidualCapsulePair {
    c1: Capsule,
    c2_anchor: CapsuleAnchor,
    r2: f64,
    axis2: Reference,
}

impl ResidualCapsulePair {
    /// Distance between `c1` (on a body) and `c2` (on a body or fixed).
    pub fn new(model: &Model, c1: Capsule, c2: Capsule) -> Result<Self> {
        c1.check_model(model, "capsule 1")?;
        c2.check_model(model, "capsule 2")?;
        if c1.anchor == CapsuleAnchor::World && c2.anchor == CapsuleAnchor::World {
            return Err(MpcError::InvalidArgument("capsule pair: at least one capsule must be attached to a body".into()));
        }
        let mut axis = c2.a.as_slice().to_vec();
        axis.extend_from_slice(c2.b.as_slice());
        Ok(Self { c1, c2_anchor: c2.anchor, r2: c2.radius, axis2: Reference::new(axis) })
    }

    /// Capsule 1.
    pub fn capsule1(&self) -> Capsule {
        self.c1
    }

    /// Capsule 2 (with its current axis).
    pub fn capsule2(&self) -> Capsule {
        self.axis2.with(|v| Capsule { anchor: self.c2_anchor, a: Vec3::new(v[0], v[1], v[2]), b: Vec3::new(v[3], v[4], v[5]), radius: self.r2 })
    }

    /// The [`crate::Activation::NormBarrier`] threshold on `|r|` for a surface clearance `d_min`:
    /// `d_min + r1 + r2`.
    pub fn barrier_threshold(&self, d_min: f64) -> f64 {
        memmo_scenario::CollisionThreshold::Surface.alpha(d_min, self.c1.radius, self.r2)
    }

    /// Signed surface distance at the placements of `pin`.
    pub fn distance(&self, pin: &Data) -> f64 {
        capsule_distance(&self.c1, &self.capsule2(), pin)
    }
}

impl ResidualModel for ResidualCapsulePair {
    fn nr(&self) -> usize {
        3
    }
    fn kind(&self) -> &'static str {
        "capsule_pair"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn create_data(&self, model: &Model, nu: usize) -> ResidualData {
        ResidualData::new(3, model.nv, nu)
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let c2 = self.capsule2();
        let (p1, p2) = capsule_closest_points(&self.c1, &c2, k.pin);
        for i in 0..3 {
            d.r[i] = p1[i] - p2[i];
        }
        d.cache = ResidualCache::ClosestPoints(p1, p2);
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        d.rx.as_mut_slice().fill(0.0);
        let (p1, p2) = match d.cache {
            ResidualCache::ClosestPoints(p1, p2) => (p1, p2),
            _ => (Vec3::zeros(), Vec3::zeros()),
        };
        add_point_jacobian(k.model, k.pin, self.c1.joint(), &p1, 1.0, &mut d.rx, 0);
        if let CapsuleAnchor::Body(j) = self.c2_anchor {
            add_point_jacobian(k.model, k.pin, j, &p2, -1.0, &mut d.rx, 0);
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.axis2.set(reference, "capsule 2 axis [a, b]")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.axis2.get())
    }
}

/// A point attached to a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyPoint {
    /// Joint the point moves with (0 = fixed in the world).
    pub joint: JointIndex,
    /// Position in the joint frame.
    pub local: Vec3,
}

impl BodyPoint {
    /// The point `p` given in the coordinates of `frame`.
    pub fn on_frame(model: &Model, frame: FrameIndex, p: [f64; 3]) -> Result<Self> {
        check_frame(model, frame)?;
        let p = Vec3::from(p);
        check_point("body point", &p)?;
        let f = &model.frames[frame];
        Ok(Self { joint: f.parent_joint, local: f.placement.act_point(&p) })
    }

    /// World position at the placements of `pin`.
    pub fn world(&self, pin: &Data) -> Vec3 {
        if self.joint > 0 {
            pin.o_mi[self.joint].act_point(&self.local)
        } else {
            self.local
        }
    }
}

/// Distances between every point of a first set and every point of a second set,
/// `r_{i N2 + j} = |p_i - q_j|` (dimension `N1 N2`): the feet self-collision residual of thesis
/// (6.3) with the toe, centre and heel of each sole (`N1 = N2 = 3`, 9 pairs).
///
/// With [`crate::Activation::QuadraticBarrier`] on `[d_m, +inf)` each pair costs
/// `0.5 max(d_m - |p_i - q_j|, 0)^2`, the thesis' barrier `b` in Crocoddyl's 1/2 convention.
/// Jacobian: `n^T (J_p - J_q)` with `n = (p - q) / |p - q|` (exact; a zero row when two points
/// coincide).
#[derive(Debug)]
pub struct ResidualPointDistances {
    first: Vec<BodyPoint>,
    second: Vec<BodyPoint>,
}

impl ResidualPointDistances {
    /// All pairs between `first` and `second`.
    pub fn new(first: Vec<BodyPoint>, second: Vec<BodyPoint>) -> Result<Self> {
        if first.is_empty() || second.is_empty() {
            return Err(MpcError::InvalidArgument("point distances: both point sets must be non-empty".into()));
        }
        Ok(Self { first, second })
    }

    /// The thesis' feet collision points: toe `(+L, 0, 0)`, centre and heel `(-L, 0, 0)` of each
    /// sole frame (`half_length` L = 0.10 m for Talos).
    pub fn feet(model: &Model, left: FrameIndex, right: FrameIndex, half_length: f64) -> Result<Self> {
        if !(half_length >= 0.0 && half_length.is_finite()) {
            return Err(MpcError::InvalidArgument(format!("the foot half-length must be finite and >= 0, got {half_length}")));
        }
        let pts = |f: FrameIndex| -> Result<Vec<BodyPoint>> {
            [[half_length, 0.0, 0.0], [0.0, 0.0, 0.0], [-half_length, 0.0, 0.0]].iter().map(|p| BodyPoint::on_frame(model, f, *p)).collect()
        };
        Self::new(pts(left)?, pts(right)?)
    }

    /// The distances at the placements of `pin` (pair `(i, j)` at `i N2 + j`).
    pub fn distances(&self, pin: &Data) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.first.len() * self.second.len());
        for p in &self.first {
            let wp = p.world(pin);
            for q in &self.second {
                out.push((wp - q.world(pin)).norm());
            }
        }
        out
    }
}

impl ResidualModel for ResidualPointDistances {
    fn nr(&self) -> usize {
        self.first.len() * self.second.len()
    }
    fn kind(&self) -> &'static str {
        "point_distances"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let n2 = self.second.len();
        for (i, p) in self.first.iter().enumerate() {
            let wp = p.world(k.pin);
            for (j, q) in self.second.iter().enumerate() {
                d.r[i * n2 + j] = (wp - q.world(k.pin)).norm();
            }
        }
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        d.rx.as_mut_slice().fill(0.0);
        let n2 = self.second.len();
        for (i, p) in self.first.iter().enumerate() {
            let wp = p.world(k.pin);
            for (j, q) in self.second.iter().enumerate() {
                let wq = q.world(k.pin);
                let diff = wp - wq;
                let dist = diff.norm();
                if dist < 1e-12 {
                    continue;
                }
                let n = diff / dist;
                let row = i * n2 + j;
                add_point_jacobian_row(k.model, k.pin, p.joint, &wp, &n, 1.0, &mut d.rx, row);
                add_point_jacobian_row(k.model, k.pin, q.joint, &wq, &n, -1.0, &mut d.rx, row);
            }
        }
    }
}
