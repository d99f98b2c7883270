//! Targets that no plan can reach, known before planning: a hand target inside the pole or
//! inside a body of the robot that no joint moves. Such tasks are recorded as rejected
//! (`rejected:inside_pole`, `rejected:inside_body`) without calling the planner.
//!
//! The test is a necessary condition of validity, never a guess: a capsule `b` rigidly
//! attached to the hand's joint, whose core segment passes at `d_b` from the hand point,
//! lies at most `dist(hand, X) + d_b` from any set `X`; so when
//! `dist(hand, axis of X) < r_X + r_b + margin - d_b`, every configuration that puts the hand
//! on the target collides with `X` (the planner's check is `distance < margin`). The pole and
//! the fixed bodies (fixed base only: with a free flyer every body moves) are such sets; the
//! bodies checked are the pairs the planner checks (the pole bodies, the self pairs).
//!
//! With the mesh (or hull) collision model a hand mesh is bounded by the hand point's place
//! relative to its surface (`CollisionBody::reach_bound`): outside at `e`, the mesh reaches
//! `e` from it (`r_b = 0, d_b = e`); inside at depth `δ`, the pole's axis passing within
//! `r_X + margin + δ` of the hand point comes within `r_X + margin` of the surface, or crosses
//! it (`r_b = δ, d_b = 0`; the pole is far longer than a hand). A fixed body is a set `X` only
//! when its geometry is its capsule: Coal reports a mesh inside another mesh as no collision,
//! so a target inside a fixed mesh is left to the planner's own checks.

use crate::tasks::Task;
use memmo_planner::geometry::{point_segment_distance_sq, Capsule};
use memmo_planner::{Pole, Problem};

/// A capsule on the hand's joint: its radius and the distance of its core segment to the hand.
#[derive(Clone, Copy, Debug)]
struct HandBody {
    radius: f64,
    offset: f64,
}

/// The pre-planning test of a reaching problem.
#[derive(Clone, Debug)]
pub struct ReachRegion {
    base0: memmo_dynamics::SE3,
    /// The pole (world) and the clearance its axis must keep from the hand point.
    pole: Option<(Capsule, f64)>,
    /// The pole's geometry (task frame), moved to a task's own axis when it has one.
    pole_geometry: Option<Pole>,
    /// Bodies fixed in the world and the clearance each must keep from the hand point.
    fixed: Vec<(Capsule, f64)>,
}

/// Slack on the bounds, so that rounding never rejects a reachable target.
const SLACK: f64 = 1e-9;

impl ReachRegion {
    /// The test of `problem` (its collision model, pole and hand frame).
    pub fn new(problem: &Problem) -> Self {
        let model = &problem.model;
        let cm = &problem.collision;
        let hand = &model.frames[problem.hand];
        let hand_point = hand.placement.translation;
        let on_hand = |i: usize| -> Option<HandBody> {
            let b = &cm.bodies[i];
            if b.joint != hand.parent_joint || b.joint == 0 {
                return None;
            }
            b.reach_bound(&hand_point)
                .map(|(radius, offset)| HandBody { radius, offset })
        };
        let pole = cm.pole.and_then(|p| {
            cm.pole_bodies
                .iter()
                .filter_map(|&i| on_hand(i))
                .map(|h| p.radius + h.radius + cm.pole_margin - h.offset)
                .reduce(f64::max)
                .map(|clear| (p, clear))
        });
        let mut fixed = Vec::new();
        if !model.has_free_flyer() {
            for &(a, b) in &cm.self_pairs {
                for (h, f) in [(a, b), (b, a)] {
                    let fixed_capsule = cm.bodies[f].joint == 0 && cm.bodies[f].shape.is_none();
                    let (Some(hb), true) = (on_hand(h), fixed_capsule) else {
                        continue;
                    };
                    let c = cm.bodies[f].local;
                    fixed.push((c, c.radius + hb.radius + cm.self_margin - hb.offset));
                }
            }
        }
        ReachRegion {
            base0: problem.base0,
            pole,
            pole_geometry: problem.opts.pole,
            fixed,
        }
    }

    /// The distance from the pole's axis within which a target is rejected (`None`: no pole,
    /// or no bound from the hand's bodies).
    pub fn pole_clearance(&self) -> Option<f64> {
        self.pole.map(|(_, c)| c)
    }

    /// Why the task's target (base frame at half_sitting) cannot be reached without collision
    /// with the task's pole or a fixed body, or `None` when planning may succeed.
    pub fn reject(&self, task: &Task) -> Option<&'static str> {
        let theta = &task.target;
        if !theta
            .iter()
            .chain(task.pole.iter().flatten())
            .all(|v| v.is_finite())
        {
            return None;
        }
        let p = self.base0.act_point(&memmo_dynamics::spatial::Vec3::new(
            theta[0], theta[1], theta[2],
        ));
        let inside = |c: &Capsule, clear: f64| {
            clear > SLACK && point_segment_distance_sq(&p, &c.a, &c.b) < (clear - SLACK).powi(2)
        };
        let moved = match (task.pole, self.pole_geometry, self.pole) {
            (Some([x, y]), Some(g), Some((_, clear))) => {
                Some((Pole { x, y, ..g }.capsule(&self.base0), clear))
            }
            _ => self.pole,
        };
        if let Some((pole, clear)) = &moved {
            if inside(pole, *clear) {
                return Some("inside_pole");
            }
        }
        if self.fixed.iter().any(|(c, clear)| inside(c, *clear)) {
            return Some("inside_body");
        }
        None
    }
}
