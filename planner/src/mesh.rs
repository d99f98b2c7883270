//! STL meshes and conservative capsule fitting.
//!
//! [`fit_capsule`] returns a capsule that contains every given point (so, being convex, the
//! convex hull of a mesh): a capsule that does not touch an obstacle guarantees that the mesh
//! does not either. The axis is chosen among the principal axes and the frame axes, the
//! cross-section centre is the minimum enclosing circle of the projected points, and the radius
//! is scanned to minimise the volume.

use crate::error::{PlannerError, Result};
use crate::geometry::Capsule;
use memmo_dynamics::spatial::{Mat3, Vec3};
use std::path::Path;

/// A triangle mesh read from an STL file (binary or ASCII), scaled componentwise by `scale`,
/// with coincident vertices welded (to 1e-7 m): what Coal's BVH is built from.
pub fn read_stl_mesh(path: &Path, scale: Vec3) -> Result<(Vec<Vec3>, Vec<[u32; 3]>)> {
    let soup = read_stl_soup(path)?;
    if soup.is_empty() {
        return Err(PlannerError::Geometry(format!("{}: no triangles", path.display())));
    }
    let mut pts: Vec<Vec3> = soup.iter().map(|p| p.component_mul(&scale)).collect();
    if pts.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(PlannerError::Geometry(format!("{}: non-finite vertex", path.display())));
    }
    let mut index = std::collections::HashMap::with_capacity(pts.len());
    let mut verts = Vec::new();
    let ids: Vec<u32> = pts
        .drain(..)
        .map(|p| {
            *index.entry(weld_key(&p)).or_insert_with(|| {
                verts.push(p);
                (verts.len() - 1) as u32
            })
        })
        .collect();
    let tris = ids.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]).collect();
    Ok((verts, tris))
}

/// Vertices of an STL file (binary or ASCII), scaled componentwise by `scale`, deduplicated.
pub fn read_stl_vertices(path: &Path, scale: Vec3) -> Result<Vec<Vec3>> {
    let mut pts = read_stl_soup(path)?;
    if pts.is_empty() {
        return Err(PlannerError::Geometry(format!("{}: no vertices", path.display())));
    }
    for p in pts.iter_mut() {
        *p = p.component_mul(&scale);
    }
    if pts.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(PlannerError::Geometry(format!("{}: non-finite vertex", path.display())));
    }
    dedup(&mut pts);
    Ok(pts)
}

/// The triangles' corners in file order (three per triangle).
fn read_stl_soup(path: &Path) -> Result<Vec<Vec3>> {
    let bytes = std::fs::read(path).map_err(|e| PlannerError::Io(format!("{}: {e}", path.display())))?;
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if 84 + 50 * n == bytes.len() {
            let mut v = Vec::with_capacity(3 * n);
            for t in 0..n {
                let base = 84 + 50 * t + 12;
                for k in 0..3 {
                    let o = base + 12 * k;
                    let f = |i: usize| f32::from_le_bytes([bytes[o + i], bytes[o + i + 1], bytes[o + i + 2], bytes[o + i + 3]]) as f64;
                    v.push(Vec3::new(f(0), f(4), f(8)));
                }
            }
            return Ok(v);
        }
    }
    read_ascii(&bytes, path)
}

fn read_ascii(bytes: &[u8], path: &Path) -> Result<Vec<Vec3>> {
    let text = String::from_utf8_lossy(bytes);
    if !text.trim_start().starts_with("solid") {
        return Err(PlannerError::Geometry(format!("{}: not an STL file", path.display())));
    }
    let mut v = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        if it.next() == Some("vertex") {
            let c: Vec<f64> = it.filter_map(|s| s.parse().ok()).collect();
            if c.len() != 3 {
                return Err(PlannerError::Geometry(format!("{}: bad vertex line '{line}'", path.display())));
            }
            v.push(Vec3::new(c[0], c[1], c[2]));
        }
    }
    if v.len() % 3 != 0 {
        return Err(PlannerError::Geometry(format!("{}: {} vertices do not make whole triangles", path.display(), v.len())));
    }
    Ok(v)
}

fn weld_key(p: &Vec3) -> [i64; 3] {
    [(p.x * 1e7).round() as i64, (p.y * 1e7).round() as i64, (p.z * 1e7).round() as i64]
}

fn dedup(pts: &mut Vec<Vec3>) {
    let mut keyed: Vec<([i64; 3], Vec3)> = pts.iter().map(|p| (weld_key(p), *p)).collect();
    keyed.sort_by_key(|a| a.0);
    keyed.dedup_by(|a, b| a.0 == b.0);
    *pts = keyed.into_iter().map(|(_, p)| p).collect();
}

/// Distance from `p` to the triangle `(a, b, c)` (closest point by Voronoi regions, as in
/// Ericson's *Real-Time Collision Detection*, 5.1.5).
pub fn point_triangle_distance(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> f64 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return (p - (a + ab * (d1 / (d1 - d3)))).norm();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return (p - (a + ac * (d2 / (d2 - d6)))).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm()
}

