//! The walking MPC's timeline (Alg. 2): a cycle at time `t` recedes the problem to timeline knot
//! `floor(t / dt)`, whatever the cycle time, and the problem's knots then carry the contact
//! schedule of those timeline knots; a walking run's summary comes from the plant.

use memmo_control::{ClosedLoop, Latency, LoopOptions, Scenario, ScenarioKind, ScenarioOptions, WalkOptions};
use memmo_dynamics::Preset;

fn walk_scenario(steps: usize, standing_knots: usize) -> Scenario {
    let walk = WalkOptions { steps, standing_knots, ..WalkOptions::default() };
    Scenario::build(&ScenarioOptions { kind: ScenarioKind::Walk, preset: Preset::TalosLegs14, walk, ..ScenarioOptions::default() }).unwrap()
}

#[test]
fn the_problem_recedes_to_the_knot_of_the_cycle_time() {
    let s = walk_scenario(2, 0);
    let schedule = s.walking.as_ref().unwrap().schedule.clone();
    let o = LoopOptions { duration: 0.1, latency: Latency::Fixed(0.001), ..LoopOptions::default() };
    let mut cl = ClosedLoop::new(s, o).unwrap();
    let x = cl.scenario().x0.as_slice().to_vec();
    let mpc = cl.mpc_mut();
    assert_eq!(mpc.first_knot(), Some(0));
    // within the first knot: no shift; then two knots at once (a 25 ms cycle over 10 ms knots)
    assert_eq!(mpc.prepare_at(&x, 0.004).unwrap(), 0);
    assert_eq!(mpc.prepare_at(&x, 0.025).unwrap(), 2);
    assert_eq!(mpc.first_knot(), Some(2));
    assert_eq!(mpc.prepare_at(&x, 0.0299).unwrap(), 0);
    // into the first single support (the schedule's knot 30 with DS 0.3 s): the problem's knot 0
    // is a single-support model, as the timeline says, and the last knot is timeline knot 31 + T - 1
    assert_eq!(mpc.prepare_at(&x, 0.31).unwrap(), 29);
    let t = mpc.horizon();
    let info = schedule.knot(31);
    assert!(!info.contacts[1] && info.contacts[0], "{info:?}");
    let active = |k: usize| mpc.solver().problem.running_models()[k].dam.contacts().map(|c| c.active().1).unwrap_or_default();
    assert_eq!(active(0), vec!["left_sole_link".to_string()]);
    let last = schedule.knot(31 + t - 1);
    let names: Vec<String> = ["left_sole_link", "right_sole_link"].iter().zip(last.contacts).filter(|(_, c)| *c).map(|(n, _)| n.to_string()).collect();
    assert_eq!(active(t - 1), names);
    // a cycle can never go back in time
    assert_eq!(mpc.prepare_at(&x, 0.2).unwrap(), 0);
    assert_eq!(mpc.first_knot(), Some(31));
}

#[test]
fn a_short_walk_is_measured_on_the_plant() {
    let s = walk_scenario(1, 20);
    // one step: 0.2 s standing, DS 0.3 s + SS 1.1 s + final DS 0.3 s, then 0.3 s standing
    let o = LoopOptions { duration: 2.2, latency: Latency::Fixed(0.02), ..LoopOptions::default() };
    let mut cl = ClosedLoop::new(s, o).unwrap();
    let (rec, err) = cl.run();
    assert!(err.is_none(), "{err:?}");
    let sum = cl.summary(&rec, None);
    let w = sum.walk.clone().expect("walking keys");
    assert!(!sum.fell, "{sum:?}");
    assert_eq!((w.steps_completed, w.steps_planned), (1, 1), "{w:?}");
    assert!(w.cop_inside_fraction > 0.95 && w.max_foot_slip_m < 0.02, "{w:?}");
    let wr = rec.walk.as_ref().unwrap();
    assert_eq!(wr.com.len(), rec.t.len());
    assert_eq!(wr.predicted_fz.len(), rec.cycles.len());
    // the swing foot was in the air in the middle of the single support, on the floor at the end
    let k = (1.2 / rec.dt) as usize;
    assert!(wr.force[k][5] < 1.0 && wr.feet[k][5] > 0.01, "{:?}", wr.feet[k]);
    let last = wr.force.last().unwrap();
    let weight = 9.81 * cl.scenario().model.total_mass();
    assert!((last[2] + last[5] - weight).abs() < 0.1 * weight);
}
