//! Profiling driver: the anchors' reach22 problem, timing calc / calcDiff / backward / forward,
//! then one knot's calc / calcDiff and the contact dynamics repeated on the same data (cache hot),
//! to separate the arithmetic from the cost of visiting 101 knots' data.
use memmo_dynamics as md;
use memmo_mpc::residual::*;
use memmo_mpc::*;
use nalgebra::DVector;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Counts the bytes allocated (and not freed), to size one knot's data.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size(), Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static ALLOC: Counting = Counting;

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
    let live0 = LIVE.load(Ordering::Relaxed);
    let prob = ShootingProblem::new(x0.as_slice(), vec![run; t], ter)?;
    let live1 = LIVE.load(Ordering::Relaxed);
    let mut s = SolverFDDP::new(prob);
    let live2 = LIVE.load(Ordering::Relaxed);
    let kb = |b: usize| b as f64 / 1024.0 / (t + 1) as f64;
    println!("data per knot: problem {:.0} KiB, solver {:.0} KiB", kb(live1 - live0), kb(live2 - live1));
    {
        let l0 = LIVE.load(Ordering::Relaxed);
        let pin = md::Data::new(&model);
        let l1 = LIVE.load(Ordering::Relaxed);
        println!("  of which the dynamics Data: {:.0} KiB", (l1 - l0) as f64 / 1024.0);
        drop(pin);
    }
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
    {
        // one knot's data, 100 times in a row: its buffers stay in L1/L2
        let model0 = s.problem.running_models()[0].clone();
        let d0 = &mut s.problem.running_datas[0];
        time("knot 0 calc x100 (hot)", &mut || {
            for _ in 0..100 {
                model0.calc(d0, xs[0].as_slice(), us[0].as_slice()).ok();
            }
        });
        time("knot 0 calcDiff x100 (hot)", &mut || {
            for _ in 0..100 {
                model0.calc_diff(d0, xs[0].as_slice(), us[0].as_slice()).ok();
            }
        });
        let feet: Vec<md::Contact> = [lf, rf].iter().map(|&f| md::Contact::six_d(&model.frames[f].name, f, data.o_mf[f], [0.0, 50.0])).collect();
        let mut cd = md::ContactData::new(&model, &feet);
        let mut dd = md::Data::new(&model);
        let tau: Vec<f64> = (0..nv).map(|k| if k < 6 { 0.0 } else { us[0][k - 6] }).collect();
        let (q, v) = (&xs[0].as_slice()[..model.nq], &xs[0].as_slice()[model.nq..]);
        time("contact_dynamics x100 (hot)", &mut || {
            for _ in 0..100 {
                md::contact_dynamics(&model, &mut dd, &feet, &mut cd, q, v, &tau, 0.0).ok();
            }
        });
        time("contact_dynamics_derivatives x100 (hot)", &mut || {
            for _ in 0..100 {
                md::contact_dynamics_derivatives(&model, &mut dd, &feet, &mut cd, q, v).ok();
            }
        });
    }
    time("one iteration", &mut || {
        s.solve(Some(&xs), Some(&us), 1, false, None).ok();
    });
    Ok(())
}
