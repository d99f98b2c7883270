//! Integration tests of the dynamics crate: finite-difference checks of every derivative,
//! Lie-group identities, reduced-model consistency, and bad input (typed errors, no panics).
//! Cross-checks against Pinocchio itself live in `tests/python`.

use memmo_dynamics as md;
use memmo_dynamics::spatial::{log6, Vec3};
use memmo_dynamics::{Arg, Contact, ContactData, Data, DynamicsError, Model, Preset, ReferenceFrame};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::sync::OnceLock;

fn preset(p: Preset) -> &'static Model {
    static ARM: OnceLock<Model> = OnceLock::new();
    static WB: OnceLock<Model> = OnceLock::new();
    static LEGS: OnceLock<Model> = OnceLock::new();
    static FULL: OnceLock<Model> = OnceLock::new();
    let cell = match p {
        Preset::TalosArm6 => &ARM,
        Preset::TalosWb22 => &WB,
        Preset::TalosLegs14 => &LEGS,
        Preset::TalosFull => &FULL,
    };
    cell.get_or_init(|| md::load_preset(p, None).expect("Talos files from example-robot-data (run scripts/setup)"))
}

fn talos_urdf_text() -> String {
    let f = md::RobotFiles::find_talos().expect("example-robot-data");
    std::fs::read_to_string(f.urdf).expect("read urdf")
}

fn randn(rng: &mut StdRng, n: usize) -> DVector<f64> {
    DVector::from_fn(n, |_, _| {
        // Box-Muller
        let u1: f64 = rng.random::<f64>().max(1e-12);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    })
}

fn state(m: &Model, rng: &mut StdRng) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
    let q = md::random_configuration(m, rng).expect("finite limits");
    (q, randn(rng, m.nv), randn(rng, m.nv))
}

fn plus(m: &Model, q: &DVector<f64>, k: usize, h: f64) -> DVector<f64> {
    let mut dv = DVector::zeros(m.nv);
    dv[k] = h;
    md::integrate(m, q.as_slice(), dv.as_slice()).unwrap()
}

/// Central difference of `f` along the tangent direction `k` of q.
fn fd_q(m: &Model, q: &DVector<f64>, k: usize, f: &mut dyn FnMut(&DVector<f64>) -> DVector<f64>) -> DVector<f64> {
    let h = 1e-6;
    (f(&plus(m, q, k, h)) - f(&plus(m, q, k, -h))) / (2.0 * h)
}

fn fd_vec(x: &DVector<f64>, k: usize, f: &mut dyn FnMut(&DVector<f64>) -> DVector<f64>) -> DVector<f64> {
    let h = 1e-6;
    let mut xp = x.clone();
    xp[k] += h;
    let mut xm = x.clone();
    xm[k] -= h;
    (f(&xp) - f(&xm)) / (2.0 * h)
}

fn assert_col_close(a: &DVector<f64>, b: &DVector<f64>, tol: f64, what: &str) {
    let scale = 1.0 + b.amax().max(a.amax());
    let err = (a - b).amax();
    assert!(err <= tol * scale, "{what}: |fd - analytic| = {err:.3e} (scale {scale:.3e})");
}

const FD_TOL: f64 = 2e-6;

/// Global allocator that counts allocations per thread, so that the hot-path test below can
/// assert "no allocation" while the other tests run in parallel on other threads.
mod counting_alloc {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    thread_local! {
        // `const` initialisation: no lazy setup, hence no allocation inside the allocator.
        static COUNT: Cell<u64> = const { Cell::new(0) };
    }

    pub struct Counting;

