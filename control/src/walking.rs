//! What a walking run measures on the plant (thesis Sec. 5.3, Figs. 5.4-5.8 and 5.13), and its
//! summary.
//!
//! At every plant step: the centre of mass, each sole's position, yaw, contact force and centre
//! of pressure (from MuJoCo's contact points and forces), and the schedule's reference feet and
//! planned contacts at that time. A foot is *in contact* when its normal force exceeds 2 % of the
//! robot's weight.
//!
//! * `cop_inside_fraction`: over the steps with a foot in contact, the fraction whose CoP (both
//!   soles' contact points weighted by their normal forces) lies at least 5 mm inside the convex
//!   hull of the 20 x 10 cm soles in contact. MuJoCo's contact points are the corners of a flat
//!   sole, so a CoP on the hull's edge means the foot is tilting about that edge.
//! * `friction_cone_violation_fraction`: over the (step, foot in contact) samples, the fraction
//!   whose tangential force exceeds `mu` times the normal one, `mu` the OCP's cone (0.7; the
//!   plant's friction is 1).
//! * `max_foot_slip_m`: the largest horizontal drift of a sole from where it touched down, while
//!   it stays in contact.
//! * `steps_completed`: footsteps, in order, whose foot is in contact within 5 cm (horizontal)
//!   and 2 cm (vertical) of its planned placement at the end of the double support that follows
//!   its landing (trajectory-free walking plans no placement: in contact then).
//! * `com_final_error_m`: horizontal distance of the final CoM from the middle of the final feet
//!   (trajectory-free walking: from its CoM goal).

use crate::error::Result;
use crate::plant::{MujocoPlant, SoleContact};
use crate::scenario::Walking;
use serde::Serialize;

/// Contact threshold on a sole's normal force, as a fraction of the weight.
pub const CONTACT_FRACTION: f64 = 0.02;
/// Margin of the CoP inside the support polygon (m).
pub const COP_MARGIN: f64 = 0.005;
/// Placement tolerance of a completed step (horizontal, vertical; m).
pub const STEP_TOLERANCE: [f64; 2] = [0.05, 0.02];

/// Per plant step measurements of a walking run (see the module doc).
#[derive(Clone, Debug, Default)]
pub struct WalkRecord {
    /// Centre of mass.
    pub com: Vec<[f64; 3]>,
    /// Sole positions, left then right.
    pub feet: Vec<[f64; 6]>,
    /// Sole yaw angles (left, right).
    pub yaw: Vec<[f64; 2]>,
    /// Contact force on each sole (world), left then right.
    pub force: Vec<[f64; 6]>,
    /// Each sole's centre of pressure (NaN without contact), left then right.
    pub cop: Vec<[f64; 6]>,
    /// The schedule's reference sole positions at that time (the swing foot's Bezier), left then
    /// right.
    pub reference: Vec<[f64; 6]>,
    /// Contacts the schedule plans at that time.
    pub planned: Vec<[bool; 2]>,
    /// Per MPC cycle (in the order of the record's cycles): the normal forces the MPC predicts at
    /// knot 0 (N, sole frame; NaN for an inactive contact).
    pub predicted_fz: Vec<[f64; 2]>,
    /// Per MPC cycle: the timeline knot of the problem's knot 0.
    pub first_knot: Vec<u64>,
}

/// The walking keys of a run's summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct WalkSummary {
    /// Footsteps completed in order.
    pub steps_completed: usize,
    /// Footsteps of the schedule.
    pub steps_planned: usize,
    /// See the module doc.
    pub cop_inside_fraction: f64,
    /// See the module doc.
    pub friction_cone_violation_fraction: f64,
    /// See the module doc.
    pub max_foot_slip_m: f64,
    /// See the module doc.
    pub com_final_error_m: f64,
    /// Distance walked by the CoM (horizontal, m).
    pub com_travel_m: f64,
}

/// What the plant side reads at each step of a walking run.
pub(crate) struct WalkProbe {
    soles: [i32; 2],
    contacts: [SoleContact; 2],
}