/// The distance from `p` to the mesh's surface, and whether `p` is inside it: the generalised
/// winding number (the triangles' solid angles over 4 pi, by Van Oosterom and Strackee's
/// formula) is about 1 inside a closed mesh and 0 outside; above 1/2 counts as inside.
pub fn point_mesh_depth(p: &Vec3, vertices: &[Vec3], triangles: &[[u32; 3]]) -> (f64, bool) {
    let mut dist = f64::INFINITY;
    let mut omega = 0.0;
    for t in triangles {
        let (a, b, c) = (&vertices[t[0] as usize], &vertices[t[1] as usize], &vertices[t[2] as usize]);
        dist = dist.min(point_triangle_distance(p, a, b, c));
        let (x, y, z) = (a - p, b - p, c - p);
        let (lx, ly, lz) = (x.norm(), y.norm(), z.norm());
        let num = x.dot(&y.cross(&z));
        let den = lx * ly * lz + x.dot(&y) * lz + y.dot(&z) * lx + z.dot(&x) * ly;
        omega += 2.0 * num.atan2(den);
    }
    (dist, (omega / (4.0 * std::f64::consts::PI)).abs() > 0.5)
}

/// Points on the surface of a cylinder (axis z, centred) that a capsule must contain: the two
/// rim circles, sampled on a circumscribed polygon so the fit stays conservative.
pub fn cylinder_points(radius: f64, length: f64) -> Vec<Vec3> {
    let n = 48;
    let rr = radius / (std::f64::consts::PI / n as f64).cos();
    let mut v = Vec::with_capacity(2 * n);
    for k in 0..n {
        let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        for s in [-0.5, 0.5] {
            v.push(Vec3::new(rr * a.cos(), rr * a.sin(), s * length));
        }
    }
    v
}

/// The 8 corners of a centred box of the given full sizes.
pub fn box_points(size: Vec3) -> Vec<Vec3> {
    let h = size * 0.5;
    let mut v = Vec::with_capacity(8);
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                v.push(Vec3::new(sx * h.x, sy * h.y, sz * h.z));
            }
        }
    }
    v
}

/// Minimum enclosing circle of 2-D points (Welzl's algorithm, iterative, deterministic order
/// shuffle). Returns (centre, radius).
pub fn min_enclosing_circle(pts: &[(f64, f64)]) -> ((f64, f64), f64) {
    if pts.is_empty() {
        return ((0.0, 0.0), 0.0);
    }
    // deterministic pseudo-random permutation (xorshift) for expected linear time
    let mut p: Vec<(f64, f64)> = pts.to_vec();
    let mut s: u64 = 0x9E3779B97F4A7C15;
    for i in (1..p.len()).rev() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let j = (s % (i as u64 + 1)) as usize;
        p.swap(i, j);
    }
    let d = |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    let c2 = |a: (f64, f64), b: (f64, f64)| (((a.0 + b.0) * 0.5, (a.1 + b.1) * 0.5), d(a, b) * 0.5);
    let c3 = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
        let (ax, ay, bx, by, cx, cy) = (a.0, a.1, b.0, b.1, c.0, c.1);
        let den = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by));
        if den.abs() < 1e-18 {
            let cands = [c2(a, b), c2(a, c), c2(b, c)];
            return cands.into_iter().fold(((0.0, 0.0), -1.0), |best, x| if x.1 > best.1 { x } else { best });
        }
        let (a2, b2, c2_) = (ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy);
        let ux = (a2 * (by - cy) + b2 * (cy - ay) + c2_ * (ay - by)) / den;
        let uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2_ * (bx - ax)) / den;
        ((ux, uy), d((ux, uy), a))
    };
    let eps = 1e-12;
    let (mut c, mut r) = (p[0], 0.0);
    for i in 0..p.len() {
        if d(p[i], c) > r + eps {
            c = p[i];
            r = 0.0;
            for j in 0..i {
                if d(p[j], c) > r + eps {
                    (c, r) = c2(p[i], p[j]);
                    for k in 0..j {
                        if d(p[k], c) > r + eps {
                            (c, r) = c3(p[i], p[j], p[k]);
                        }
                    }
                }
            }
        }
    }
    // make it exactly enclosing (floating point)
    let rmax = p.iter().map(|&q| d(q, c)).fold(0.0, f64::max);
    (c, rmax.max(r))
}

