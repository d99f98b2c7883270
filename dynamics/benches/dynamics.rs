//! Criterion benches of the dynamics algorithms on the Talos presets, with the methodology of the
//! Pinocchio anchor (`../shared/anchors/pin_bench.cpp`): 256 pregenerated random states per model
//! (configuration uniform within the limits, v, a, tau ~ N(0, 1)); every timed iteration runs one
//! call on the next state, cycling through the 256 states; single thread.
//!
//! Results land in `$CARGO_TARGET_DIR/criterion/<model>/<algorithm>/new/estimates.json`;
//! `scripts/bench-dynamics` reads their medians and compares them with the anchor.
//!
//! Sampling follows the anchor too: many short samples of equal length (Criterion's flat
//! sampling, ~100-200 us each, like the anchor's batches of 64 calls), so that the median is
//! robust to the preemptions of a shared machine. `MEMMO_BENCH_QUICK=1` shortens warm-up and
//! measurement (for smoke runs).

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode};
use memmo_dynamics as md;
use memmo_dynamics::{Contact, ContactData, Data, Model, Preset, ReferenceFrame};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::time::Duration;

const NSTATES: usize = 256;

struct States {
    q: Vec<DVector<f64>>,
    v: Vec<DVector<f64>>,
    a: Vec<DVector<f64>>,
    tau: Vec<DVector<f64>>,
}

fn randn(rng: &mut StdRng, n: usize) -> DVector<f64> {
    // Box-Muller
    DVector::from_fn(n, |_, _| {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    })
}

fn states(model: &Model, seed: u64) -> States {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut s = States { q: vec![], v: vec![], a: vec![], tau: vec![] };
    for _ in 0..NSTATES {
        s.q.push(md::random_configuration(model, &mut rng).expect("finite limits"));
        s.v.push(randn(&mut rng, model.nv));
        s.a.push(randn(&mut rng, model.nv));
        s.tau.push(randn(&mut rng, model.nv));
    }
    s
}

/// Times `f(state index)`, cycling through the states.
fn run<F: FnMut(usize)>(c: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>, name: &str, mut f: F) {
    c.bench_function(name, |b| {
        let mut i = 0usize;
        b.iter(|| {
            f(i);
            i += 1;
            if i == NSTATES {
                i = 0;
            }
        })
    });
}

fn bench_model(c: &mut Criterion, preset: Preset, contacts: bool) {
    let model = md::load_preset(preset, None).expect("Talos files from example-robot-data (run scripts/setup)");
    let m = &model;
    let s = states(m, 42);
    let mut d = Data::new(m);
    let mut g = c.benchmark_group(preset.name());
    g.sampling_mode(SamplingMode::Flat);

    run(&mut g, "fk_frames", |i| {
        md::frames_forward_kinematics(m, &mut d, s.q[i].as_slice()).unwrap();
        black_box(&d.o_mf);
    });
    let hand = m.frame_id("gripper_left_joint").unwrap();
    let mut jac = DMatrix::zeros(6, m.nv);
    run(&mut g, "frame_jacobian", |i| {
        md::compute_frame_jacobian(m, &mut d, s.q[i].as_slice(), hand, ReferenceFrame::Local, &mut jac).unwrap();
        black_box(&jac);
    });
    run(&mut g, "com", |i| {
        black_box(md::center_of_mass(m, &mut d, s.q[i].as_slice()).unwrap());
    });
    run(&mut g, "rnea", |i| {
        black_box(md::rnea(m, &mut d, s.q[i].as_slice(), s.v[i].as_slice(), s.a[i].as_slice()).unwrap());
    });
    run(&mut g, "crba", |i| {
        black_box(md::crba(m, &mut d, s.q[i].as_slice()).unwrap());
    });
    run(&mut g, "aba", |i| {
        black_box(md::aba(m, &mut d, s.q[i].as_slice(), s.v[i].as_slice(), s.tau[i].as_slice()).unwrap());
    });
    run(&mut g, "rnea_derivatives", |i| {
        md::compute_rnea_derivatives(m, &mut d, s.q[i].as_slice(), s.v[i].as_slice(), s.a[i].as_slice()).unwrap();
        black_box(&d.dtau_dq);
    });
    run(&mut g, "aba_derivatives", |i| {
        md::compute_aba_derivatives(m, &mut d, s.q[i].as_slice(), s.v[i].as_slice(), s.tau[i].as_slice()).unwrap();
        black_box(&d.ddq_dq);
    });
    if contacts {
        let q0 = m.reference_configuration("half_sitting").unwrap().clone();
        md::frames_forward_kinematics(m, &mut d, q0.as_slice()).unwrap();
        let feet: Vec<Contact> = ["left_sole_link", "right_sole_link"]
            .iter()
            .map(|n| {
                let f = m.frame_id(n).unwrap();
                Contact::six_d(n, f, d.o_mf[f], [0.0, 50.0])
            })
            .collect();
        let mut cd = ContactData::new(m, &feet);
        run(&mut g, "contact_dynamics", |i| {
            md::contact_dynamics(m, &mut d, &feet, &mut cd, s.q[i].as_slice(), s.v[i].as_slice(), s.tau[i].as_slice(), 0.0).unwrap();
            black_box(&cd.ddq);
        });
        run(&mut g, "contact_dynamics_derivatives", |i| {
            let (q, v) = (s.q[i].as_slice(), s.v[i].as_slice());
            md::contact_dynamics(m, &mut d, &feet, &mut cd, q, v, s.tau[i].as_slice(), 0.0).unwrap();
            md::contact_dynamics_derivatives(m, &mut d, &feet, &mut cd, q, v).unwrap();
            black_box(&cd.ddq_dq);
        });
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
    bench_model(c, Preset::TalosArm6, false);
    bench_model(c, Preset::TalosWb22, true);
    bench_model(c, Preset::TalosLegs14, true);
}

fn config() -> Criterion {
    let quick = std::env::var("MEMMO_BENCH_QUICK").is_ok_and(|v| v == "1");
    let (warm, meas, samples) = if quick { (0.2, 0.05, 301) } else { (0.5, 0.1, 501) };
    Criterion::default()
        .sample_size(samples)
        .nresamples(20_000)
        .warm_up_time(Duration::from_secs_f64(warm))
        .measurement_time(Duration::from_secs_f64(meas))
        .without_plots()
        .configure_from_args()
}

criterion_group! {
    name = dynamics;
    config = config();
    targets = benches
}
criterion_main!(dynamics);
