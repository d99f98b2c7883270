//! The OCP builders: the avoid anchor, structure (phases, contacts, references, weights), warm
//! starts, solves, receding horizons and bad parameters.

use super::residuals::preset;
use memmo_dynamics as md;
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::Preset;
use memmo_mpc::ocp::{self, Foot, Phase};
use memmo_mpc::{MpcError, SolverFDDP};
use nalgebra::DVector;

fn solve(o: ocp::Ocp, maxiter: usize) -> (SolverFDDP, bool, f64) {
    let (xs, us) = (o.xs.clone(), o.us.clone());
    let mut s = SolverFDDP::new(o.problem);
    s.th_stop = 1e-9;
    let c0 = s.problem.calc(&xs, &us).unwrap();
    let conv = s.solve(Some(&xs), Some(&us), maxiter, false, None).unwrap();
    (s, conv, c0)
}

fn frame_position(model: &md::Model, x: &DVector<f64>, frame: usize) -> Vec3 {
    let mut d = md::Data::new(model);
    md::frames_forward_kinematics(model, &mut d, &x.as_slice()[..model.nq]).unwrap();
    d.o_mf[frame].translation
}

/// The anchor `croc_reach6_collision.cpp` (analytic variant): quadratic hand cost, unweighted
/// state regularisation, limits in the terminal model too. Crocoddyl: 14 iterations, cost
/// 0.201572, clearance 0.1499 m, hand error 0.0199 m; without the collision: 18, 0.191901,
/// 0.1309, 0.0011. The anchor's threshold is `d_min + r1 + r2` (surface).
#[test]
fn avoid_arm6_reproduces_the_crocoddyl_collision_anchor() {
    let mut p = ocp::AvoidParams { threshold: ocp::CollisionThreshold::Surface, ..Default::default() };
    p.reach.hand_alpha = None;
    p.reach.weights.limits_terminal = 1000.0;
    p.reach.state_weights = ocp::StateWeights { position: ocp::BodyWeights::uniform(1.0), velocity: ocp::BodyWeights::uniform(1.0) };
    let pair = ocp::avoid(&p).unwrap().collision.unwrap();
    for (collision, iters, cost, clearance, err) in [(true, 14, 0.201572, 0.1499, 0.0199), (false, 18, 0.191901, 0.1309, 0.0011)] {
        p.collision = collision;
        let a = ocp::avoid(&p).unwrap();
        assert_eq!(a.collision.is_some(), collision);
        let model = a.ocp.model.clone();
        let hand = a.ocp.frame("gripper_left_joint").unwrap();
        let (s, conv, _) = solve(a.ocp, 200);
        assert!(conv);
        assert!((s.iter as i64 - iters).abs() <= 1, "iterations {} vs {iters}", s.iter);
        assert!((s.cost - cost).abs() <= 1e-5 * cost, "cost {} vs {cost}", s.cost);
        let cl = ocp::trajectory_clearances(&model, &pair, &s.xs).unwrap().into_iter().fold(f64::INFINITY, f64::min);
        assert!((cl - clearance).abs() < 1e-4, "clearance {cl} vs {clearance}");
        let e = (frame_position(&model, &s.xs[100], hand) - Vec3::new(0.4, 0.3, 0.0)).norm();
        assert!((e - err).abs() < 1e-4, "hand error {e} vs {err}");
    }
}

/// Records, per iteration, what a solver exposes after its line search.
struct Rows(std::sync::Arc<std::sync::Mutex<Vec<[f64; 7]>>>);

impl memmo_mpc::Callback for Rows {
    fn call(&mut self, s: &SolverFDDP) {
        let r = [s.cost, s.stop, s.steplength, s.d[0], s.d[1], s.dv_expected, s.preg];
        self.0.lock().unwrap().push(r);
    }
}

/// Stopping rejected trial rollouts early changes nothing: the same iterates, step lengths and
/// counts as full rollouts, on a solve whose line search rejects steps of feasible iterates;
/// negative weights void the guarantee it rests on.
#[test]
fn early_rejected_rollouts_give_the_same_iterates() {
    // behind the pole: 48 iterations, a few rejected steps of feasible iterates (with the
    // surface threshold; the axis one's solve of this target rejects none)
    let mut p = ocp::AvoidParams { threshold: ocp::CollisionThreshold::Surface, ..Default::default() };
    p.reach.target = Some([0.65, 0.45, 0.1]);
    let run = |early: bool| {
        let a = ocp::avoid(&p).unwrap();
        let (xs, us) = (a.ocp.xs.clone(), a.ocp.us.clone());
        let mut s = SolverFDDP::new(a.ocp.problem);
        s.early_rejection = early;
        let rows = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        s.set_callbacks(vec![Box::new(Rows(rows.clone()))]);
        let conv = s.solve(Some(&xs), Some(&us), 60, false, None).unwrap();
        let rows = rows.lock().unwrap().clone();
        (conv, s.iter, s.cost, s.stop, s.xs.clone(), s.us.clone(), s.early_rejections, rows)
    };
    let full = run(false);
    let early = run(true);
    assert_eq!(full.6, 0);
    assert!(early.6 > 0, "no trial was stopped early: the test does not exercise the shortcut");
    assert_eq!((full.0, full.1, full.2.to_bits(), full.3.to_bits()), (early.0, early.1, early.2.to_bits(), early.3.to_bits()));
    assert_eq!(full.4, early.4);
    assert_eq!(full.5, early.5);
    // every iteration's cost, stop, step length, expected decrease and regularisation
    assert_eq!(full.7.len(), early.7.len());
    for (a, b) in full.7.iter().zip(&early.7) {
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    }
    // the guarantee behind the shortcut: a negative weight or activation weight voids it
    let a = ocp::avoid(&p).unwrap();
    let costs = &a.ocp.problem.running_models()[50].dam.costs;
    assert!(costs.is_nonnegative());
    costs.set_weight("xreg", -1e-3).unwrap();
    assert!(!costs.is_nonnegative());
    costs.change_cost_status("xreg", false).unwrap();
    assert!(costs.is_nonnegative(), "an inactive term does not count");
    assert!(!memmo_mpc::Activation::WeightedQuad(DVector::from_vec(vec![1.0, -1.0])).is_nonnegative());
}