fn principal_axes(pts: &[Vec3]) -> Mat3 {
    let n = pts.len() as f64;
    let c: Vec3 = pts.iter().sum::<Vec3>() / n;
    let mut cov = Mat3::zeros();
    for p in pts {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(cov / n);
    eig.eigenvectors
}

fn fit_along(pts: &[Vec3], axis: &Vec3) -> Option<Capsule> {
    let a = axis.normalize();
    let helper = if a.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    let u = a.cross(&helper).normalize();
    let w = a.cross(&u);
    let proj: Vec<(f64, f64)> = pts.iter().map(|p| (p.dot(&u), p.dot(&w))).collect();
    let ((cu, cw), r0) = min_enclosing_circle(&proj);
    let t: Vec<f64> = pts.iter().map(|p| p.dot(&a)).collect();
    let rho: Vec<f64> = proj.iter().map(|&(x, y)| ((x - cu).powi(2) + (y - cw).powi(2)).sqrt()).collect();
    let base = u * cu + w * cw;
    let mut best: Option<(f64, Capsule)> = None;
    let steps = 80;
    for k in 0..=steps {
        let r = r0 * (1.0 + 1e-9) + 1e-9 + 0.12 * k as f64 / steps as f64;
        let mut t_hi = f64::NEG_INFINITY; // the segment must reach at least here (top end)
        let mut t_lo = f64::INFINITY; // and start at most here (bottom end)
        for i in 0..t.len() {
            let h = (r * r - rho[i] * rho[i]).max(0.0).sqrt();
            t_hi = t_hi.max(t[i] - h);
            t_lo = t_lo.min(t[i] + h);
        }
        let (t0, t1) = if t_lo <= t_hi {
            (t_lo, t_hi)
        } else {
            // a sphere suffices: any centre in [t_hi, t_lo]
            let m = 0.5 * (t_lo + t_hi);
            (m, m)
        };
        let cap = Capsule::new(base + a * t0, base + a * t1, r);
        let vol = cap.volume();
        if best.as_ref().is_none_or(|(bv, _)| vol < *bv) {
            best = Some((vol, cap));
        }
    }
    best.map(|(_, c)| c)
}

/// The smallest-volume capsule (over a set of candidate axes) that contains every point.
pub fn fit_capsule(pts: &[Vec3]) -> Result<Capsule> {
    if pts.is_empty() {
        return Err(PlannerError::Geometry("cannot fit a capsule to no points".into()));
    }
    let pa = principal_axes(pts);
    let mut axes: Vec<Vec3> = (0..3).map(|i| pa.column(i).into_owned()).collect();
    axes.extend([Vec3::x(), Vec3::y(), Vec3::z()]);
    let mut best: Option<Capsule> = None;
    for ax in axes {
        if ax.norm() < 0.5 {
            continue;
        }
        if let Some(c) = fit_along(pts, &ax) {
            if best.as_ref().is_none_or(|b| c.volume() < b.volume()) {
                best = Some(c);
            }
        }
    }
    let mut cap = best.ok_or_else(|| PlannerError::Geometry("capsule fit failed".into()))?;
    // guarantee containment (floating point): grow the radius to the worst point
    let worst = pts.iter().map(|p| crate::geometry::point_segment_distance_sq(p, &cap.a, &cap.b).sqrt()).fold(0.0, f64::max);
    cap.radius = cap.radius.max(worst) + 1e-7;
    Ok(cap)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_to_mesh_depth_and_side_on_a_cube() {
        // a unit cube centred at the origin, 12 outward triangles
        let v: Vec<Vec3> = (0..8).map(|i| Vec3::new((i & 1) as f64 - 0.5, ((i >> 1) & 1) as f64 - 0.5, ((i >> 2) & 1) as f64 - 0.5)).collect();
        let t = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]];
        for (p, d, inside) in [
            (Vec3::zeros(), 0.5, true),
            (Vec3::new(0.3, 0.1, -0.2), 0.2, true),
            (Vec3::new(1.5, 0.0, 0.0), 1.0, false),
            (Vec3::new(1.5, 1.5, 0.0), 2.0f64.sqrt(), false),
            (Vec3::new(0.5, 0.5, 1.5), 1.0, false),
        ] {
            let (dd, ii) = point_mesh_depth(&p, &v, &t);
            assert!((dd - d).abs() < 1e-12 && ii == inside, "{p:?}: {dd} {ii}");
        }
        // the winding number does not depend on the triangles' orientation
        let flipped: Vec<[u32; 3]> = t.iter().map(|t| [t[0], t[2], t[1]]).collect();
        assert!(point_mesh_depth(&Vec3::zeros(), &v, &flipped).1);
    }

    #[test]
    fn circle() {
        let pts = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (0.2, 0.3)];
        let ((x, y), r) = min_enclosing_circle(&pts);
        assert!(x.abs() < 1e-12 && y.abs() < 1e-12 && (r - 1.0).abs() < 1e-12);
    }

    #[test]
    fn capsule_contains_cylinder_and_box() {
        let pts = cylinder_points(0.05, 0.4);
        let c = fit_capsule(&pts).unwrap();
        assert!(pts.iter().all(|p| c.contains(p, 1e-9)));
        assert!(c.radius < 0.06 && c.length() < 0.4 + 1e-6, "{c:?}");
        let b = box_points(Vec3::new(0.1, 0.2, 0.5));
        let c = fit_capsule(&b).unwrap();
        assert!(b.iter().all(|p| c.contains(p, 1e-9)));
    }
}