    // SAFETY: forwards every request unchanged to the system allocator; the thread-local
    // counter is a plain `Cell` with constant initialisation and no destructor.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            unsafe { System.alloc(layout) }
        }
        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            unsafe { System.alloc_zeroed(layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            COUNT.with(|c| c.set(c.get() + 1));
            unsafe { System.realloc(ptr, layout, new_size) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    /// Allocations made by this thread so far.
    pub fn count() -> u64 {
        COUNT.with(|c| c.get())
    }
}

#[global_allocator]
static ALLOCATOR: counting_alloc::Counting = counting_alloc::Counting;

/// Runs `f` and returns the number of heap allocations it made on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    let before = counting_alloc::count();
    f();
    counting_alloc::count() - before
}

#[test]
fn hot_paths_do_not_allocate() {
    for p in [Preset::TalosArm6, Preset::TalosWb22, Preset::TalosLegs14] {
        let m = preset(p);
        let mut d = Data::new(m);
        let mut rng = StdRng::seed_from_u64(11);
        let (q, v, a) = state(m, &mut rng);
        let tau = randn(&mut rng, m.nv);
        let (q, v, a, tau) = (q.as_slice(), v.as_slice(), a.as_slice(), tau.as_slice());
        let fext: Vec<md::Force> = (0..m.njoints()).map(|i| md::Force::new(Vec3::new(0.1 * i as f64, -0.2, 0.3), Vec3::new(0.05, 0.0, -0.1))).collect();
        let hand = m.frame_id("gripper_left_joint").unwrap();
        let mut jac = DMatrix::zeros(6, m.nv);
        let mut fad = md::FrameAccelerationDerivatives::new(m);
        // contacts: both soles (6D, one with a position gain) on the floating bases, a 3D
        // contact on the hand of the fixed-base arm
        let q0 = m.reference_configuration("half_sitting").unwrap().clone();
        md::frames_forward_kinematics(m, &mut d, q0.as_slice()).unwrap();
        let contacts: Vec<Contact> = if m.has_free_flyer() {
            let (l, r) = (m.frame_id("left_sole_link").unwrap(), m.frame_id("right_sole_link").unwrap());
            vec![Contact::six_d("left", l, d.o_mf[l], [5.0, 50.0]), Contact::six_d("right", r, d.o_mf[r], [0.0, 50.0])]
        } else {
            vec![Contact::three_d("hand", hand, d.o_mf[hand].translation, [5.0, 50.0])]
        };
        let mut cd = ContactData::new(m, &contacts);
        let name = p.name();
        let mut check = |what: &str, f: &mut dyn FnMut(&mut Data, &mut ContactData)| {
            f(&mut d, &mut cd); // warm-up (lazy statics, first-call paths)
            let n = allocations(|| f(&mut d, &mut cd));
            assert_eq!(n, 0, "{name}: {what} allocated {n} times");
        };
        check("forward_kinematics", &mut |d, _| md::forward_kinematics(m, d, q).unwrap());
        check("forward_kinematics_va", &mut |d, _| md::forward_kinematics_va(m, d, q, v, a).unwrap());
        check("update_frame_placements", &mut |d, _| md::update_frame_placements(m, d));
        check("frames_forward_kinematics", &mut |d, _| md::frames_forward_kinematics(m, d, q).unwrap());
        check("compute_frame_jacobian", &mut |d, _| md::compute_frame_jacobian(m, d, q, hand, ReferenceFrame::Local, &mut jac).unwrap());
        check("compute_joint_jacobians + frame_jacobian", &mut |d, _| {
            md::compute_joint_jacobians(m, d, q).unwrap();
            md::frame_jacobian(m, d, hand, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
        });
        check("center_of_mass", &mut |d, _| {
            md::center_of_mass(m, d, q).unwrap();
            md::center_of_mass_va(m, d, q, v, a).unwrap();
        });
        check("jacobian_center_of_mass", &mut |d, _| {
            md::jacobian_center_of_mass(m, d, q).unwrap();
        });
        check("rnea", &mut |d, _| {
            md::rnea(m, d, q, v, a).unwrap();
            md::rnea_fext(m, d, q, v, a, &fext).unwrap();
            md::nonlinear_effects(m, d, q, v).unwrap();
            md::compute_generalized_gravity(m, d, q).unwrap();
        });
        check("crba", &mut |d, _| {
            md::crba(m, d, q).unwrap();
        });
        check("aba", &mut |d, _| {
            md::aba(m, d, q, v, tau).unwrap();
            md::aba_fext(m, d, q, v, tau, &fext).unwrap();
        });
        check("compute_minverse", &mut |d, _| {
            md::compute_minverse(m, d, q).unwrap();
        });
        check("compute_rnea_derivatives", &mut |d, _| {
            md::compute_rnea_derivatives(m, d, q, v, a).unwrap();
            md::compute_rnea_derivatives_fext(m, d, q, v, a, &fext).unwrap();
        });
        check("compute_aba_derivatives", &mut |d, _| {
            md::compute_aba_derivatives(m, d, q, v, tau).unwrap();
            md::compute_aba_derivatives_fext(m, d, q, v, tau, &fext).unwrap();
        });
        check("kinematics derivatives", &mut |d, _| {
            md::compute_forward_kinematics_derivatives(m, d, q, v, a).unwrap();
            md::frame_acceleration_derivatives(m, d, hand, ReferenceFrame::Local, &mut fad).unwrap();
        });
        check("contact_dynamics + derivatives", &mut |d, cd| {
            md::contact_dynamics(m, d, &contacts, cd, q, v, tau, 0.0).unwrap();
            md::contact_dynamics_derivatives(m, d, &contacts, cd, q, v).unwrap();
        });
    }
}

#[test]
fn rnea_derivatives_match_finite_differences() {
    for p in [Preset::TalosArm6, Preset::TalosWb22] {
        let m = preset(p);
        let mut d = Data::new(m);
        let mut rng = StdRng::seed_from_u64(1);
        for _ in 0..5 {
            let (q, v, a) = state(m, &mut rng);
            md::compute_rnea_derivatives(m, &mut d, q.as_slice(), v.as_slice(), a.as_slice()).unwrap();
            let (dq, dv, da) = (d.dtau_dq.clone(), d.dtau_dv.clone(), d.m.clone());
            let mut d2 = Data::new(m);
            for k in 0..m.nv {
                let c = fd_q(m, &q, k, &mut |qq| md::rnea(m, &mut d2, qq.as_slice(), v.as_slice(), a.as_slice()).unwrap().clone());
                assert_col_close(&c, &dq.column(k).into_owned(), FD_TOL, "dtau_dq");
                let c = fd_vec(&v, k, &mut |vv| md::rnea(m, &mut d2, q.as_slice(), vv.as_slice(), a.as_slice()).unwrap().clone());
                assert_col_close(&c, &dv.column(k).into_owned(), FD_TOL, "dtau_dv");
                let c = fd_vec(&a, k, &mut |aa| md::rnea(m, &mut d2, q.as_slice(), v.as_slice(), aa.as_slice()).unwrap().clone());
                assert_col_close(&c, &da.column(k).into_owned(), FD_TOL, "dtau_da");
            }
        }
    }
}

#[test]
fn aba_derivatives_match_finite_differences() {
    for p in [Preset::TalosArm6, Preset::TalosLegs14] {
        let m = preset(p);
        let mut d = Data::new(m);
        let mut rng = StdRng::seed_from_u64(2);
        for _ in 0..4 {
            let (q, v, tau) = state(m, &mut rng);
            md::compute_aba_derivatives(m, &mut d, q.as_slice(), v.as_slice(), tau.as_slice()).unwrap();
            let (dq, dv, dtau) = (d.ddq_dq.clone(), d.ddq_dv.clone(), d.minv.clone());
            let mut d2 = Data::new(m);
            for k in 0..m.nv {
                let c = fd_q(m, &q, k, &mut |qq| md::aba(m, &mut d2, qq.as_slice(), v.as_slice(), tau.as_slice()).unwrap().clone());
                assert_col_close(&c, &dq.column(k).into_owned(), FD_TOL, "ddq_dq");
                let c = fd_vec(&v, k, &mut |vv| md::aba(m, &mut d2, q.as_slice(), vv.as_slice(), tau.as_slice()).unwrap().clone());
                assert_col_close(&c, &dv.column(k).into_owned(), FD_TOL, "ddq_dv");
                let c = fd_vec(&tau, k, &mut |tt| md::aba(m, &mut d2, q.as_slice(), v.as_slice(), tt.as_slice()).unwrap().clone());
                assert_col_close(&c, &dtau.column(k).into_owned(), FD_TOL, "ddq_dtau");
            }
        }
    }
}

#[test]
fn lie_group_jacobians_match_finite_differences() {
    let m = preset(Preset::TalosWb22);
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..10 {
        let (q, v, _) = state(m, &mut rng);
        let q1 = md::random_configuration(m, &mut rng).unwrap();
        let base = md::integrate(m, q.as_slice(), v.as_slice()).unwrap();
        let jq = md::d_integrate(m, q.as_slice(), v.as_slice(), Arg::Arg0).unwrap();
        let jv = md::d_integrate(m, q.as_slice(), v.as_slice(), Arg::Arg1).unwrap();
        let j0 = md::d_difference(m, q.as_slice(), q1.as_slice(), Arg::Arg0).unwrap();
        let j1 = md::d_difference(m, q.as_slice(), q1.as_slice(), Arg::Arg1).unwrap();
        let d01 = md::difference(m, q.as_slice(), q1.as_slice()).unwrap();
        for k in 0..m.nv {
            // integrate: measure the output in the tangent space at `base`
            let c = fd_q(m, &q, k, &mut |qq| md::difference(m, base.as_slice(), md::integrate(m, qq.as_slice(), v.as_slice()).unwrap().as_slice()).unwrap());
            assert_col_close(&c, &jq.column(k).into_owned(), FD_TOL, "dIntegrate/dq");
            let c = fd_vec(&v, k, &mut |vv| md::difference(m, base.as_slice(), md::integrate(m, q.as_slice(), vv.as_slice()).unwrap().as_slice()).unwrap());
            assert_col_close(&c, &jv.column(k).into_owned(), FD_TOL, "dIntegrate/dv");
            let c = fd_q(m, &q, k, &mut |qq| md::difference(m, qq.as_slice(), q1.as_slice()).unwrap() - &d01);
            assert_col_close(&c, &j0.column(k).into_owned(), FD_TOL, "dDifference/dq0");
            let c = fd_q(m, &q1, k, &mut |qq| md::difference(m, q.as_slice(), qq.as_slice()).unwrap() - &d01);
            assert_col_close(&c, &j1.column(k).into_owned(), FD_TOL, "dDifference/dq1");
        }
    }
}

#[test]
fn lie_group_identities() {
    for p in [Preset::TalosArm6, Preset::TalosWb22, Preset::TalosFull] {
        let m = preset(p);
        let mut rng = StdRng::seed_from_u64(4);
        let n0 = md::neutral(m);
        assert!(md::is_normalized(m, n0.as_slice(), 1e-14));
        for _ in 0..50 {
            let q0 = md::random_configuration(m, &mut rng).unwrap();
            let q1 = md::random_configuration(m, &mut rng).unwrap();
            assert!(md::is_normalized(m, q0.as_slice(), 1e-12));
            for k in 0..m.nq {
                assert!(q0[k] >= m.lower_position_limit[k] - 1e-12 && q0[k] <= m.upper_position_limit[k] + 1e-12);
            }
            let d = md::difference(m, q0.as_slice(), q1.as_slice()).unwrap();
            let back = md::integrate(m, q0.as_slice(), d.as_slice()).unwrap();
            assert!(md::difference(m, back.as_slice(), q1.as_slice()).unwrap().amax() < 1e-10, "integrate(q0, q1 - q0) = q1");
            assert!(md::difference(m, q0.as_slice(), q0.as_slice()).unwrap().amax() < 1e-14, "q - q = 0");
            let v = randn(&mut rng, m.nv) * 0.5;
            let q2 = md::integrate(m, q0.as_slice(), v.as_slice()).unwrap();
            assert!((md::difference(m, q0.as_slice(), q2.as_slice()).unwrap() - &v).amax() < 1e-10, "(q + v) - q = v");
            // dDifference(q0, q1) w.r.t. q1 inverts dIntegrate w.r.t. v at v = q1 - q0
            let j1 = md::d_difference(m, q0.as_slice(), q1.as_slice(), Arg::Arg1).unwrap();
            let jv = md::d_integrate(m, q0.as_slice(), d.as_slice(), Arg::Arg1).unwrap();
            assert!((j1 * jv - DMatrix::identity(m.nv, m.nv)).amax() < 1e-8);
        }
    }
}

#[test]
fn frame_jacobian_and_com_jacobian_match_finite_differences() {
    let m = preset(Preset::TalosWb22);
    let mut d = Data::new(m);
    let mut rng = StdRng::seed_from_u64(5);
    let hand = m.frame_id("gripper_left_joint").unwrap();
    for _ in 0..5 {
        let (q, _, _) = state(m, &mut rng);
        let mut j = DMatrix::zeros(6, m.nv);
        md::compute_frame_jacobian(m, &mut d, q.as_slice(), hand, ReferenceFrame::Local, &mut j).unwrap();
        md::frames_forward_kinematics(m, &mut d, q.as_slice()).unwrap();
        let m0 = d.o_mf[hand];
        md::jacobian_center_of_mass(m, &mut d, q.as_slice()).unwrap();
        let jcom = d.jcom.clone();
        let mut d2 = Data::new(m);
        for k in 0..m.nv {
            let c = fd_q(m, &q, k, &mut |qq| {
                md::frames_forward_kinematics(m, &mut d2, qq.as_slice()).unwrap();
                DVector::from_column_slice(log6(&m0.inv_mul(&d2.o_mf[hand])).to_vector().as_slice())
            });
            assert_col_close(&c, &j.column(k).into_owned(), FD_TOL, "frame jacobian");
            let c = fd_q(m, &q, k, &mut |qq| {
                let c = md::center_of_mass(m, &mut d2, qq.as_slice()).unwrap();
                DVector::from_column_slice(c.as_slice())
            });
            assert_col_close(&c, &jcom.column(k).into_owned(), FD_TOL, "com jacobian");
        }
    }
}

#[test]
fn frame_acceleration_derivatives_match_finite_differences() {
    let m = preset(Preset::TalosLegs14);
    let mut d = Data::new(m);
    let mut rng = StdRng::seed_from_u64(6);
    let foot = m.frame_id("right_sole_link").unwrap();
    for rf in [ReferenceFrame::Local, ReferenceFrame::World, ReferenceFrame::LocalWorldAligned] {
        let (q, v, a) = state(m, &mut rng);
        md::compute_forward_kinematics_derivatives(m, &mut d, q.as_slice(), v.as_slice(), a.as_slice()).unwrap();
        let mut out = md::FrameAccelerationDerivatives::new(m);
        md::frame_acceleration_derivatives(m, &d, foot, rf, &mut out).unwrap();
        // Pinocchio's LOCAL_WORLD_ALIGNED derivatives differentiate the world-frame quantity and
        // then translate it to the frame origin at the nominal configuration (held fixed).
        md::frames_forward_kinematics(m, &mut d, q.as_slice()).unwrap();
        let p0 = d.o_mf[foot].translation;
        let mut d2 = Data::new(m);
        let mut acc = |qq: &DVector<f64>, vv: &DVector<f64>, aa: &DVector<f64>| {
            md::forward_kinematics_va(m, &mut d2, qq.as_slice(), vv.as_slice(), aa.as_slice()).unwrap();
            let (vel, acc) = if rf == ReferenceFrame::LocalWorldAligned {
                let tr = |x: md::Motion| md::Motion::new(x.linear - p0.cross(&x.angular), x.angular).to_vector();
                (tr(md::frame_velocity(m, &d2, foot, ReferenceFrame::World).unwrap()), tr(md::frame_acceleration(m, &d2, foot, ReferenceFrame::World).unwrap()))
            } else {
                (md::frame_velocity(m, &d2, foot, rf).unwrap().to_vector(), md::frame_acceleration(m, &d2, foot, rf).unwrap().to_vector())
            };
            (DVector::from_column_slice(vel.as_slice()), DVector::from_column_slice(acc.as_slice()))
        };
        for k in 0..m.nv {
            let c = fd_q(m, &q, k, &mut |qq| acc(qq, &v, &a).0);
            assert_col_close(&c, &out.v_dq.column(k).into_owned(), FD_TOL, &format!("v_dq {rf:?} col {k}"));
            let c = fd_q(m, &q, k, &mut |qq| acc(qq, &v, &a).1);
            assert_col_close(&c, &out.a_dq.column(k).into_owned(), FD_TOL, &format!("a_dq {rf:?} col {k}"));
            let c = fd_vec(&v, k, &mut |vv| acc(&q, vv, &a).1);
            assert_col_close(&c, &out.a_dv.column(k).into_owned(), FD_TOL, "a_dv");
            let c = fd_vec(&a, k, &mut |aa| acc(&q, &v, aa).1);
            assert_col_close(&c, &out.a_da.column(k).into_owned(), FD_TOL, "a_da");
        }
    }
}

#[test]
fn contact_derivatives_match_finite_differences() {
    let m = preset(Preset::TalosWb22);
    let mut d = Data::new(m);
    let mut rng = StdRng::seed_from_u64(7);
    let q0 = m.reference_configuration("half_sitting").unwrap().clone();
    md::frames_forward_kinematics(m, &mut d, q0.as_slice()).unwrap();
    let l = m.frame_id("left_sole_link").unwrap();
    let r = m.frame_id("right_sole_link").unwrap();
    let contacts =
        vec![Contact::six_d("left", l, d.o_mf[l], [5.0, 50.0]), Contact::three_d("right", r, d.o_mf[r].translation + Vec3::new(0.01, 0.0, 0.0), [5.0, 50.0])];
    let mut cd = ContactData::new(m, &contacts);
    for _ in 0..3 {
        let dq = randn(&mut rng, m.nv) * 0.05;
        let q = md::integrate(m, q0.as_slice(), dq.as_slice()).unwrap();
        let v = randn(&mut rng, m.nv);
        let tau = randn(&mut rng, m.nv) * 10.0;
        md::contact_dynamics(m, &mut d, &contacts, &mut cd, q.as_slice(), v.as_slice(), tau.as_slice(), 0.0).unwrap();
        md::contact_dynamics_derivatives(m, &mut d, &contacts, &mut cd, q.as_slice(), v.as_slice()).unwrap();
        let (a_dq, a_dv, a_dt) = (cd.ddq_dq.clone(), cd.ddq_dv.clone(), cd.ddq_dtau.clone());
        let (l_dq, l_dv, l_dt) = (cd.dlambda_dq.clone(), cd.dlambda_dv.clone(), cd.dlambda_dtau.clone());
        let mut d2 = Data::new(m);
        let mut cd2 = ContactData::new(m, &contacts);
        let mut solve = |qq: &DVector<f64>, vv: &DVector<f64>, tt: &DVector<f64>| {
            md::contact_dynamics(m, &mut d2, &contacts, &mut cd2, qq.as_slice(), vv.as_slice(), tt.as_slice(), 0.0).unwrap();
            let mut out = DVector::zeros(m.nv + cd2.nc);
            out.rows_mut(0, m.nv).copy_from(&cd2.ddq);
            out.rows_mut(m.nv, cd2.nc).copy_from(&cd2.lambda);
            out
        };
        let stack = |a: &DMatrix<f64>, b: &DMatrix<f64>, k: usize| {
            let mut c = DVector::zeros(a.nrows() + b.nrows());
            c.rows_mut(0, a.nrows()).copy_from(&a.column(k));
            c.rows_mut(a.nrows(), b.nrows()).copy_from(&b.column(k));
            c
        };
        for k in 0..m.nv {
            let c = fd_q(m, &q, k, &mut |qq| solve(qq, &v, &tau));
            assert_col_close(&c, &stack(&a_dq, &l_dq, k), 1e-5, "contact d/dq");
            let c = fd_vec(&v, k, &mut |vv| solve(&q, vv, &tau));
            assert_col_close(&c, &stack(&a_dv, &l_dv, k), 1e-5, "contact d/dv");
            let c = fd_vec(&tau, k, &mut |tt| solve(&q, &v, tt));
            assert_col_close(&c, &stack(&a_dt, &l_dt, k), 1e-5, "contact d/dtau");
        }
    }
}

#[test]
fn reduced_model_agrees_with_the_full_model() {
    let full = preset(Preset::TalosFull);
    let red = preset(Preset::TalosWb22);
    let mut df = Data::new(full);
    let mut dr = Data::new(red);
    let qhs = full.reference_configuration("half_sitting").unwrap().clone();
    let mut rng = StdRng::seed_from_u64(8);
    for _ in 0..20 {
        let (qr, vr, ar) = state(red, &mut rng);
        // Embed the reduced state in the full one: locked joints at half_sitting, at rest.
        let mut qf = qhs.clone();
        let mut vf = DVector::zeros(full.nv);
        let mut af = DVector::zeros(full.nv);
        let mut dof_map = Vec::new();
        for j in 1..red.njoints() {
            let jf = full.joint_id(&red.names[j]).unwrap();
            let (a, b) = (&red.joints[j], &full.joints[jf]);
            for k in 0..a.nq() {
                qf[b.idx_q + k] = qr[a.idx_q + k];
            }
            for k in 0..a.nv() {
                vf[b.idx_v + k] = vr[a.idx_v + k];
                af[b.idx_v + k] = ar[a.idx_v + k];
                dof_map.push((a.idx_v + k, b.idx_v + k));
            }
        }
        let tr = md::rnea(red, &mut dr, qr.as_slice(), vr.as_slice(), ar.as_slice()).unwrap().clone();
        let tf = md::rnea(full, &mut df, qf.as_slice(), vf.as_slice(), af.as_slice()).unwrap().clone();
        let mr = md::crba(red, &mut dr, qr.as_slice()).unwrap().clone();
        let mf = md::crba(full, &mut df, qf.as_slice()).unwrap().clone();
        for &(ir, i_f) in &dof_map {
            assert!((tr[ir] - tf[i_f]).abs() < 1e-9 * (1.0 + tf[i_f].abs()), "rnea on dof {ir}");
            for &(jr, j_f) in &dof_map {
                assert!((mr[(ir, jr)] - mf[(i_f, j_f)]).abs() < 1e-9 * (1.0 + mf[(i_f, j_f)].abs()), "crba ({ir},{jr})");
            }
        }
        let cr = md::center_of_mass(red, &mut dr, qr.as_slice()).unwrap();
        let cf = md::center_of_mass(full, &mut df, qf.as_slice()).unwrap();
        assert!((cr - cf).norm() < 1e-12);
        md::frames_forward_kinematics(red, &mut dr, qr.as_slice()).unwrap();
        md::frames_forward_kinematics(full, &mut df, qf.as_slice()).unwrap();
        for (k, f) in red.frames.iter().enumerate() {
            let kf = full.frame_id(&f.name).unwrap();
            let e = log6(&dr.o_mf[k].inv_mul(&df.o_mf[kf])).to_vector().amax();
            assert!(e < 1e-10, "frame {}", f.name);
        }
        assert!((red.total_mass() - full.total_mass()).abs() < 1e-9);
    }
}

#[test]
fn algorithms_reject_bad_input_with_typed_errors() {
    let m = preset(Preset::TalosArm6);
    let mut d = Data::new(m);
    let q = md::neutral(m);
    let z = DVector::zeros(m.nv);
    let short = vec![0.0; m.nq - 1];
    assert!(matches!(md::rnea(m, &mut d, &short, z.as_slice(), z.as_slice()), Err(DynamicsError::DimensionMismatch { .. })));
    let mut nan = q.clone();
    nan[2] = f64::NAN;
    assert!(matches!(md::aba(m, &mut d, nan.as_slice(), z.as_slice(), z.as_slice()), Err(DynamicsError::NonFinite { index: 2, .. })));
    let mut inf = z.clone();
    inf[0] = f64::INFINITY;
    assert!(matches!(md::rnea(m, &mut d, q.as_slice(), inf.as_slice(), z.as_slice()), Err(DynamicsError::NonFinite { .. })));
    assert!(matches!(m.frame_id("no_such_frame"), Err(DynamicsError::UnknownFrame(_))));
    assert!(matches!(m.joint_id("no_such_joint"), Err(DynamicsError::UnknownJoint(_))));
    assert!(matches!(md::frame_velocity(m, &d, 10_000, ReferenceFrame::Local), Err(DynamicsError::FrameIndex { .. })));
    let other = preset(Preset::TalosWb22);
    let mut dw = Data::new(other);
    assert!(matches!(md::rnea(m, &mut dw, q.as_slice(), z.as_slice(), z.as_slice()), Err(DynamicsError::InvalidArgument(_))));
    let mut j = DMatrix::zeros(5, m.nv);
    assert!(matches!(md::frame_jacobian(m, &d, 1, ReferenceFrame::Local, &mut j), Err(DynamicsError::DimensionMismatch { .. })));
    assert!(matches!("local_typo".parse::<ReferenceFrame>(), Err(DynamicsError::InvalidArgument(_))));
    assert!(matches!("talos-arm7".parse::<Preset>(), Err(DynamicsError::UnknownPreset(_))));
    assert!(matches!(m.reference_configuration("crouching"), Err(DynamicsError::UnknownConfiguration(_))));
    // A full model whose free flyer has unbounded translation cannot be sampled uniformly.
    let unbounded = md::urdf::model_from_urdf_str(&talos_urdf_text(), true).unwrap();
    assert!(matches!(md::random_configuration(&unbounded, &mut StdRng::seed_from_u64(0)), Err(DynamicsError::InvalidArgument(_))));
}

fn urdf_err(xml: &str) -> String {
    match md::urdf::model_from_urdf_str(xml, false) {
        Err(DynamicsError::Urdf(msg)) => msg,
        other => panic!("expected a URDF error, got {other:?}"),
    }
}

const LINK: &str = r#"<link name="L"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>"#;

fn two_links(joint: &str) -> String {
    format!(r#"<robot name="r">{}{}{}</robot>"#, LINK.replace("\"L\"", "\"a\""), LINK.replace("\"L\"", "\"b\""), joint)
}

#[test]
fn malformed_robot_descriptions_are_rejected() {
    assert!(urdf_err("<robot name='x'><link name='a'>").contains(""));
    urdf_err("not xml at all");
    urdf_err("<model/>");
    urdf_err(r#"<robot name="r"></robot>"#);
    urdf_err(&format!(r#"<robot name="r">{LINK}{LINK}</robot>"#));
    urdf_err(&two_links(r#"<joint name="j" type="revolute"><parent link="a"/><child link="c"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>"#));
    urdf_err(&two_links(r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>"#));
    urdf_err(&two_links(
        r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>"#,
    ));
    urdf_err(&two_links(r#"<joint name="j" type="planar"><parent link="a"/><child link="b"/></joint>"#));
    urdf_err(&two_links(
        r#"<joint name="j" type="revolute"><origin xyz="nan 0 0"/><parent link="a"/><child link="b"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>"#,
    ));
    // two roots
    urdf_err(&two_links(""));
    // cycle: a -> b -> a
    urdf_err(&two_links(
        r#"<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint><joint name="j2" type="fixed"><parent link="b"/><child link="a"/></joint>"#,
    ));
    // negative mass
    urdf_err(&format!(r#"<robot name="r">{}</robot>"#, LINK.replace("mass value=\"1\"", "mass value=\"-1\"")));
    // a valid one parses
    let ok = two_links(r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 1 1"/></joint>"#);
    let m = md::urdf::model_from_urdf_str(&ok, true).unwrap();
    assert_eq!((m.nq, m.nv), (9, 7));
    assert_eq!(m.effort_limit[6], f64::INFINITY);
    // files
    assert!(matches!(md::urdf::model_from_urdf_file(std::path::Path::new("/no/such/file.urdf"), false), Err(DynamicsError::Io { .. })));
    let files = md::RobotFiles { urdf: "/no/such.urdf".into(), srdf: "/no/such.srdf".into() };
    assert!(matches!(md::load_preset(Preset::TalosArm6, Some(&files)), Err(DynamicsError::MissingRobotData(_))));
}

/// Visual and material parts, extensions and unknown tags never stop a model from loading (a
/// `<texture/>` without a file as in iCub's URDF, a mesh without a file name, Gazebo and sensor
/// blocks, xacro leftovers); the model equals the one without them. Kinematic errors still fail.
#[test]
fn non_kinematic_elements_never_stop_a_model_from_loading() {
    let joint = r#"<joint name="j" type="revolute"><origin xyz="0 0 0.1" rpy="0 0.2 0"/><parent link="a"/><child link="b"/><axis xyz="0 1 0"/><limit effort="3" velocity="2" lower="-1" upper="1"/></joint>"#;
    let clean = md::urdf::model_from_urdf_str(&two_links(joint), false).unwrap();
    let noisy_link = r#"<link name="a"><visual><geometry><mesh/></geometry><material name="m"><texture/></material></visual><collision><geometry><sphere/></geometry></collision><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial><sensor_thing/></link>"#;
    let xml = format!(
        r#"<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro"><material name="blue"><color/><texture/></material>{noisy_link}{}<gazebo reference="a"><mu1>0.2</mu1></gazebo><transmission name="t"><type>x</type></transmission><sensor name="s" type="camera"/><xacro:macro name="m"/><unknown_tag a="1"/>{}</robot>"#,
        LINK.replace("\"L\"", "\"b\""),
        joint.replace("<limit", "<xacro:property name=\"p\"/><limit").replace("</joint>", "<sensor/></joint>")
    );
    let m = md::urdf::model_from_urdf_str(&xml, false).unwrap();
    assert_eq!((m.nq, m.nv, m.names.clone(), m.frames.len()), (clean.nq, clean.nv, clean.names.clone(), clean.frames.len()));
    assert_eq!(
        (m.inertias[1].mass, m.joint_placements[1].translation, m.lower_position_limit.clone()),
        (clean.inertias[1].mass, clean.joint_placements[1].translation, clean.lower_position_limit.clone())
    );
    // An inertial error inside the same noise still fails, naming the cause.
    assert!(urdf_err(&xml.replace("mass value=\"1\"", "mass value=\"-1\"")).contains("mass"));
    // So does a joint whose child is missing.
    urdf_err(&xml.replace("<child link=\"b\"/>", "<child link=\"c\"/>"));
}

#[test]
fn malformed_srdf_is_rejected() {
    let mut m = md::urdf::model_from_urdf_str(&talos_urdf_text(), false).unwrap();
    for bad in [
        "<robot",
        "<notrobot/>",
        r#"<robot><group_state name="s"><joint name="torso_1_joint"/></group_state></robot>"#,
        r#"<robot><group_state name="s"><joint name="torso_1_joint" value="abc"/></group_state></robot>"#,
        r#"<robot><group_state name="s"><joint name="torso_1_joint" value="1 2"/></group_state></robot>"#,
        r#"<robot><group_state name="s"><joint name="torso_1_joint" value="nan"/></group_state></robot>"#,
        r#"<robot><rotor_params><joint name="torso_1_joint" mass="x" gear_ratio="1"/></rotor_params></robot>"#,
    ] {
        assert!(
            matches!(
                md::srdf::load_reference_configurations(&mut m, bad).and_then(|_| md::srdf::load_rotor_parameters(&mut m, bad).map(|_| ())),
                Err(DynamicsError::Srdf(_))
            ),
            "{bad}"
        );
    }
    // unknown joints are skipped, as Pinocchio does
    md::srdf::load_reference_configurations(&mut m, r#"<robot><group_state name="s"><joint name="nope" value="1"/></group_state></robot>"#).unwrap();
    assert!(m.reference_configurations.contains_key("s"));
}

#[test]
fn locking_unknown_joints_fails() {
    let f = md::RobotFiles::find_talos().unwrap();
    let opts = md::presets::ModelOptions { srdf: Some(f.srdf.clone()), locked_joints: vec!["no_such_joint".into()], ..Default::default() };
    assert!(matches!(md::presets::load_model(&f.urdf, &opts), Err(DynamicsError::UnknownJoint(_))));
    let opts = md::presets::ModelOptions { locked_joints: vec!["torso_1_joint".into()], reference: Some("crouch".into()), ..Default::default() };
    assert!(matches!(md::presets::load_model(&f.urdf, &opts), Err(DynamicsError::UnknownConfiguration(_))));
}

mod property {
    use super::*;
    use proptest::prelude::*;

    fn mutate(text: &str, edits: &[(usize, u8, u8)]) -> String {
        let mut bytes = text.as_bytes().to_vec();
        for &(pos, kind, val) in edits {
            if bytes.is_empty() {
                break;
            }
            let p = pos % bytes.len();
            match kind % 6 {
                0 => bytes[p] = val,
                1 => {
                    bytes.remove(p);
                }
                2 => bytes.insert(p, val),
                3 => {
                    // replace a number-like run by a pathological value
                    let repl: &[u8] = match val % 5 {
                        0 => b"nan",
                        1 => b"-1e400",
                        2 => b"1e308",
                        3 => b"",
                        _ => b"0 0",
                    };
                    let end = (p + 1 + (val as usize % 8)).min(bytes.len());
                    bytes.splice(p..end, repl.iter().copied());
                }
                4 => {
                    let end = (p + (val as usize) * 4).min(bytes.len());
                    bytes.drain(p..end);
                }
                _ => {
                    let end = (p + 64).min(bytes.len());
                    let chunk: Vec<u8> = bytes[p..end].to_vec();
                    let q = (p * 7 + val as usize) % bytes.len();
                    bytes.splice(q..q, chunk);
                }
            }
        }
        String::from_utf8_lossy(&bytes).into_owned()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 160, .. ProptestConfig::default() })]
        /// Randomly mutated URDF files only ever give Ok or Err, and a model that loads can be
        /// run through the main algorithms without panicking.
        #[test]
        fn mutated_urdf_never_panics(edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6), ff in any::<bool>()) {
            static TEXT: OnceLock<String> = OnceLock::new();
            let text = TEXT.get_or_init(talos_urdf_text);
            let mutated = mutate(text, &edits);
            if let Ok(m) = md::urdf::model_from_urdf_str(&mutated, ff) {
                let mut d = Data::new(&m);
                let q = md::neutral(&m);
                let z = vec![0.0; m.nv];
                let _ = md::rnea(&m, &mut d, q.as_slice(), &z, &z);
                let _ = md::aba(&m, &mut d, q.as_slice(), &z, &z);
                let _ = md::compute_aba_derivatives(&m, &mut d, q.as_slice(), &z, &z);
                let _ = md::crba(&m, &mut d, q.as_slice());
                let _ = md::jacobian_center_of_mass(&m, &mut d, q.as_slice());
            }
        }

        /// Randomly mutated SRDF files (reference configurations, rotor parameters, disabled
        /// collision pairs) only ever give Ok or Err, and leave a model that still runs.
        #[test]
        fn mutated_srdf_never_panics(edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6)) {
            static BASE: OnceLock<(md::Model, String)> = OnceLock::new();
            let (model, text) = BASE.get_or_init(|| {
                let f = md::RobotFiles::find_talos().expect("example-robot-data");
                (md::urdf::model_from_urdf_str(&talos_urdf_text(), false).unwrap(), std::fs::read_to_string(f.srdf).expect("read srdf"))
            });
            let mutated = mutate(text, &edits);
            let mut m = model.clone();
            let _ = md::srdf::load_reference_configurations(&mut m, &mutated);
            let _ = md::srdf::load_rotor_parameters(&mut m, &mutated);
            let _ = md::srdf::disabled_collision_pairs(&mutated);
            for q in m.reference_configurations.values() {
                prop_assert_eq!(q.len(), m.nq);
            }
            prop_assert!(m.armature.iter().all(|a| a.is_finite()));
            let mut d = Data::new(&m);
            let q = md::neutral(&m);
            let z = vec![0.0; m.nv];
            prop_assert!(md::rnea(&m, &mut d, q.as_slice(), &z, &z).is_ok());
        }
    }
}