#[test]
fn avoid_defaults_follow_tables_7_1_and_7_2() {
    let a = ocp::avoid(&ocp::AvoidParams::default()).unwrap();
    let o = &a.ocp;
    assert_eq!(o.problem.horizon(), 100);
    assert_eq!(o.dt, 0.01);
    assert_eq!(a.target, [0.4, 0.3, 0.0]);
    // thesis Sec. 7.4.2: the collision cost starts 15 cm from the pole's axis
    assert_eq!(a.collision_threshold, Some(0.15));
    assert_eq!(o.costs.names_at(0).unwrap(), vec!["xreg", "ureg", "hand", "limits", "collision"]);
    assert_eq!(o.costs.names_at(100).unwrap(), vec!["xreg", "hand", "collision"]);
    for (name, run, ter) in [("xreg", 0.02, 0.02), ("hand", 5.0, 50.0), ("collision", 10000.0, 10000.0)] {
        assert_eq!(o.costs.weight_at(0, name).unwrap(), run);
        assert_eq!(o.costs.weight_at(100, name).unwrap(), ter);
    }
    assert_eq!(o.costs.weight_at(50, "ureg").unwrap(), 0.01);
    assert_eq!(o.costs.weight_at(50, "limits").unwrap(), 1000.0);
    // Warm start: x0 repeated, u = g(q0).
    let model = o.model.clone();
    let g = md::compute_generalized_gravity(&model, &mut md::Data::new(&model), &o.x0.as_slice()[..6]).unwrap().clone();
    assert!((&o.us[0] - &g).amax() < 1e-8);
    assert_eq!(o.xs.len(), 101);
    assert!(o.xs.iter().all(|x| x == &o.x0));
    // B_x of Table 7.2 on the arm: torso 10000, left arm 20; velocities 100, 1000.
    let w = ocp::StateWeights::table_7_2().vector(&model).unwrap();
    assert_eq!(w.as_slice(), &[10000.0, 10000.0, 20.0, 20.0, 20.0, 20.0, 100.0, 100.0, 1000.0, 1000.0, 1000.0, 1000.0]);
    // wb22: CoM cost, contacts, world pole from the floor.
    let b = ocp::avoid(&ocp::AvoidParams::wb22()).unwrap();
    assert_eq!(b.ocp.costs.names_at(0).unwrap(), vec!["xreg", "ureg", "hand", "limits", "com", "collision"]);
    assert_eq!(b.ocp.costs.weight_at(100, "com").unwrap(), 500.0);
    assert_eq!(b.target, [0.4, 0.3, 1.0]);
    let pole = b.collision.as_ref().unwrap().capsule2();
    assert_eq!((pole.a, pole.b), (Vec3::new(0.6, 0.3, 0.0), Vec3::new(0.6, 0.3, 2.0)));
    let contacts = b.ocp.problem.running_models()[0].dam.contacts().unwrap();
    assert!(contacts.is_active("left_sole_link") && contacts.is_active("right_sole_link"));
    let w = ocp::StateWeights::table_7_2().vector(&b.ocp.model).unwrap();
    assert_eq!(w.len(), 56);
    assert_eq!((w[0], w[3], w[6], w[18], w[20], w[24]), (100.0, 500.0, 500.0, 10000.0, 20.0, 500.0));
    assert_eq!((w[28], w[28 + 20], w[28 + 24]), (100.0, 1000.0, 100.0));
}