impl WalkProbe {
    pub(crate) fn new(plant: &MujocoPlant, walking: &Walking) -> Result<Self> {
        Ok(Self { soles: [plant.body_id(&walking.feet[0])?, plant.body_id(&walking.feet[1])?], contacts: [SoleContact::default(); 2] })
    }

    /// Records the plant's state after a step taken at time `t`.
    pub(crate) fn measure(&mut self, plant: &MujocoPlant, walking: &Walking, t: f64, rec: &mut WalkRecord) {
        plant.sole_contacts(&mut self.contacts);
        rec.com.push(plant.center_of_mass());
        let (a, b) = (plant.body_position(self.soles[0]), plant.body_position(self.soles[1]));
        rec.feet.push([a[0], a[1], a[2], b[0], b[1], b[2]]);
        let yaw = |r: [f64; 9]| r[3].atan2(r[0]);
        rec.yaw.push([yaw(plant.body_rotation(self.soles[0])), yaw(plant.body_rotation(self.soles[1]))]);
        let (f, g) = (self.contacts[0].force, self.contacts[1].force);
        rec.force.push([f[0], f[1], f[2], g[0], g[1], g[2]]);
        let (c, d) = (self.contacts[0].cop, self.contacts[1].cop);
        rec.cop.push([c[0], c[1], c[2], d[0], d[1], d[2]]);
        let info = walking.schedule.knot((t / walking.dt + 1e-9).floor().max(0.0) as usize);
        let (r0, r1) = (info.references[0].translation, info.references[1].translation);
        rec.reference.push([r0.x, r0.y, r0.z, r1.x, r1.y, r1.z]);
        rec.planned.push(info.contacts);
    }
}

/// The corners of a 2 L x 2 W sole at `(x, y)` with yaw `psi`.
fn sole_corners(x: f64, y: f64, psi: f64, half: [f64; 2]) -> [[f64; 2]; 4] {
    let (s, c) = psi.sin_cos();
    let mut out = [[0.0; 2]; 4];
    for (k, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].iter().enumerate() {
        let (dx, dy) = (sx * half[0], sy * half[1]);
        out[k] = [x + c * dx - s * dy, y + s * dx + c * dy];
    }
    out
}

/// Convex hull (counter-clockwise, Andrew's monotone chain) of at most 8 points.
fn hull(points: &mut [[f64; 2]], out: &mut Vec<[f64; 2]>) {
    out.clear();
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    for &p in points.iter() {
        while out.len() >= 2 && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
            out.pop();
        }
        out.push(p);
    }
    let lower = out.len() + 1;
    for &p in points.iter().rev().skip(1) {
        while out.len() >= lower && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
            out.pop();
        }
        out.push(p);
    }
    out.pop();
}

/// Signed distance of `p` inside a counter-clockwise convex polygon (negative outside).
fn inside_distance(poly: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = poly.len();
    let mut d = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len = (ex * ex + ey * ey).sqrt();
        if len > 0.0 {
            d = d.min((ex * (p[1] - a[1]) - ey * (p[0] - a[0])) / len);
        }
    }
    d
}

