//! The OCP builders: structure (phases, contacts, references, weights), warm starts, solves,
//! receding horizons and bad parameters.

use super::residuals::preset;
use memmo_dynamics::Preset;
use memmo_mpc::ocp::{self, Foot, Phase};
use memmo_mpc::SolverFDDP;
use std::time::Instant;

fn solve(o: memmo_mpc::ocp::Ocp, maxiter: usize) -> (SolverFDDP, bool, f64) {
    let (xs, us) = (o.xs.clone(), o.us.clone());
    let mut s = SolverFDDP::new(o.problem);
    s.th_stop = 1e-9;
    let c0 = s.problem.calc(&xs, &us).unwrap();
    let conv = s.solve(Some(&xs), Some(&us), maxiter, false, None).unwrap();
    (s, conv, c0)
}

#[test]
fn zz_explore() {
    let t = Instant::now();
    let a = ocp::avoid(&ocp::AvoidParams::default()).unwrap();
    let (s, conv, c0) = solve(a.ocp, 200);
    println!("avoid arm6: conv {conv} iter {} cost {:.6} (from {c0:.4}) {:?}", s.iter, s.cost, t.elapsed());
    let t = Instant::now();
    let mut p = ocp::AvoidParams::wb22();
    p.reach.horizon = 100;
    let a = ocp::avoid(&p).unwrap();
    let (s, conv, c0) = solve(a.ocp, 200);
    println!("avoid wb22: conv {conv} iter {} cost {:.6} (from {c0:.4}) {:?}", s.iter, s.cost, t.elapsed());
    let t = Instant::now();
    let a = ocp::reach(&ocp::ReachParams::default()).unwrap();
    let (s, conv, c0) = solve(a.ocp, 200);
    println!("reach wb22: conv {conv} iter {} cost {:.6} (from {c0:.4}) {:?}", s.iter, s.cost, t.elapsed());
    let t = Instant::now();
    let w = ocp::walk(&ocp::WalkParams::default()).unwrap();
    let (s, conv, c0) = solve(w.ocp, 200);
    println!("walk: conv {conv} iter {} cost {:.6} (from {c0:.4}) {:?} {:?}", s.iter, s.cost, t.elapsed(), s.last_error);
    let t = Instant::now();
    let w = ocp::push(&ocp::PushParams::default()).unwrap();
    let (s, conv, c0) = solve(w.ocp, 200);
    println!("push: conv {conv} iter {} cost {:.6} (from {c0:.4}) {:?} {:?}", s.iter, s.cost, t.elapsed(), s.last_error);
    let t = Instant::now();
    let w = ocp::stairs(&ocp::StairsParams::default()).unwrap();
    let (s, conv, c0) = solve(w.ocp, 200);
    println!("stairs: conv {conv} iter {} cost {:.6} (from {c0:.4}) {:?} {:?}", s.iter, s.cost, t.elapsed(), s.last_error);
    let _ = (preset(Preset::TalosArm6), Foot::Left, Phase::Standing);
}

#[test]
fn zz_anchor() {
    let mut p = ocp::AvoidParams::default();
    p.reach.hand_alpha = None;
    p.reach.weights.limits_terminal = 1000.0;
    p.reach.state_weights = ocp::StateWeights { position: ocp::BodyWeights::uniform(1.0), velocity: ocp::BodyWeights::uniform(1.0) };
    for collision in [true, false] {
        p.collision = collision;
        let a = ocp::avoid(&p).unwrap();
        let hand = a.ocp.frame("gripper_left_joint").unwrap();
        let model = a.ocp.model.clone();
        let pair = {
            let mut q = p.clone(); q.collision = true; ocp::avoid(&q).unwrap().collision.unwrap()
        };
        let (s, conv, c0) = solve(a.ocp, 200);
        let cl = ocp::trajectory_clearances(&model, &pair, &s.xs).unwrap();
        let mut d = memmo_dynamics::Data::new(&model);
        memmo_dynamics::frames_forward_kinematics(&model, &mut d, &s.xs[100].as_slice()[..6]).unwrap();
        let e = (d.o_mf[hand].translation - memmo_dynamics::spatial::Vec3::new(0.4, 0.3, 0.0)).norm();
        println!("collision {collision} conv {conv} iter {} cost {:.6} c0 {c0} min clearance {:.4} hand err {:.4}", s.iter, s.cost, cl.iter().cloned().fold(f64::INFINITY, f64::min), e);
    }
}