/// The collision cost is zero while the forearm's axis is farther than `alpha` from the pole's
/// axis and positive inside, for `alpha` = 0.15 m (axis, the default) and 0.22 m (surface); an
/// axis threshold inside both radii is refused.
#[test]
fn the_collision_cost_starts_where_the_threshold_says() {
    for (threshold, alpha) in [(ocp::CollisionThreshold::Axis, 0.15), (ocp::CollisionThreshold::Surface, 0.22)] {
        let mut p = ocp::AvoidParams { threshold, ..Default::default() };
        p.reach.horizon = 2;
        assert!((p.collision_alpha() - alpha).abs() < 1e-12 && (p.activation_clearance() - (alpha - 0.07)).abs() < 1e-12);
        let a = ocp::avoid(&p).unwrap();
        assert!((a.collision_threshold.unwrap() - alpha).abs() < 1e-12);
        let pair = a.collision.clone().unwrap();
        let model = a.ocp.model.clone();
        let mut data = md::Data::new(&model);
        let mut problem = a.ocp.problem;
        let (mut inside, mut outside) = (0, 0);
        let mut rng = 0x9e3779b97f4a7c15_u64;
        for _ in 0..400 {
            let mut x = a.ocp.x0.clone();
            for i in 0..6 {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                x[i] += 2.0 * ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
            }
            md::forward_kinematics(&model, &mut data, &x.as_slice()[..6]).unwrap();
            let axis = pair.distance(&data) + 0.07; // surface distance + both radii
            let xs = vec![x.clone(); 3];
            let us = vec![a.ocp.us[0].clone(); 2];
            let with = problem.calc(&xs, &us).unwrap();
            a.ocp.costs.set_active("collision", false).unwrap();
            let cost = with - problem.calc(&xs, &us).unwrap();
            a.ocp.costs.set_active("collision", true).unwrap();
            if axis > alpha + 1e-9 {
                assert!(cost.abs() <= 1e-12 * with, "{threshold:?}: cost {cost} at axis distance {axis}");
                outside += 1;
            } else if axis < alpha - 1e-9 {
                assert!(cost > 0.0, "{threshold:?}: no cost at axis distance {axis}");
                inside += 1;
            }
        }
        assert!(inside > 10 && outside > 10, "{threshold:?}: {inside} samples inside, {outside} outside");
    }
    let p = ocp::AvoidParams { d_min: 0.05, ..Default::default() };
    let e = ocp::avoid(&p).unwrap_err().to_string();
    assert!(e.contains("would start inside the collision"), "{e}");
    let p = ocp::AvoidParams { d_min: 0.05, threshold: ocp::CollisionThreshold::Surface, ..Default::default() };
    assert!(ocp::avoid(&p).is_ok());
}

#[test]
fn avoid_handles_switch_costs_and_move_target_and_pole() {
    let mut a = ocp::avoid(&ocp::AvoidParams::default()).unwrap();
    assert_eq!(a.ocp.costs.set_active("collision", false).unwrap(), 101);
    assert!(!a.ocp.costs.is_active_at(3, "collision").unwrap());
    a.ocp.costs.set_active_at(100, "hand", false).unwrap();
    assert!(!a.ocp.costs.is_active_at(100, "hand").unwrap() && a.ocp.costs.is_active_at(99, "hand").unwrap());
    a.set_target([0.5, 0.2, 0.1]).unwrap();
    assert_eq!(a.ocp.costs.reference_at(42, "hand").unwrap().unwrap(), vec![0.5, 0.2, 0.1]);
    a.ocp.costs.set_reference("collision", &[0.7, 0.3, -1.0, 0.7, 0.3, 1.0]).unwrap();
    assert_eq!(a.collision.as_ref().unwrap().capsule2().a.x, 0.7);
    assert_eq!(a.ocp.costs.set_weight("xreg", 0.05).unwrap(), 101);
    assert!(matches!(a.ocp.costs.set_active("nope", true), Err(MpcError::UnknownName { .. })));
    assert!(a.ocp.costs.set_active_at(102, "hand", true).is_err());
    assert!(a.set_target([f64::NAN, 0.0, 0.0]).is_err());
}

#[test]
fn reach_wb22_solves_on_a_short_horizon() {
    let p = ocp::ReachParams { horizon: 30, ..Default::default() };
    let r = ocp::reach(&p).unwrap();
    let model = r.ocp.model.clone();
    let hand = r.ocp.frame("gripper_left_joint").unwrap();
    let h0 = frame_position(&model, &r.ocp.x0, hand);
    assert!((Vec3::from(r.target) - h0 - Vec3::new(0.2, 0.1, 0.1)).norm() < 1e-12);
    assert_eq!(r.ocp.costs.names_at(0).unwrap(), vec!["xreg", "ureg", "hand", "limits", "com"]);
    assert_eq!(r.ocp.costs.names_at(30).unwrap(), vec!["xreg", "hand", "com"]);
    assert_eq!((r.ocp.costs.weight_at(0, "hand").unwrap(), r.ocp.costs.weight_at(30, "hand").unwrap()), (25.0, 250.0));
    let target = Vec3::from(r.target);
    let (s, conv, c0) = solve(r.ocp, 100);
    assert!(conv && s.cost < c0);
    let e0 = (h0 - target).norm();
    let e = (frame_position(&model, &s.xs[30], hand) - target).norm();
    assert!(e < 0.5 * e0, "hand error {e} from {e0}");
}

