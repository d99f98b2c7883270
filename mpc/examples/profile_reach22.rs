//! Profiling driver: the anchors' reach22 problem, timing calc / calcDiff / backward / forward.
use memmo_dynamics as md;
use memmo_mpc::residual::*;
use memmo_mpc::*;
use nalgebra::DVector;
use std::sync::Arc;
use std::time::Instant;

fn main() -> Result<()> {
    let model = Arc::new(md::load_preset(md::Preset::TalosWb22, None)?);
    let state = StateMultibody::new(model.clone());
    let q0 = model.reference_configuration("half_sitting")?.clone();
    let nv = model.nv;
    let mut x0 = DVector::zeros(model.nq + nv);
    x0.rows_mut(0, model.nq).copy_from(&q0);
    let mut data = md::Data::new(&model);
    md::frames_forward_kinematics(&model, &mut data, q0.as_slice())?;
    let com0 = md::center_of_mass(&model, &mut data, q0.as_slice())?;
    md::frames_forward_kinematics(&model, &mut data, q0.as_slice())?;
    let hand = model.frame_id("gripper_left_joint")?;
    let (lf, rf) = (model.frame_id("left_sole_link")?, model.frame_id("right_sole_link")?);
    let target = data.o_mf[hand].translation + md::spatial::Vec3::new(0.2, 0.1, 0.1);
    let mut wx = vec![0.0; 3];
    wx.extend([10000.0; 3]);
    wx.extend([500.0; 14]);
    wx.extend([50.0; 4]);
    wx.extend([500.0; 4]);
    wx.extend([10.0; 20]);
    wx.extend([1.0; 4]);
    wx.extend([10.0; 4]);
    let nu = nv - 6;
    let mut lb = vec![-1e10; 6];
    let mut ub = vec![1e10; 6];
    for k in 7..model.nq {
        lb.push(model.lower_position_limit[k]);
        ub.push(model.upper_position_limit[k]);
    }
    for k in 0..nv {
        let v = model.velocity_limit[k].min(1e10);
        lb.push(-v);
        ub.push(v);
    }
    let neutral = state.zero();
    let costs = |terminal: bool| -> Result<Arc<CostModelSum>> {
        let mut c = CostModelSum::new();
        c.add_cost(
            "xreg",
            CostModelResidual::new(Arc::new(ResidualState::new(&state, x0.as_slice())?), Activation::WeightedQuad(DVector::from_vec(wx.clone())))?,
            0.02,
        )?;
        c.add_cost(
            "hand",
            CostModelResidual::new(
                Arc::new(ResidualFrameTranslation::new(&model, hand, [target.x, target.y, target.z])?),
                Activation::QuadFlatLog { alpha: 0.04 },
            )?,
            if terminal { 250.0 } else { 25.0 },
        )?;
        c.add_cost("com", CostModelResidual::quad(Arc::new(ResidualCoMPosition::new([com0.x, com0.y, com0.z])?)), 500.0)?;
        if !terminal {
            c.add_cost("ureg", CostModelResidual::quad(Arc::new(ResidualControl::new(&vec![0.0; nu])?)), 0.001)?;
            c.add_cost(
                "limits",
                CostModelResidual::new(
                    Arc::new(ResidualState::new(&state, neutral.as_slice())?),
                    Activation::QuadraticBarrier { lb: DVector::from_vec(lb.clone()), ub: DVector::from_vec(ub.clone()) },
                )?,
                1000.0,
            )?;
        }
        Ok(Arc::new(c))
    };
    let contacts = || -> Result<Arc<ContactModelMultiple>> {
        let mut cm = ContactModelMultiple::new();
        for f in [lf, rf] {
            cm.add_contact(&model, &model.frames[f].name, md::Contact::six_d(&model.frames[f].name, f, data.o_mf[f], [0.0, 50.0]), true)?;
        }
        Ok(Arc::new(cm))
    };
    let run = Arc::new(IntegratedActionModelEuler::new(
        Arc::new(DifferentialActionModel::contact(state.clone(), Actuation::FloatingBase, contacts()?, costs(false)?, 0.0)?),
        0.01,
    )?);
    let ter = Arc::new(IntegratedActionModelEuler::new(
        Arc::new(DifferentialActionModel::contact(state.clone(), Actuation::FloatingBase, contacts()?, costs(true)?, 0.0)?),
        0.0,
    )?);
    let t = 100;
    let prob = ShootingProblem::new(x0.as_slice(), vec![run; t], ter)?;
    let mut s = SolverFDDP::new(prob);
    let mut d2 = md::Data::new(&model);
    let g = md::rnea(&model, &mut d2, q0.as_slice(), &vec![0.0; nv], &vec![0.0; nv])?.clone();
    let ug = DVector::from_column_slice(&g.as_slice()[6..]);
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
