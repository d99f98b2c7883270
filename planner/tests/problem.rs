//! Pure-Rust checks of the problems: constraint Jacobian vs finite differences, projection,
//! goal sampling, post-processing and quasi-static torques.

use memmo_dynamics::{Preset, RobotFiles};
use memmo_planner::problem::{resample, x_to_q_into};
use memmo_planner::{Kind, Problem, ProblemOptions};
use nalgebra::DMatrix;
use rand::SeedableRng;

/// The problem of a preset. The robot files are part of the test environment (scripts/setup
/// installs example-robot-data): missing, they fail the test instead of skipping it.
fn problem(p: Preset) -> Problem {
    if let Err(e) = RobotFiles::find_talos() {
        panic!("example-robot-data not found ({e}): the planner tests need the Talos files");
    }
    Problem::new(p, None, ProblemOptions::for_preset(p)).expect("problem")
}

#[test]
fn arm6_model_and_validity() {
    let p = problem(Preset::TalosArm6);
    assert_eq!(p.kind, Kind::Arm6);
    eprintln!(
        "arm6: {} bodies, {} self pairs, {} pole bodies, dropped {:?}",
        p.collision.bodies.len(),
        p.collision.self_pairs.len(),
        p.collision.pole_bodies.len(),
        p.collision.dropped_pairs
    );
    let mut ws = p.workspace();
    let x0 = p.x0.clone();
    assert!(p.is_valid(&mut ws, &x0));
    // timing of the validity check on random states
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut xs = Vec::new();
    for _ in 0..2000 {
        xs.push((0..6).map(|k| rand::Rng::random_range(&mut rng, p.lo[k]..p.hi[k])).collect::<Vec<f64>>());
    }
    let t = std::time::Instant::now();
    let nvalid = xs.iter().filter(|x| p.is_valid(&mut ws, x)).count();
    let dt = t.elapsed().as_secs_f64() / xs.len() as f64;
    eprintln!("arm6 validity: {:.2} us per check, {:.1} % valid", dt * 1e6, 100.0 * nvalid as f64 / xs.len() as f64);
    // IK goals for a target in front
    let target = p.target_world(&[0.65, 0.1, 0.0]);
    let (goals, why) = p.goals(&mut ws, &target, &mut rng).unwrap();
    assert!(why.is_none(), "{why:?}");
    for g in &goals {
        assert!(p.hand_error(&mut ws, g, &target).unwrap() < 1e-4);
    }
    // post-processing of a short move in free space (valid at both ends and in between): a
    // trajectory on the OCP grid, at rest at the start
    let mut near = p.x0.clone();
    near[0] += 0.05;
    assert!(p.is_valid(&mut ws, &near));
    let path = vec![p.x0.clone(), near];
    let tr = p.postprocess(&mut ws, &path).unwrap().expect("a 0.05 rad move from half_sitting post-processes");
    assert_eq!(tr.xs.len(), 101);
    assert_eq!(tr.us.len(), 100);
    assert_eq!(tr.xs[0].len(), 12);
    assert!(tr.xs[0][6..].iter().all(|v| *v == 0.0));
}

#[test]
fn wb22_constraint_jacobian_and_projection() {
    let p = problem(Preset::TalosWb22);
    eprintln!("wb22: {} bodies, {} self pairs, dropped {:?}", p.collision.bodies.len(), p.collision.self_pairs.len(), p.collision.dropped_pairs);
    let mut ws = p.workspace();
    let n = p.dim();
    assert_eq!(n, 28);
    let x0 = p.x0.clone();
    let mut f = [0.0; 12];
    p.constraint_f(&mut ws, &x0, &mut f).unwrap();
    assert!(f.iter().all(|v| v.abs() < 1e-12), "{f:?}");
    assert!(p.is_valid(&mut ws, &x0));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..10 {
        let x: Vec<f64> = (0..n).map(|k| x0[k] + 0.2 * rand::Rng::random_range(&mut rng, -1.0..1.0)).collect();
        let mut j = DMatrix::zeros(12, n);
        p.constraint_jacobian(&mut ws, &x, &mut j).unwrap();
        let h = 1e-6;
        for c in 0..n {
            let mut xp = x.clone();
            let mut xm = x.clone();
            xp[c] += h;
            xm[c] -= h;
            let (mut fp, mut fm) = ([0.0; 12], [0.0; 12]);
            p.constraint_f(&mut ws, &xp, &mut fp).unwrap();
            p.constraint_f(&mut ws, &xm, &mut fm).unwrap();
            for r in 0..12 {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                assert!((fd - j[(r, c)]).abs() < 1e-6 * (1.0 + fd.abs()), "J[{r},{c}] {} vs fd {fd}", j[(r, c)]);
            }
        }
        let mut y = x.clone();
        assert!(p.project(&mut ws, &mut y, 1e-10, 50).unwrap());
        assert!(p.constraint_distance(&mut ws, &y).unwrap() < 1e-10);
    }
    // timing
    let t = std::time::Instant::now();
    let mut ok = 0;
    for _ in 0..200 {
        let mut x: Vec<f64> = (0..n).map(|k| x0[k] + 0.3 * rand::Rng::random_range(&mut rng, -1.0..1.0)).collect();
        ok += p.project(&mut ws, &mut x, 1e-4, 50).unwrap() as usize;
    }
    eprintln!("wb22 project: {:.1} us, {ok}/200 converged", t.elapsed().as_secs_f64() / 200.0 * 1e6);
    let t = std::time::Instant::now();
    for _ in 0..2000 {
        p.is_valid(&mut ws, &x0);
    }
    eprintln!("wb22 validity: {:.2} us", t.elapsed().as_secs_f64() / 2000.0 * 1e6);
    // goals
    let target = p.target_world(&[0.65, 0.1, 0.0]);
    let t = std::time::Instant::now();
    let (goals, why) = p.goals(&mut ws, &target, &mut rng).unwrap();
    eprintln!("wb22 goals: {} in {:.1} ms ({why:?})", goals.len(), t.elapsed().as_secs_f64() * 1e3);
    assert!(!goals.is_empty());
    for g in &goals {
        assert!(p.hand_error(&mut ws, g, &target).unwrap() < 1e-3);
        assert!(p.constraint_distance(&mut ws, g).unwrap() < 1e-8);
    }
    // quasi-static torques have a vanishing base residual
    let mut q = vec![0.0; 29];
    x_to_q_into(&goals[0], &mut q);
    let (u, res) = p.quasi_static_torque(&mut ws, &q).unwrap();
    assert_eq!(u.len(), 22);
    assert!(res < 1e-9, "{res}");
    // densify + postprocess of the vertex path start -> goal
    let path = vec![p.x0.clone(), goals[0].clone()];
    let out = p.postprocess(&mut ws, &path).unwrap();
    match out {
        Ok(tr) => {
            assert_eq!(tr.xs.len(), 101);
            assert!(tr.foot_residual < 1e-4);
        }
        Err(why) => eprintln!("straight line invalid: {why}"),
    }
    let _ = resample(&path, 3);
}