#[test]
fn walk_timeline_has_the_gait_phases_contacts_and_references() {
    let w = ocp::walk(&ocp::WalkParams::default()).unwrap();
    let h = &w.horizon;
    let s = h.schedule();
    assert_eq!((s.n_double, s.n_single), (30, 110));
    let mg = w.ocp.model.total_mass() * 9.81;
    assert!((s.weight - mg).abs() < 1e-9);
    let f_min = 50.0;
    let feet0 = s.initial_feet;
    // First double support: ramps from m g / 2 to (left m g - f_min, right f_min).
    let k0 = h.knot(0);
    assert_eq!(k0.phase, Phase::Double { step: 0 });
    assert_eq!(k0.contacts, [true, true]);
    assert!((k0.force[0] - mg / 2.0).abs() < 1e-9 && (k0.force[1] - mg / 2.0).abs() < 1e-9);
    let k29 = h.knot(29);
    assert!((k29.force[0] - (mg - f_min)).abs() < 1e-9 && (k29.force[1] - f_min).abs() < 1e-9);
    // Single support: right foot swings, left carries m g.
    let k30 = h.knot(30);
    assert_eq!(k30.phase, Phase::Single { step: 0, swing: Foot::Right });
    assert_eq!(k30.contacts, [true, false]);
    assert_eq!(k30.force, [mg, 0.0]);
    let target = k30.step_reference.unwrap().translation;
    let expect = feet0[0].translation + Vec3::new(0.1, -0.2, 0.01);
    assert!((target - expect).norm() < 1e-12, "landing reference {target} vs {expect}");
    assert!((k30.references[1].translation - feet0[1].translation).norm() < 1e-12);
    let mid = h.knot(30 + 55).references[1].translation;
    let chord = 0.5 * (feet0[1].translation + target);
    assert!(((mid - chord).z - 0.05).abs() < 1e-12 && (mid.x - chord.x).abs() < 1e-12, "apex {mid} vs chord {chord}");
    // Minimum jerk: the first swing knots barely move.
    assert!((h.knot(31).references[1].translation - feet0[1].translation).norm() < 1e-6);
    // Next double support: the landed right foot starts at f_min.
    let k140 = h.knot(140);
    assert_eq!(k140.phase, Phase::Double { step: 1 });
    assert!((k140.force[1] - f_min).abs() < 1e-9 && (k140.force[0] - (mg - f_min)).abs() < 1e-9);
    assert!((k140.feet[1].translation - (feet0[0].translation + Vec3::new(0.1, -0.2, 0.0))).norm() < 1e-12);
    assert_eq!(h.knot(170).phase, Phase::Single { step: 1, swing: Foot::Left });
    // The problem's models follow the timeline.
    let models = w.ocp.problem.running_models();
    for k in [0, 29, 30, 100, 139, 140, 149] {
        let c = models[k].dam.contacts().unwrap();
        let info = h.knot(k);
        assert_eq!([c.is_active("left_sole_link"), c.is_active("right_sole_link")], info.contacts, "knot {k}");
    }
    assert_eq!(
        w.ocp.costs.names_at(0).unwrap(),
        vec!["xreg", "ureg", "limits", "foot_left", "foot_right", "wrench_left", "cop_left", "wrench_right", "cop_right"]
    );
    assert_eq!(w.ocp.costs.names_at(40).unwrap(), vec!["xreg", "ureg", "limits", "foot_right", "wrench_left", "cop_left"]);
    assert_eq!(w.ocp.costs.names_at(150).unwrap(), vec!["xreg", "foot_left", "foot_right"]);
    let fref = w.ocp.costs.reference_at(40, "wrench_left").unwrap().unwrap();
    assert_eq!(fref, vec![0.0, 0.0, mg, 0.0, 0.0, 0.0]);
}

#[test]
fn walk_solves_and_lifts_the_swing_foot() {
    let w = ocp::walk(&ocp::WalkParams::default()).unwrap();
    let model = w.ocp.model.clone();
    let rf = w.ocp.frame("right_sole_link").unwrap();
    let (s, conv, c0) = solve(w.ocp, 100);
    assert!(conv && s.cost < c0, "converged {conv} cost {} from {c0}", s.cost);
    let z = frame_position(&model, &s.xs[85], rf).z;
    assert!(z > 0.02, "mid-swing right sole height {z}");
}

