//! Profiling driver: the anchors' reach6 problem (no collision), timing calc / calcDiff / backward / forward.
use memmo_dynamics as md;
use memmo_mpc::residual::*;
use memmo_mpc::*;
use nalgebra::DVector;
use std::sync::Arc;
use std::time::Instant;

fn main() -> Result<()> {
    let model = Arc::new(md::load_preset(md::Preset::TalosArm6, None)?);
    let state = StateMultibody::new(model.clone());
    let q0 = model.reference_configuration("half_sitting")?.clone();
    let nv = model.nv;
    let mut x0 = DVector::zeros(model.nq + nv);
    x0.rows_mut(0, model.nq).copy_from(&q0);
    let hand = model.frame_id("gripper_left_joint")?;
    let mut lb = vec![];
    let mut ub = vec![];
    for k in 0..model.nq {
        lb.push(model.lower_position_limit[k]);
        ub.push(model.upper_position_limit[k]);
    }
    for k in 0..nv {
        lb.push(-model.velocity_limit[k]);
        ub.push(model.velocity_limit[k]);
    }
    let neutral = state.zero();
    let costs = |terminal: bool| -> Result<Arc<CostModelSum>> {
        let mut c = CostModelSum::new();
        c.add_cost("xreg", CostModelResidual::quad(Arc::new(ResidualState::new(&state, x0.as_slice())?)), 0.02)?;
        c.add_cost(
            "hand",
            CostModelResidual::quad(Arc::new(ResidualFrameTranslation::new(&model, hand, [0.4, 0.3, 0.0])?)),
            if terminal { 50.0 } else { 5.0 },
        )?;
        c.add_cost(
            "limits",
            CostModelResidual::new(
                Arc::new(ResidualState::new(&state, neutral.as_slice())?),
                Activation::QuadraticBarrier { lb: DVector::from_vec(lb.clone()), ub: DVector::from_vec(ub.clone()) },
            )?,
            1000.0,
        )?;
        if !terminal {
            c.add_cost("ureg", CostModelResidual::quad(Arc::new(ResidualControlGrav::new(nv))), 0.01)?;
        }
        Ok(Arc::new(c))
    };
    let run = Arc::new(IntegratedActionModelEuler::new(Arc::new(DifferentialActionModel::free(state.clone(), Actuation::Full, costs(false)?)?), 0.01)?);
    let ter = Arc::new(IntegratedActionModelEuler::new(Arc::new(DifferentialActionModel::free(state.clone(), Actuation::Full, costs(true)?)?), 0.0)?);
    let t = 100;
    let prob = ShootingProblem::new(x0.as_slice(), vec![run; t], ter)?;
    let mut s = SolverFDDP::new(prob);
    let mut d2 = md::Data::new(&model);
    let g = md::rnea(&model, &mut d2, q0.as_slice(), &vec![0.0; nv], &vec![0.0; nv])?.clone();
    let ug = g.clone();
    let xs = vec![x0.clone(); t + 1];
    let us = vec![ug.clone(); t];
    let t0 = Instant::now();
    let conv = s.solve(Some(&xs), Some(&us), 200, false, None)?;
    println!("cold: conv {conv} iter {} cost {} in {:.1} ms", s.iter, s.cost, t0.elapsed().as_secs_f64() * 1e3);
    let (xs, us) = (s.xs.clone(), s.us.clone());
    let reps = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let time = |name: &str, f: &mut dyn FnMut()| {
        let t0 = Instant::now();
        for _ in 0..reps {
            f();
        }
        println!("{name}: {:.3} ms", t0.elapsed().as_secs_f64() * 1e3 / reps as f64);
    };
    time("calc", &mut || {
        s.problem.calc(&xs, &us).ok();
    });
    time("calcDiff", &mut || {
        s.problem.calc_diff(&xs, &us).ok();
    });
    time("backward", &mut || {
        s.backward_pass().ok();
    });
    time("forward", &mut || {
        s.forward_pass(1.0).ok();
    });
    time("one iteration", &mut || {
        s.solve(Some(&xs), Some(&us), 1, false, None).ok();
    });
    Ok(())
}
