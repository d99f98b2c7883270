//! Capsules and exact segment-segment distances (the hot path of every validity check).
//!
//! A capsule is the set of points within `radius` of a segment `[a, b]`; the distance between
//! two capsules is the segment-segment distance minus both radii (negative when they overlap).
//! The segment-segment routine follows Ericson, *Real-Time Collision Detection*, 5.1.9, with
//! the degenerate cases (points, parallel segments) handled explicitly. The planner's test suite
//! checks it against Coal's capsule-capsule distance on random pairs, and the OCP's collision
//! residual against Crocoddyl's anchor.

use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::SE3;

/// A capsule: a segment `[a, b]` swept by a sphere of radius `radius`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// First end of the core segment.
    pub a: Vec3,
    /// Second end of the core segment.
    pub b: Vec3,
    /// Radius.
    pub radius: f64,
}

impl Capsule {
    /// A capsule from its segment and radius.
    pub fn new(a: Vec3, b: Vec3, radius: f64) -> Self {
        Self { a, b, radius }
    }

    /// The capsule moved by `m`.
    #[inline]
    pub fn transformed(&self, m: &SE3) -> Capsule {
        Capsule { a: m.act_point(&self.a), b: m.act_point(&self.b), radius: self.radius }
    }

    /// Length of the core segment.
    pub fn length(&self) -> f64 {
        (self.b - self.a).norm()
    }

    /// Centre of the core segment.
    pub fn center(&self) -> Vec3 {
        0.5 * (self.a + self.b)
    }

    /// Radius of the smallest sphere around [`Capsule::center`] that contains the capsule.
    pub fn bounding_radius(&self) -> f64 {
        0.5 * self.length() + self.radius
    }

    /// Volume.
    pub fn volume(&self) -> f64 {
        let r = self.radius;
        std::f64::consts::PI * r * r * (self.length() + 4.0 / 3.0 * r)
    }

    /// True when the point lies inside (or on) the capsule, within `tol`.
    pub fn contains(&self, p: &Vec3, tol: f64) -> bool {
        point_segment_distance_sq(p, &self.a, &self.b).sqrt() <= self.radius + tol
    }
}

/// Below this squared length a segment is a point, and below `EPS * a * e` the two segments are
/// parallel (then `s = 0`, as Crocoddyl's anchor `croc_reach6_collision.cpp` takes it).
const EPS: f64 = 1e-12;

