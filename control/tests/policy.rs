//! The policy and the low level: at `x^ = x_0` (and `r* = r_0`) every feedback returns `u_0`;
//! the `K_0` the loop publishes is the sensitivity of the re-solved first control to the
//! initial state (finite differences of converged solves); torques are clipped and counted.

use memmo_control::{ClosedLoop, Feedback, Latency, LoopOptions, LowLevel, Scenario, ScenarioKind, ScenarioOptions};
use memmo_dynamics::Preset;
use memmo_mpc::StateMultibody;
use nalgebra::DVector;

fn arm6_loop(kind: ScenarioKind, duration: f64) -> ClosedLoop {
    let s = Scenario::build(&ScenarioOptions { kind, preset: Preset::TalosArm6, ..ScenarioOptions::default() }).unwrap();
    let o = LoopOptions { duration, latency: Latency::Fixed(0.004), ..LoopOptions::default() };
    let mut cl = ClosedLoop::new(s, o).unwrap();
    let (_, err) = cl.run();
    assert!(err.is_none(), "{err:?}");
    cl
}

#[test]
fn every_feedback_returns_u0_at_the_point_the_policy_was_solved_at() {
    // avoid: a moving target, so the policy has K_r too
    let cl = arm6_loop(ScenarioKind::Avoid, 0.3);
    let p = cl.last_policy().unwrap().clone();
    assert!(p.kr.is_some() && p.r0.is_some());
    let model = cl.scenario().model.clone();
    for fb in [Feedback::Riccati, Feedback::Zoh, Feedback::Pd { kp: 300.0, kd: 20.0 }] {
        let mut low = LowLevel::new(StateMultibody::new(model.clone()), fb, &[1e9; 6]).unwrap();
        let mut u = vec![0.0; 6];
        low.command(&p, p.x0.as_slice(), p.r0, &mut u);
        for (a, b) in u.iter().zip(p.u0.iter()) {
            assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{fb:?}: {a} vs u0 {b}");
        }
        // and away from it, the riccati and pd commands move
        let mut x = p.x0.clone();
        x[0] += 1e-3;
        low.command(&p, x.as_slice(), p.r0, &mut u);
        let moved = u.iter().zip(p.u0.iter()).any(|(a, b)| (a - b).abs() > 1e-9);
        assert_eq!(moved, fb != Feedback::Zoh, "{fb:?}");
    }
    // a target change moves the riccati command by K_r dr
    let mut low = LowLevel::new(StateMultibody::new(model), Feedback::Riccati, &[1e9; 6]).unwrap();
    let r0 = p.r0.unwrap();
    let dr = [1e-3, -2e-3, 5e-4];
    let mut u = vec![0.0; 6];
    low.command(&p, p.x0.as_slice(), Some([r0[0] + dr[0], r0[1] + dr[1], r0[2] + dr[2]]), &mut u);
    let kr = p.kr.as_ref().unwrap();
    for i in 0..6 {
        let want = p.u0[i] + (0..3).map(|j| kr[(i, j)] * dr[j]).sum::<f64>();
        assert!((u[i] - want).abs() < 1e-12 * (1.0 + want.abs()));
    }
}

#[test]
fn torques_are_clipped_to_the_effort_limits_and_counted() {
    let cl = arm6_loop(ScenarioKind::Reach, 0.05);
    let p = cl.last_policy().unwrap().clone();
    let model = cl.scenario().model.clone();
    let limits = [0.5; 6];
    let mut low = LowLevel::new(StateMultibody::new(model), Feedback::Zoh, &limits).unwrap();
    let mut u = vec![0.0; 6];
    let clipped = low.command(&p, p.x0.as_slice(), None, &mut u);
    let expect = p.u0.iter().filter(|v| v.abs() > 0.5).count();
    assert_eq!(clipped, expect > 0);
    assert_eq!(low.clipped_entries, expect);
    assert!(u.iter().all(|v| v.abs() <= 0.5));
}

#[test]
fn riccati_gain_in_the_loop_matches_finite_differences_of_re_solved_controls() {
    let mut cl = arm6_loop(ScenarioKind::Reach, 0.6);
    let p = cl.last_policy().unwrap().clone();
    let model = cl.scenario().model.clone();
    let state = StateMultibody::new(model);
    let solver = cl.mpc_mut().solver_mut();
    solver.th_stop = 1e-14;
    let (xs, us): (Vec<DVector<f64>>, Vec<DVector<f64>>) = (solver.xs.clone(), solver.us.clone());
    let h = 1e-5;
    let ndx = state.ndx;
    let mut fd = nalgebra::DMatrix::zeros(6, ndx);
    let mut x = vec![0.0; state.nx];
    for i in 0..ndx {
        let mut u = Vec::new();
        for sign in [1.0, -1.0] {
            let mut dx = vec![0.0; ndx];
            dx[i] = sign * h;
            state.integrate(p.x0.as_slice(), &dx, &mut x);
            solver.problem.set_x0(&x).unwrap();
            let mut wxs = xs.clone();
            wxs[0].copy_from_slice(&x);
            solver.solve(Some(&wxs), Some(&us), 500, false, None).unwrap();
            u.push(solver.us[0].clone());
        }
        fd.set_column(i, &((&u[0] - &u[1]) / (2.0 * h)));
    }
    let err = (&p.k0 - &fd).norm() / fd.norm();
    println!("K_0 of cycle {} vs re-solved OCPs: relative error {err:.3e}", p.cycle);
    assert!(p.cycle > 50, "the loop ran {} cycles", p.cycle);
    // FDDP's Gauss-Newton model neglects the dynamics' curvature, and the loop's K_0 comes from
    // the backward pass at its warm start (tests/python/test_sensitivities.py: a few percent)
    assert!(err < 0.1, "K_0 vs re-solved OCPs: relative error {err:.3}");
}