#[test]
fn receding_horizon_appends_alg2_models_and_stops_on_request() {
    let p = ocp::WalkParams { horizon: 40, ..Default::default() };
    let mut w = ocp::walk(&p).unwrap();
    assert_eq!(w.horizon.next_knot(), 40);
    let mut problem = w.ocp.problem;
    for _ in 0..150 {
        let (info, _, _) = w.horizon.recede(&mut problem).unwrap();
        let last = problem.running_models().last().unwrap().dam.contacts().unwrap();
        assert_eq!([last.is_active("left_sole_link"), last.is_active("right_sole_link")], info.contacts);
    }
    assert_eq!(w.horizon.next_knot(), 190);
    // Knot 190 is in the single support of step 1 (left swing): stop after that step.
    assert_eq!(w.horizon.knot(190).phase, Phase::Single { step: 1, swing: Foot::Left });
    w.horizon.stop();
    assert_eq!(w.horizon.schedule().n_steps(), Some(2));
    assert_eq!(w.horizon.knot(279).phase, Phase::Single { step: 1, swing: Foot::Left });
    assert_eq!(w.horizon.knot(280).phase, Phase::FinalDouble);
    assert!((w.horizon.knot(309).force[0] - w.horizon.schedule().weight / 2.0).abs() < 1e-9);
    assert_eq!(w.horizon.knot(310).phase, Phase::Standing);
    assert_eq!(w.horizon.knot(10_000).contacts, [true, true]);
    // A solver step on the shifted problem works.
    let x0 = problem.x0().clone();
    let mut s = SolverFDDP::new(problem);
    let xs = vec![x0; 41];
    let us = vec![w.ocp.u_ref.clone(); 40];
    s.solve(Some(&xs), Some(&us), 3, false, None).unwrap();
    assert!(s.cost.is_finite());
}

#[test]
fn push_builds_the_trajectory_free_costs_and_decreases_the_cost() {
    let p = ocp::PushParams { horizon: 60, ..Default::default() };
    let w = ocp::push(&p).unwrap();
    let s = w.horizon.schedule();
    assert_eq!((s.n_double, s.n_single), (20, 80));
    assert_eq!(
        w.ocp.costs.names_at(0).unwrap(),
        vec![
            "xreg",
            "ureg",
            "limits",
            "height_left",
            "rotation_left",
            "height_right",
            "rotation_right",
            "wrench_left",
            "cop_left",
            "wrench_right",
            "cop_right",
            "feet_collision",
            "com_velocity"
        ]
    );
    assert_eq!(
        w.ocp.costs.names_at(30).unwrap(),
        vec!["xreg", "ureg", "limits", "rotation_right", "high_fly_right", "wrench_left", "cop_left", "feet_collision", "com_velocity"]
    );
    let ter = w.ocp.costs.names_at(60).unwrap();
    assert!(ter.contains(&"com".to_string()) && ter.contains(&"high_fly_right".to_string()) && !ter.contains(&"ureg".to_string()));
    assert_eq!(w.ocp.costs.weight_at(60, "com").unwrap(), 100.0);
    assert_eq!(w.ocp.costs.weight_at(10, "feet_collision").unwrap(), 3000.0);
    let (sv, _, c0) = solve(w.ocp, 15);
    assert!(sv.cost < c0 && sv.cost.is_finite());
}

/// The push-recovery OCP over a whole step (double support 20 knots, the right foot's single
/// support 80, then 10 of the next double support): the trajectory-free step lifts the right
/// foot, puts it down ahead (no footstep is prescribed), and the CoM moves toward the target
/// 1 m ahead. Measured here: 15 cm step, 1.4 cm apex, CoM +4 cm after 100 iterations.
#[test]
fn push_solves_a_step_the_foot_lifts_lands_ahead_and_the_com_moves() {
    let p = ocp::PushParams { horizon: 110, ..Default::default() };
    let w = ocp::push(&p).unwrap();
    let model = w.ocp.model.clone();
    let rf = w.ocp.frame("right_sole_link").unwrap();
    let (s, _, c0) = solve(w.ocp, 100);
    assert!(s.cost < 0.5 * c0, "cost {} from {c0}", s.cost);
    let foot = |k: usize| frame_position(&model, &s.xs[k], rf);
    let (start, end) = (foot(0), foot(110));
    let apex = (20..100).map(|k| foot(k).z - start.z).fold(f64::MIN, f64::max);
    assert!(apex > 0.005, "swing apex {apex}");
    assert!((end.z - start.z).abs() < 0.003, "landed {} above the start", end.z - start.z);
    assert!(end.x - start.x > 0.08, "step length {}", end.x - start.x);
    // In contact from knot 100 on: the foot no longer moves.
    assert!((foot(100) - end).norm() < 0.01, "slides {} after landing", (foot(100) - end).norm());
    let com = |k: usize| com_of(&model, &s.xs[k]);
    assert!(com(110).x - com(0).x > 0.02, "CoM moved {}", com(110).x - com(0).x);
}