#[test]
fn zz_push() {
    let w = ocp::push(&ocp::PushParams::default()).unwrap();
    let (xs, us) = (w.ocp.xs.clone(), w.ocp.us.clone());
    let mut s = SolverFDDP::new(w.ocp.problem);
    let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    struct L(std::sync::Arc<std::sync::Mutex<Vec<(usize, f64, f64, f64, f64, f64)>>>);
    impl memmo_mpc::Callback for L { fn call(&mut self, s: &SolverFDDP) { self.0.lock().unwrap().push((s.iter, s.cost, s.stop, s.steplength, s.ffeas, s.preg)); } }
    s.set_callbacks(vec![Box::new(L(log.clone()))]);
    let conv = s.solve(Some(&xs), Some(&us), 300, false, None).unwrap();
    for r in log.lock().unwrap().iter().step_by(10) { println!("{:?}", r); }
    println!("conv {conv} {}", s.iter);
    // per-cost breakdown at the solution
    s.problem.calc(&s.xs.clone(), &s.us.clone()).unwrap();
    let names = w.ocp.costs.names();
    for n in names {
        let mut tot = 0.0;
        for (t, d) in s.problem.running_datas.iter().enumerate() {
            let m = &s.problem.running_models()[t];
            for (i, it) in m.dam.costs.items().iter().enumerate() { if it.name == n && it.active() { tot += 0.01 * it.weight() * d.dam.costs.terms[i].value; } }
        }
        let m = s.problem.terminal_model();
        for (i, it) in m.dam.costs.items().iter().enumerate() { if it.name == n { tot += it.weight() * s.problem.terminal_data.dam.costs.terms[i].value; } }
        println!("{n}: {tot:.4}");
    }
}

#[test]
fn zz_behind() {
    let model = preset(Preset::TalosArm6);
    let hand_err = |xs: &[nalgebra::DVector<f64>], t: [f64; 3]| {
        let mut d = memmo_dynamics::Data::new(&model);
        memmo_dynamics::frames_forward_kinematics(&model, &mut d, &xs[xs.len() - 1].as_slice()[..6]).unwrap();
        let h = d.o_mf[model.frame_id("gripper_left_joint").unwrap()].translation;
        (h - memmo_dynamics::spatial::Vec3::new(t[0], t[1], t[2])).norm()
    };
    for target in [[0.65, 0.05, 0.0], [0.65, 0.1, 0.0], [0.65, 0.0, 0.1], [0.7, 0.05, -0.1]] {
        let mut p = ocp::AvoidParams::default();
        p.reach.target = Some(target);
        let a = ocp::avoid(&p).unwrap();
        let pair = a.collision.clone().unwrap();
        let (s, conv, _) = solve(a.ocp, 200);
        let cl = ocp::trajectory_clearances(&model, &pair, &s.xs).unwrap().into_iter().fold(f64::INFINITY, f64::min);
        println!("target {target:?} static: conv {conv} iter {} cost {:.4} clearance {cl:.4} err {:.4}", s.iter, s.cost, hand_err(&s.xs, target));
        for via in [[0.45, 0.0, 0.0], [0.4, -0.05, 0.0], [0.5, 0.0, 0.0]] {
            let mut pv = p.clone();
            pv.reach.target = Some(via);
            let v = ocp::avoid(&pv).unwrap();
            let (sv, _, _) = solve(v.ocp, 200);
            let b = ocp::avoid(&p).unwrap();
            let mut s2 = SolverFDDP::new(b.ocp.problem);
            let conv = s2.solve(Some(&sv.xs), Some(&sv.us), 200, false, None).unwrap();
            let cl = ocp::trajectory_clearances(&model, &pair, &s2.xs).unwrap().into_iter().fold(f64::INFINITY, f64::min);
            println!("   via {via:?}: conv {conv} iter {} cost {:.4} clearance {cl:.4} err {:.4}", s2.iter, s2.cost, hand_err(&s2.xs, target));
        }
    }
}