/// Closest points of the segments `[p1, q1]` and `[p2, q2]`: parameters `(s, t)` in `[0, 1]`
/// such that `p1 + s (q1 - p1)` and `p2 + t (q2 - p2)` are closest (Ericson 5.1.9). This is the
/// one segment-segment routine of memmo: the planner's validity checks and the OCP's collision
/// residual both call it, so they cannot disagree on geometry.
#[inline]
pub fn segment_segment_params(p1: &Vec3, q1: &Vec3, p2: &Vec3, q2: &Vec3) -> (f64, f64) {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    if a <= EPS && e <= EPS {
        return (0.0, 0.0);
    }
    if a <= EPS {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(&r);
    if e <= EPS {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    // Parallel (or nearly): any s works; take 0 and let the clamping below fix t.
    let mut s = if denom > EPS * a * e { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

/// [`segment_segment_params`] and the squared distance of the closest points: `(s, t, d2)`.
#[inline]
pub fn segment_segment_closest(p1: &Vec3, q1: &Vec3, p2: &Vec3, q2: &Vec3) -> (f64, f64, f64) {
    let (s, t) = segment_segment_params(p1, q1, p2, q2);
    let dd = (p1 + (q1 - p1) * s) - (p2 + (q2 - p2) * t);
    (s, t, dd.dot(&dd))
}

/// Squared distance from a point to a segment.
#[inline]
pub fn point_segment_distance_sq(p: &Vec3, a: &Vec3, b: &Vec3) -> f64 {
    let ab = b - a;
    let l2 = ab.dot(&ab);
    let t = if l2 > 0.0 { ((p - a).dot(&ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
    let d = p - (a + ab * t);
    d.dot(&d)
}

/// Signed distance between two capsules (negative when they overlap).
#[inline]
pub fn capsule_distance(c1: &Capsule, c2: &Capsule) -> f64 {
    let (_, _, d2) = segment_segment_closest(&c1.a, &c1.b, &c2.a, &c2.b);
    d2.sqrt() - c1.radius - c2.radius
}

/// Signed distance and the closest points on the two capsule surfaces (on the core segments
/// when they overlap).
pub fn capsule_distance_points(c1: &Capsule, c2: &Capsule) -> (f64, Vec3, Vec3) {
    let (s, t, d2) = segment_segment_closest(&c1.a, &c1.b, &c2.a, &c2.b);
    let x1 = c1.a + (c1.b - c1.a) * s;
    let x2 = c2.a + (c2.b - c2.a) * t;
    let d = d2.sqrt();
    if d > 1e-12 {
        let n = (x2 - x1) / d;
        (d - c1.radius - c2.radius, x1 + n * c1.radius, x2 - n * c2.radius)
    } else {
        (d - c1.radius - c2.radius, x1, x2)
    }
}

/// True when the two capsules are closer than `margin` (i.e. overlap once inflated by it).
#[inline]
pub fn capsules_within(c1: &Capsule, c2: &Capsule, margin: f64) -> bool {
    let (_, _, d2) = segment_segment_closest(&c1.a, &c1.b, &c2.a, &c2.b);
    let r = c1.radius + c2.radius + margin;
    d2 < r * r
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute(p1: &Vec3, q1: &Vec3, p2: &Vec3, q2: &Vec3) -> f64 {
        // dense sampling + local refinement on the convex function (s, t) -> |x1 - x2|^2
        let n = 200;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            let s = i as f64 / n as f64;
            let x = p1 + (q1 - p1) * s;
            best = best.min(point_segment_distance_sq(&x, p2, q2));
        }
        for j in 0..=n {
            let t = j as f64 / n as f64;
            let x = p2 + (q2 - p2) * t;
            best = best.min(point_segment_distance_sq(&x, p1, q1));
        }
        best
    }

    #[test]
    fn segment_distance_matches_sampling() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut v = || Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        for k in 0..2000 {
            let (p1, q1, p2) = (v(), v(), v());
            let mut q2 = v();
            if k % 7 == 0 {
                q2 = p2 + (q1 - p1) * 0.7; // parallel
            }
            if k % 11 == 0 {
                q2 = p2; // point
            }
            let (s, t, d2) = segment_segment_closest(&p1, &q1, &p2, &q2);
            assert!((0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t));
            let b = brute(&p1, &q1, &p2, &q2);
            // the exact minimum is never above the sampled one, and the sampled one is close
            assert!(d2 <= b + 1e-12, "{d2} > {b}");
            assert!(b.sqrt() - d2.sqrt() < 2e-2, "{} vs {}", d2.sqrt(), b.sqrt());
        }
    }

    #[test]
    fn capsule_basics() {
        let c1 = Capsule::new(Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), 0.1);
        let c2 = Capsule::new(Vec3::new(0.5, 1.0, -1.0), Vec3::new(0.5, 1.0, 1.0), 0.2);
        assert!((capsule_distance(&c1, &c2) - 0.7).abs() < 1e-12);
        let (d, x1, x2) = capsule_distance_points(&c1, &c2);
        assert!((d - 0.7).abs() < 1e-12);
        assert!((x1 - Vec3::new(0.5, 0.1, 0.0)).norm() < 1e-12);
        assert!((x2 - Vec3::new(0.5, 0.8, 0.0)).norm() < 1e-12);
        assert!(capsules_within(&c1, &c2, 0.71) && !capsules_within(&c1, &c2, 0.69));
        assert!(c1.contains(&Vec3::new(1.05, 0.0, 0.0), 0.0));
        assert!(!c1.contains(&Vec3::new(1.15, 0.0, 0.0), 0.0));
    }
}