#[test]
fn stairs_follow_the_contact_plan_with_sigmoid_high_fly() {
    let p = ocp::StairsParams::default();
    let w = ocp::stairs(&p).unwrap();
    let s = w.horizon.schedule();
    assert_eq!((s.n_double, s.n_single, s.n_steps()), (100, 150, Some(6)));
    let steps: Vec<_> = (0..6).map(|j| s.footstep(j).unwrap()).collect();
    let feet0 = s.initial_feet;
    let x0 = 0.5 * (feet0[0].translation.x + feet0[1].translation.x);
    for (k, st) in steps.iter().enumerate() {
        assert_eq!(st.foot, if k % 2 == 0 { Foot::Right } else { Foot::Left });
        assert!((st.placement.translation.x - (x0 + 0.3 * (k + 1) as f64)).abs() < 1e-12);
        let z = if k == 0 { 0.06 } else { 0.06 + 0.1 * k as f64 };
        assert!((st.placement.translation.z - (z + 0.5 * (feet0[0].translation.z + feet0[1].translation.z))).abs() < 1e-12);
    }
    // Knot 120: single support of step 0 (right foot to the first stair).
    assert_eq!(w.ocp.costs.names_at(120).unwrap(), vec!["xreg", "ureg", "limits", "foot_right", "high_fly_right", "wrench_left", "cop_left"]);
    let sig = w.ocp.costs.reference_at(120, "high_fly_right").unwrap().unwrap();
    let r = steps[0].placement.translation;
    let ground = 0.5 * (feet0[0].translation.z + feet0[1].translation.z);
    assert!((sig[0] - (r.z - ground + 0.03)).abs() < 1e-12 && (sig[1] - (r.x - 0.16)).abs() < 1e-12 && sig[2] == 0.01);
    let foot = w.ocp.costs.reference_at(120, "foot_right").unwrap().unwrap();
    assert!((foot[9] - r.x).abs() < 1e-12 && (foot[11] - r.z).abs() < 1e-12);
    assert_eq!(w.ocp.costs.weight_at(120, "foot_right").unwrap(), 200.0);
    let (sv, _, c0) = solve(w.ocp, 40);
    assert!(sv.cost < c0);
}

/// One whole step onto the first stair (1 s double support, 1.5 s single support, 0.1 s of
/// the next double support) from the default warm start: FDDP converges, the right foot lands on
/// the stair and stays there, and the CoM rises with it. (Clearance is not checked: (6.12)
/// penalises the horizontal speed only within ~1/gamma of the sigmoid, and the optimal swing
/// passes under it, 1 cm below the floor; the plant's floor and stair stop that in closed loop.)
#[test]
fn stairs_solve_a_step_the_foot_lands_on_the_stair_and_the_com_rises() {
    let w = ocp::stairs(&ocp::StairsParams { horizon: 260, ..Default::default() }).unwrap();
    let target = w.horizon.schedule().footstep(0).unwrap().placement.translation;
    let model = w.ocp.model.clone();
    let rf = w.ocp.frame("right_sole_link").unwrap();
    let (s, conv, c0) = solve(w.ocp, 200);
    assert!(conv && s.is_feasible, "converged {conv} after {} iterations", s.iter);
    assert!(s.cost < 0.2 * c0, "cost {} from {c0}", s.cost);
    let foot = |k: usize| frame_position(&model, &s.xs[k], rf);
    let (start, end) = (foot(0), foot(260));
    assert!((end - target).norm() < 0.01, "landed at {end:?}, the stair's footstep is {target:?}");
    assert!((foot(250) - end).norm() < 0.005, "slides {} after landing", (foot(250) - end).norm());
    assert!(end.x - start.x > 0.25, "step length {}", end.x - start.x);
    let com = |k: usize| com_of(&model, &s.xs[k]);
    assert!(com(260).z - com(0).z > 0.02, "CoM rose {}", com(260).z - com(0).z);
}

#[test]
fn bad_parameters_are_typed_errors() {
    let err = |r: Result<ocp::ManipulationOcp, MpcError>| r.err().map(|e| e.to_string()).unwrap_or_default();
    let mut p = ocp::AvoidParams::default();
    p.reach.horizon = 0;
    assert!(err(ocp::avoid(&p)).contains("horizon"));
    let mut p = ocp::AvoidParams::default();
    p.reach.dt = -0.01;
    assert!(err(ocp::avoid(&p)).contains("dt"));
    let mut p = ocp::AvoidParams::default();
    p.reach.weights.hand = -1.0;
    assert!(err(ocp::avoid(&p)).contains("hand"));
    let mut p = ocp::AvoidParams::default();
    p.reach.x0 = Some(vec![0.0; 5]);
    assert!(err(ocp::avoid(&p)).contains("x0"));
    let mut p = ocp::AvoidParams::default();
    p.reach.hand_frame = "no_such_frame".into();
    assert!(ocp::avoid(&p).is_err());
    let mut p = ocp::AvoidParams::default();
    p.reach.target = Some([f64::INFINITY, 0.0, 0.0]);
    assert!(err(ocp::avoid(&p)).contains("target"));
    let p = ocp::AvoidParams { capsule_radius: 0.0, ..Default::default() };
    assert!(err(ocp::avoid(&p)).contains("capsule_radius"));
    let p = ocp::AvoidParams { pole: ocp::Pole::from_z_range(0.6, 0.3, 2.0, 1.0, 0.02), ..Default::default() };
    assert!(err(ocp::avoid(&p)).contains("z_max"));
    let p = ocp::ReachParams { control: ocp::ControlRegularization::Gravity, ..Default::default() };
    assert!(err(ocp::reach(&p)).contains("fixed-base"));
    let mut p = ocp::ReachParams::default();
    let m = preset(Preset::TalosWb22);
    let mut x = vec![0.0; m.nq + m.nv];
    x[6] = 0.5; // quaternion w = 0.5: not normalized
    p.x0 = Some(x);
    assert!(err(ocp::reach(&p)).contains("normalized"));
    // Locomotion.
    let e = |r: Result<ocp::LocomotionOcp, MpcError>| r.err().map(|e| e.to_string()).unwrap_or_default();
    let mut p = ocp::WalkParams::default();
    p.gait.t_double = 0.001;
    assert!(e(ocp::walk(&p)).contains("shorter than one knot"));
    let mut p = ocp::WalkParams::default();
    p.contact.f_min = 1e6;
    assert!(e(ocp::walk(&p)).contains("f_min"));
    let mut p = ocp::WalkParams::default();
    p.contact.mu = 0.0;
    assert!(e(ocp::walk(&p)).contains("mu"));
    let p = ocp::WalkParams { model: Some(preset(Preset::TalosArm6)), ..Default::default() };
    assert!(e(ocp::walk(&p)).contains("free-flyer"));
    let p = ocp::StairsParams { sigmoid_width: 0.0, ..Default::default() };
    assert!(e(ocp::stairs(&p)).contains("sigmoid_width"));
    let p = ocp::PushParams { feet_distance: -0.2, ..Default::default() };
    assert!(e(ocp::push(&p)).contains("feet_distance"));
    let mut p = ocp::PushParams::default();
    p.weights.high_fly = f64::NAN;
    assert!(e(ocp::push(&p)).contains("high_fly"));
    assert!(ocp::Foot::parse("middle").is_err());
    assert!(ocp::Gait::named("gait3").is_err());
}

