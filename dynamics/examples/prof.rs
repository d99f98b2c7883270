//! Profiling driver (not a benchmark): `prof <preset> <algorithm> <iterations>`.
use memmo_dynamics as md;
use memmo_dynamics::{Contact, ContactData, Data, Preset, ReferenceFrame};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn randn(rng: &mut StdRng, n: usize) -> DVector<f64> {
    DVector::from_fn(n, |_, _| {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let p: Preset = args[1].parse().unwrap();
    let alg = args[2].as_str();
    let iters: usize = args[3].parse().unwrap();
    let m = &md::load_preset(p, None).unwrap();
    let mut rng = StdRng::seed_from_u64(42);
    let n = 256;
    let qs: Vec<_> = (0..n).map(|_| md::random_configuration(m, &mut rng).unwrap()).collect();
    let vs: Vec<_> = (0..n).map(|_| randn(&mut rng, m.nv)).collect();
    let taus: Vec<_> = (0..n).map(|_| randn(&mut rng, m.nv)).collect();
    let mut d = Data::new(m);
    let hand = m.frame_id("gripper_left_joint").unwrap();
    let mut jac = DMatrix::zeros(6, m.nv);
    let q0 = m.reference_configuration("half_sitting").unwrap().clone();
    md::frames_forward_kinematics(m, &mut d, q0.as_slice()).unwrap();
    let feet: Vec<Contact> =
        ["left_sole_link", "right_sole_link"].iter().filter_map(|nm| m.frame_id(nm).ok().map(|f| Contact::six_d(nm, f, d.o_mf[f], [0.0, 50.0]))).collect();
    let mut cd = ContactData::new(m, &feet);
    let mut batches: Vec<f64> = Vec::new();
    let mut t0 = std::time::Instant::now();
    let tstart = t0;
    for it in 0..iters {
        if it % 64 == 0 && it > 0 {
            let t1 = std::time::Instant::now();
            batches.push((t1 - t0).as_secs_f64() / 64.0 * 1e6);
            t0 = t1;
        }
        let i = it % n;
        let (q, v, t) = (qs[i].as_slice(), vs[i].as_slice(), taus[i].as_slice());
        match alg {
            "fk" => md::frames_forward_kinematics(m, &mut d, q).unwrap(),
            "fk0" => md::forward_kinematics(m, &mut d, q).unwrap(),
            "sincos" => {
                let mut s = 0.0;
                for x in q {
                    let (a, b) = x.sin_cos();
                    s += a + b;
                }
                black_box(s);
            }
            "jac" => md::compute_frame_jacobian(m, &mut d, q, hand, ReferenceFrame::Local, &mut jac).unwrap(),
            "com" => {
                black_box(md::center_of_mass(m, &mut d, q).unwrap());
            }
            "rnea" => {
                black_box(md::rnea(m, &mut d, q, v, t).unwrap());
            }
            "crba" => {
                black_box(md::crba(m, &mut d, q).unwrap());
            }
            "aba" => {
                black_box(md::aba(m, &mut d, q, v, t).unwrap());
            }
            "minv" => {
                black_box(md::compute_minverse(m, &mut d, q).unwrap());
            }
            "rnead" => md::compute_rnea_derivatives(m, &mut d, q, v, t).unwrap(),
            "abad" => md::compute_aba_derivatives(m, &mut d, q, v, t).unwrap(),
            "cd" => md::contact_dynamics(m, &mut d, &feet, &mut cd, q, v, t, 0.0).unwrap(),
            "cdd" => {
                md::contact_dynamics(m, &mut d, &feet, &mut cd, q, v, t, 0.0).unwrap();
                md::contact_dynamics_derivatives(m, &mut d, &feet, &mut cd, q, v).unwrap();
            }
            _ => panic!("unknown algorithm {alg}"),
        }
        black_box(&d);
    }
    let dt = tstart.elapsed().as_secs_f64() / iters as f64 * 1e6;
    batches.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let med = if batches.is_empty() { dt } else { batches[batches.len() / 2] };
    let mn = batches.first().copied().unwrap_or(dt);
    println!("{} {} mean {:.3} median {:.3} min {:.3} us/call", args[1], alg, dt, med, mn);
}