/// The walking summary of a record (`weight` = m g, `mu` the OCP's friction coefficient, `half`
/// the sole's half length and width, `dt` the plant step).
pub fn summarize_walk(walking: &Walking, rec: &WalkRecord, weight: f64, mu: f64, half: [f64; 2], dt: f64) -> WalkSummary {
    let n = rec.com.len();
    let threshold = CONTACT_FRACTION * weight;
    let mut inside = 0usize;
    let mut stance = 0usize;
    let mut samples = 0usize;
    let mut violations = 0usize;
    let mut slip: f64 = 0.0;
    let mut anchor: [Option<[f64; 2]>; 2] = [None, None];
    let mut pts = Vec::with_capacity(8);
    let mut poly = Vec::with_capacity(8);
    for k in 0..n {
        let f = &rec.force[k];
        let feet = &rec.feet[k];
        let mut fz_sum = 0.0;
        let mut cop = [0.0; 2];
        pts.clear();
        for i in 0..2 {
            let fz = f[3 * i + 2];
            let on = fz > threshold;
            let p = [feet[3 * i], feet[3 * i + 1]];
            if !on {
                anchor[i] = None;
                continue;
            }
            match anchor[i] {
                None => anchor[i] = Some(p),
                Some(a) => slip = slip.max(((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2)).sqrt()),
            }
            samples += 1;
            if (f[3 * i].powi(2) + f[3 * i + 1].powi(2)).sqrt() > mu * fz {
                violations += 1;
            }
            let c = &rec.cop[k];
            if c[3 * i].is_finite() {
                cop[0] += fz * c[3 * i];
                cop[1] += fz * c[3 * i + 1];
                fz_sum += fz;
            }
            pts.extend_from_slice(&sole_corners(p[0], p[1], rec.yaw[k][i], half));
        }
        if !pts.is_empty() && fz_sum > 0.0 {
            stance += 1;
            hull(&mut pts, &mut poly);
            if inside_distance(&poly, [cop[0] / fz_sum, cop[1] / fz_sum]) >= COP_MARGIN {
                inside += 1;
            }
        }
    }
    let s = &walking.schedule;
    let planned = s.n_steps().unwrap_or(0);
    let period = s.n_double + s.n_single;
    let mut completed = 0;
    for j in 0..planned {
        let check_knot = s.n_initial + (j + 1) * period + s.n_double;
        let k = ((check_knot as f64 * walking.dt) / dt).round() as usize;
        let Ok(step) = s.footstep(j) else { break };
        if k >= n {
            break;
        }
        let i = step.foot.index();
        let (p, target) = (&rec.feet[k], step.placement.translation);
        let horizontal = ((p[3 * i] - target.x).powi(2) + (p[3 * i + 1] - target.y).powi(2)).sqrt();
        let vertical = (p[3 * i + 2] - target.z).abs();
        let placed = !walking.placements_planned || (horizontal < STEP_TOLERANCE[0] && vertical < STEP_TOLERANCE[1]);
        if rec.force[k][3 * i + 2] > threshold && placed {
            completed += 1;
        } else {
            break;
        }
    }
    let end = s.knot(s.n_initial + planned * period + s.n_double);
    let mid = match walking.com_goal {
        Some(g) => memmo_dynamics::spatial::Vec3::new(g[0], g[1], 0.0),
        None => 0.5 * (end.feet[0].translation + end.feet[1].translation),
    };
    let (com_err, travel) = match (rec.com.first(), rec.com.last()) {
        (Some(a), Some(c)) => (((c[0] - mid.x).powi(2) + (c[1] - mid.y).powi(2)).sqrt(), ((c[0] - a[0]).powi(2) + (c[1] - a[1]).powi(2)).sqrt()),
        _ => (f64::NAN, 0.0),
    };
    WalkSummary {
        steps_completed: completed,
        steps_planned: planned,
        cop_inside_fraction: if stance > 0 { inside as f64 / stance as f64 } else { f64::NAN },
        friction_cone_violation_fraction: if samples > 0 { violations as f64 / samples as f64 } else { f64::NAN },
        max_foot_slip_m: slip,
        com_final_error_m: com_err,
        com_travel_m: travel,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_and_inside_distance() {
        let mut pts: Vec<[f64; 2]> = sole_corners(0.0, 0.1, 0.0, [0.1, 0.05]).to_vec();
        pts.extend_from_slice(&sole_corners(0.0, -0.1, 0.0, [0.1, 0.05]));
        let mut poly = Vec::new();
        hull(&mut pts, &mut poly);
        assert_eq!(poly.len(), 4);
        assert!((inside_distance(&poly, [0.0, 0.0]) - 0.1).abs() < 1e-12);
        assert!((inside_distance(&poly, [0.095, 0.0]) - 0.005).abs() < 1e-12);
        assert!(inside_distance(&poly, [0.2, 0.0]) < 0.0);
        let r = sole_corners(1.0, 2.0, std::f64::consts::FRAC_PI_2, [0.1, 0.05]);
        assert!((r[0][0] - 0.95).abs() < 1e-12 && (r[0][1] - 2.1).abs() < 1e-12);
    }
}