/// Crocoddyl's shared problem: two solvers solve one problem in turn, each keeps its own iterate,
/// and each sees a change of `x0` made to the problem between the calls; the result equals a
/// solver that owns a problem built with that `x0`.
#[test]
fn several_solvers_share_one_problem() {
    let mut p = ocp::AvoidParams::default();
    p.reach.horizon = 30;
    let a = ocp::avoid(&p).unwrap();
    let (xs, us, x0) = (a.ocp.xs.clone(), a.ocp.us.clone(), a.ocp.x0.clone());
    let mut problem = a.ocp.problem;
    let mut s1 = SolverFDDP::new_shared(&problem);
    let mut s2 = SolverFDDP::new_shared(&problem);
    assert_eq!((s1.xs.len(), s1.us.len()), (31, 30));
    assert!(s1.solve_on(&mut problem, Some(&xs), Some(&us), 100, false, None).unwrap());
    // The first solver's result stays its own while the second solves with a few iterations.
    let (c1, xs1, us1) = (s1.cost, s1.xs.clone(), s1.us.clone());
    s2.solve_on(&mut problem, Some(&xs), Some(&us), 3, false, None).unwrap();
    assert_eq!(s2.iter, 3);
    assert!(s1.cost == c1 && s1.xs == xs1 && s2.cost > c1);
    // The problem keeps the data of the last solve: its cost at s2's iterate is s2's cost.
    assert!((problem.calc(&s2.xs, &s2.us).unwrap() - s2.cost).abs() <= 1e-9 * s2.cost.abs().max(1.0));
    // A new x0, set on the shared problem, is seen by both solvers.
    let mut x0b = x0.clone();
    x0b[0] += 0.05;
    problem.set_x0(x0b.as_slice()).unwrap();
    assert!(s2.solve_on(&mut problem, Some(&xs1), Some(&us1), 200, false, None).unwrap());
    assert!(s1.solve_on(&mut problem, Some(&xs1), Some(&us1), 200, false, None).unwrap());
    let b = ocp::avoid(&p).unwrap();
    let mut own = SolverFDDP::new(b.ocp.problem);
    own.problem.set_x0(x0b.as_slice()).unwrap();
    assert!(own.solve(Some(&xs1), Some(&us1), 200, false, None).unwrap());
    for s in [&s1, &s2] {
        assert_eq!(s.xs[0], x0b);
        assert_eq!((s.iter, s.cost), (own.iter, own.cost));
    }
}

/// A problem of another horizon swapped into a solver: its buffers follow (Crocoddyl's
/// `resizeData`), and the solve equals that of a solver built on it.
#[test]
fn a_solver_resizes_for_a_problem_of_another_shape() {
    let mut p = ocp::AvoidParams::default();
    p.reach.horizon = 30;
    let mut s = SolverFDDP::new(ocp::avoid(&p).unwrap().ocp.problem);
    p.reach.horizon = 20;
    let b = ocp::avoid(&p).unwrap();
    let (xs, us) = (b.ocp.xs.clone(), b.ocp.us.clone());
    let mut other = b.ocp.problem;
    s.swap_problem(&mut other);
    assert_eq!((s.horizon(), s.xs.len(), s.us.len(), other.horizon()), (20, 21, 20, 30));
    assert!(s.solve(Some(&xs), Some(&us), 100, false, None).unwrap());
    let (own, conv, _) = solve(ocp::avoid(&p).unwrap().ocp, 100);
    assert!(conv && own.iter == s.iter && (own.cost - s.cost).abs() <= 1e-12 * own.cost);
    assert!(!s.resize_data());
}