#[test]
fn bad_low_level_inputs_are_errors() {
    let model = std::sync::Arc::new(memmo_dynamics::load_preset(Preset::TalosArm6, None).unwrap());
    assert!(LowLevel::new(StateMultibody::new(model.clone()), Feedback::Riccati, &[1.0; 5]).is_err());
    assert!(LowLevel::new(StateMultibody::new(model), Feedback::Pd { kp: f64::NAN, kd: 1.0 }, &[1.0; 6]).is_err());
    assert!("fixed:-1".parse::<Latency>().is_err());
    assert!("bogus".parse::<Feedback>().is_err());
    assert_eq!("fixed:5".parse::<Latency>().unwrap().ticks(0.0, 0.0005), 10);
    assert_eq!(Latency::Measured.ticks(0.00071, 0.0005), 2);
    assert_eq!(Latency::Measured.ticks(0.0, 0.0005), 1);
    assert_eq!(Latency::None.ticks(1.0, 0.0005), 0);
}

#[test]
fn the_plant_thread_gives_the_same_simulation_as_the_serial_loop() {
    let run = |plant_thread: bool| {
        let s = Scenario::build(&ScenarioOptions { kind: ScenarioKind::Avoid, preset: Preset::TalosArm6, ..ScenarioOptions::default() }).unwrap();
        let o = LoopOptions { duration: 0.3, latency: Latency::Fixed(0.003), plant_thread: Some(plant_thread), ..LoopOptions::default() };
        let mut cl = ClosedLoop::new(s, o).unwrap();
        let (rec, err) = cl.run();
        assert!(err.is_none(), "{err:?}");
        rec
    };
    let (a, b) = (run(false), run(true));
    assert_eq!(a.t.len(), 600);
    assert_eq!(a.x, b.x, "states differ");
    assert_eq!(a.tau, b.tau, "torques differ");
    assert_eq!(a.policy_cycle, b.policy_cycle);
}

#[test]
fn the_hand_task_is_released_from_the_last_knot_backwards() {
    let s = Scenario::build(&ScenarioOptions { kind: ScenarioKind::Reach, preset: Preset::TalosArm6, ..ScenarioOptions::default() }).unwrap();
    // 40 cycles of 2 ms after the release at 0.1 s: the terminal knot and 39 running knots
    let o = LoopOptions { duration: 0.18, latency: Latency::Fixed(0.002), release_at: Some(0.1), ..LoopOptions::default() };
    let mut cl = ClosedLoop::new(s, o).unwrap();
    let (rec, err) = cl.run();
    assert!(err.is_none(), "{err:?}");
    let t = cl.mpc().horizon();
    let released = cl.mpc().released();
    let after = rec.cycles.iter().filter(|c| c.cycle > 0 && c.t >= 0.1).count();
    assert_eq!(released, after);
    assert!(released >= 39 && released <= t, "{released} knots released");
    let costs = cl.mpc().costs();
    for k in 0..=t {
        let off = k > t - released;
        assert_eq!(costs.is_active_at(k, "hand").unwrap(), !off, "knot {k}");
    }
}

#[test]
fn the_target_sensitivity_of_a_solve_is_that_of_its_warm_start() {
    // K_r computed inside a one-iteration solve equals the modified backward pass run on its
    // own at the warm start (both on the arm and on the whole body's structured Riccati step)
    for preset in [Preset::TalosArm6, Preset::TalosWb22] {
        let s = Scenario::build(&ScenarioOptions { kind: ScenarioKind::Avoid, preset, ..ScenarioOptions::default() }).unwrap();
        let o = &s.ocp;
        let problem = || memmo_mpc::ShootingProblem::new(o.x0.as_slice(), o.problem.running_models().to_vec(), o.problem.terminal_model().clone()).unwrap();
        // an MPC warm start: the converged solution shifted by one knot, x_0 its second state
        let mut a = memmo_mpc::SolverFDDP::new(problem());
        a.solve(Some(&o.xs), Some(&o.us), 100, false, None).unwrap();
        let t = a.us.len();
        let xs: Vec<DVector<f64>> = (0..=t).map(|k| a.xs[(k + 1).min(t)].clone()).collect();
        let us: Vec<DVector<f64>> = (0..t).map(|k| a.us[(k + 1).min(t - 1)].clone()).collect();
        a.problem.set_x0(xs[0].as_slice()).unwrap();
        let mut b = memmo_mpc::SolverFDDP::new(problem());
        b.problem.set_x0(xs[0].as_slice()).unwrap();
        b.set_candidate(&xs, &us, false).unwrap();
        let reference = b.target_sensitivity("hand").unwrap();
        a.sensitivity = Some("hand".into());
        a.solve(Some(&xs), Some(&us), 1, false, None).unwrap();
        let kr = a.kr0.clone().unwrap();
        let err = (&kr - &reference).norm() / reference.norm();
        assert!(err < 1e-12, "{}: K_r in the solve vs at the warm start: {err:.2e}", preset.name());
    }
}