fn com_of(model: &md::Model, x: &DVector<f64>) -> Vec3 {
    let mut d = md::Data::new(model);
    md::center_of_mass(model, &mut d, &x.as_slice()[..model.nq]).unwrap()
}

/// The FDDP iterates for 1, 2 and 3 knot threads are bit-equal: with a pool, calcDiff and the
/// backward pass overlap (the pool's threads derive the knots from the last one down while the
/// caller runs each knot's Riccati step as soon as it is ready), with the same arithmetic. On
/// reach (wb22, contacts, the structured Riccati step), avoid (arm6, the dense step), walk
/// (legs14, phases) and the stairs from a start whose first backward passes fail (Quu not
/// positive definite: the regularisation grows and the pass is retried on the gaps formed).
#[test]
fn the_pipelined_iteration_equals_the_sequential_one_for_any_thread_count() {
    type Build<'a> = &'a dyn Fn() -> (ocp::Ocp, Vec<DVector<f64>>);
    type Run = (Vec<DVector<f64>>, Vec<DVector<f64>>, f64, usize, f64, Vec<nalgebra::DMatrix<f64>>, Vec<DVector<f64>>);
    let run = |o: Build<'_>, nt: usize, iters: usize| -> Run {
        let (o, us) = o();
        let xs = o.xs.clone();
        let mut p = o.problem;
        p.set_nthreads(nt).unwrap();
        let mut s = SolverFDDP::new(p);
        s.solve(Some(&xs), Some(&us), iters, false, None).unwrap();
        (s.xs.clone(), s.us.clone(), s.cost, s.iter, s.preg, s.kk.clone(), s.vx.clone())
    };
    let reach = || {
        let o = ocp::reach(&ocp::ReachParams { horizon: 40, ..Default::default() }).unwrap().ocp;
        let us = o.us.clone();
        (o, us)
    };
    let avoid = || {
        let mut p = ocp::AvoidParams::default();
        p.reach.horizon = 30;
        let o = ocp::avoid(&p).unwrap().ocp;
        let us = o.us.clone();
        (o, us)
    };
    let walk = || {
        let o = ocp::walk(&ocp::WalkParams { horizon: 60, ..Default::default() }).unwrap().ocp;
        let us = o.us.clone();
        (o, us)
    };
    // The double-support torque held through the single support: FDDP's first backward
    // passes fail (the stairs' default warm start is quasi-static per knot since).
    let stairs = || {
        let o = ocp::stairs(&ocp::StairsParams { horizon: 260, ..Default::default() }).unwrap().ocp;
        let us = vec![o.u_ref.clone(); o.us.len()];
        (o, us)
    };
    let cases: [(&str, Build<'_>, usize); 4] = [("reach", &reach, 6), ("avoid", &avoid, 6), ("walk", &walk, 4), ("stairs", &stairs, 4)];
    for (name, build, iters) in cases {
        let one = run(build, 1, iters);
        for nt in [2, 3] {
            let r = run(build, nt, iters);
            assert_eq!(r.2.to_bits(), one.2.to_bits(), "{name}, {nt} threads: cost {} against {}", r.2, one.2);
            assert_eq!((r.3, r.4.to_bits()), (one.3, one.4.to_bits()), "{name}, {nt} threads: iterations, regularisation");
            assert!(r.0 == one.0 && r.1 == one.1 && r.5 == one.5 && r.6 == one.6, "{name}, {nt} threads: iterates or gains differ");
        }
    }
    // The stairs case did go through failed backward passes.
    let (o, us) = stairs();
    let xs = o.xs.clone();
    let mut p = o.problem;
    p.set_nthreads(2).unwrap();
    let mut s = SolverFDDP::new(p);
    s.solve(Some(&xs), Some(&us), 4, false, None).unwrap();
    assert!(matches!(s.last_error, Some(MpcError::Diverged(_))), "no failed backward pass: {:?}", s.last_error);
    // Knots whose derivatives fail (controls of 1e200): the same outcome and error.
    let outcome = |nt: usize| {
        let o = ocp::reach(&ocp::ReachParams { horizon: 20, ..Default::default() }).unwrap().ocp;
        let us: Vec<_> = o.us.iter().map(|u| u.add_scalar(1e200)).collect();
        let xs = o.xs.clone();
        let mut p = o.problem;
        p.set_nthreads(nt).unwrap();
        let mut s = SolverFDDP::new(p);
        let r = s.solve(Some(&xs), Some(&us), 3, false, None).map_err(|e| e.to_string());
        (r, s.last_error.map(|e| e.to_string()), s.preg.to_bits())
    };
    let one = outcome(1);
    assert!(one.1.is_some(), "no failing knot: {one:?}");
    assert_eq!(outcome(2), one);
}
