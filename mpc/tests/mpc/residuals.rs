//! Finite-difference checks of the collision and locomotion residuals (capsule pair (7.1), feet
//! collision points (6.3), foot height (6.1), high-fly (6.2) and its sigmoid form (6.8)-(6.12),
//! local CoP (5.5)), evaluated through differential action models as the solver does.

use memmo_dynamics as md;
use memmo_dynamics::spatial::Vec3;
use memmo_dynamics::{Contact, Model, Preset};
use memmo_mpc::residual::{
    closest_segment_params, BodyPoint, Capsule, CapsuleAnchor, ResidualCapsulePair, ResidualContactCoPRatio, ResidualFootHeight, ResidualHighFly,
    ResidualModel, ResidualPointDistances,
};
use memmo_mpc::{Activation, Actuation, ContactModelMultiple, CostModelResidual, CostModelSum, DifferentialActionModel, StateMultibody};
use nalgebra::{DMatrix, DVector};
use std::sync::{Arc, OnceLock};

pub fn preset(p: Preset) -> Arc<Model> {
    static ARM: OnceLock<Arc<Model>> = OnceLock::new();
    static WB: OnceLock<Arc<Model>> = OnceLock::new();
    static LEGS: OnceLock<Arc<Model>> = OnceLock::new();
    let cell = match p {
        Preset::TalosArm6 => &ARM,
        Preset::TalosWb22 => &WB,
        _ => &LEGS,
    };
    cell.get_or_init(|| Arc::new(md::load_preset(p, None).expect("Talos files from example-robot-data (run scripts/setup)"))).clone()
}

/// A small deterministic generator (tests only).
pub struct Lcg(u64);
impl Lcg {
    pub fn new(seed: u64) -> Self {
        Lcg(seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407))
    }
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }
    pub fn vec(&mut self, n: usize, scale: f64) -> DVector<f64> {
        DVector::from_fn(n, |_, _| scale * self.uniform())
    }
}

/// `(q0 (+) dq, v)` around half-sitting.
fn state_near(model: &Model, rng: &mut Lcg, qscale: f64, vscale: f64) -> DVector<f64> {
    let q0 = model.reference_configuration("half_sitting").unwrap().clone();
    let dq = rng.vec(model.nv, qscale);
    let q = md::integrate(model, q0.as_slice(), dq.as_slice()).unwrap();
    let v = rng.vec(model.nv, vscale);
    let mut x = DVector::zeros(model.nq + model.nv);
    x.rows_mut(0, model.nq).copy_from(&q);
    x.rows_mut(model.nq, model.nv).copy_from(&v);
    x
}

fn feet_contacts(model: &Model, q: &[f64], which: [bool; 2]) -> Arc<ContactModelMultiple> {
    let mut d = md::Data::new(model);
    md::frames_forward_kinematics(model, &mut d, q).unwrap();
    let mut cm = ContactModelMultiple::new();
    for (i, name) in ["left_sole_link", "right_sole_link"].iter().enumerate() {
        let f = model.frame_id(name).unwrap();
        cm.add_contact(model, name, Contact::six_d(name, f, d.o_mf[f], [0.0, 50.0]), which[i]).unwrap();
    }
    Arc::new(cm)
}

struct Eval {
    dam: DifferentialActionModel,
}

impl Eval {
    fn new(model: &Arc<Model>, actuation: Actuation, contacts: Option<Arc<ContactModelMultiple>>, residual: Arc<dyn ResidualModel>, act: Activation) -> Self {
        let state = StateMultibody::new(model.clone());
        let mut costs = CostModelSum::new();
        costs.add_cost("r", CostModelResidual::new(residual, act).unwrap(), 1.0).unwrap();
        let costs = Arc::new(costs);
        let dam = match contacts {
            Some(c) => DifferentialActionModel::contact(state, actuation, c, costs, 0.0).unwrap(),
            None => DifferentialActionModel::free(state, actuation, costs).unwrap(),
        };
        Self { dam }
    }
    /// (r, Rx, Ru, cost, Lx, Lu) at (x, u).
    #[allow(clippy::type_complexity)]
    fn at(&self, x: &[f64], u: &[f64], diff: bool) -> (DVector<f64>, DMatrix<f64>, DMatrix<f64>, f64, DVector<f64>, DVector<f64>, md::Data) {
        let mut d = self.dam.create_data();
        self.dam.calc(&mut d, x, Some(u)).unwrap();
        if diff {
            self.dam.calc_diff(&mut d, x, Some(u)).unwrap();
        }
        let t = &d.costs.terms[0].residual;
        (t.r.clone(), t.rx.clone(), t.ru.clone(), d.cost, d.lx.clone(), d.lu.clone(), d.pin.clone())
    }
    fn state(&self) -> &StateMultibody {
        &self.dam.state
    }
}

fn plus(s: &StateMultibody, x: &[f64], i: usize, h: f64) -> Vec<f64> {
    let mut dx = vec![0.0; s.ndx];
    dx[i] = h;
    let mut out = vec![0.0; s.nx];
    s.integrate(x, &dx, &mut out);
    out
}

/// Central finite differences of `f(x, u)` over the state tangent and the control.
fn fd<F: Fn(&[f64], &[f64]) -> DVector<f64>>(s: &StateMultibody, x: &[f64], u: &[f64], f: F, h: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = f(x, u).len();
    let mut jx = DMatrix::zeros(n, s.ndx);
    for i in 0..s.ndx {
        let fp = f(&plus(s, x, i, h), u);
        let fm = f(&plus(s, x, i, -h), u);
        jx.set_column(i, &((fp - fm) / (2.0 * h)));
    }
    let mut ju = DMatrix::zeros(n, u.len());
    for i in 0..u.len() {
        let (mut up, mut um) = (u.to_vec(), u.to_vec());
        up[i] += h;
        um[i] -= h;
        ju.set_column(i, &((f(x, &up) - f(x, &um)) / (2.0 * h)));
    }
    (jx, ju)
}

fn assert_close(what: &str, a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64) {
    assert_eq!(a.shape(), b.shape(), "{what}: shapes");
    let scale = 1.0 + b.amax();
    let err = (a - b).amax();
    assert!(err <= tol * scale, "{what}: max error {err:.3e} (scale {scale:.3e})\nanalytic {a:.6}\nfd {b:.6}");
}

/// Checks Rx and Ru of a residual against finite differences of r, and the cost gradient
/// against finite differences of the cost.
fn check_exact(ev: &Eval, x: &[f64], u: &[f64], tol: f64, what: &str) {
    let (r, rx, ru, _, lx, lu, _) = ev.at(x, u, true);
    assert!(r.iter().all(|v| v.is_finite()), "{what}: residual not finite");
    let (jx, ju) = fd(ev.state(), x, u, |x, u| ev.at(x, u, false).0, 1e-6);
    assert_close(&format!("{what} Rx"), &rx, &jx, tol);
    assert_close(&format!("{what} Ru"), &ru, &ju, tol);
    let (gx, gu) = fd(ev.state(), x, u, |x, u| DVector::from_element(1, ev.at(x, u, false).3), 1e-6);
    assert_close(&format!("{what} Lx"), &DMatrix::from_row_slice(1, lx.len(), lx.as_slice()), &gx, tol);
    assert_close(&format!("{what} Lu"), &DMatrix::from_row_slice(1, lu.len(), lu.as_slice()), &gu, tol);
}

fn zeros_u(ev: &Eval) -> Vec<f64> {
    vec![0.0; ev.dam.nu()]
}

// ------------------------------------------------------------------------------- capsules

#[test]
fn segment_closest_points_match_brute_force() {
    let mut rng = Lcg::new(7);
    for case in 0..400 {
        let p0 = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
        let mut p1 = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
        let q0 = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
        let mut q1 = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
        match case % 5 {
            1 => p1 = p0,                   // degenerate first segment
            2 => q1 = q0,                   // degenerate second segment
            3 => q1 = q0 + (p1 - p0) * 0.7, // parallel
            _ => {}
        }
        let (s, t) = closest_segment_params(&p0, &p1, &q0, &q1);
        assert!((0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t));
        let d = ((p0 + (p1 - p0) * s) - (q0 + (q1 - q0) * t)).norm();
        let mut best = f64::INFINITY;
        let n = 200;
        for i in 0..=n {
            let a = p0 + (p1 - p0) * (i as f64 / n as f64);
            // closest point of segment 2 to a (exact projection)
            let w = q1 - q0;
            let tt = if w.norm_squared() > 0.0 { ((a - q0).dot(&w) / w.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
            best = best.min((a - (q0 + w * tt)).norm());
        }
        assert!(d <= best + 1e-9, "case {case}: {d} > brute force {best}");
        assert!(d >= best - 1e-3, "case {case}: {d} far below the sampled {best}");
    }
}

fn forearm_and_pole(model: &Model) -> (Capsule, Capsule) {
    let elbow = model.frame_id("arm_left_4_joint").unwrap();
    let hand = model.frame_id("gripper_left_joint").unwrap();
    (Capsule::between_frames(model, elbow, hand, 0.05).unwrap(), Capsule::vertical_pole(0.6, 0.3, -1.0, 1.0, 0.02).unwrap())
}

#[test]
fn capsule_pair_jacobian_is_the_fixed_point_jacobian_and_exact_for_the_distance() {
    let model = preset(Preset::TalosArm6);
    let (arm, pole) = forearm_and_pole(&model);
    let res = Arc::new(ResidualCapsulePair::new(&model, arm, pole).unwrap());
    let alpha = res.barrier_threshold(0.15);
    assert!((alpha - 0.22).abs() < 1e-15);
    let ev = Eval::new(&model, Actuation::Full, None, res.clone(), Activation::NormBarrier { alpha: 10.0 });
    let s = ev.state().clone();
    let mut rng = Lcg::new(11);
    let CapsuleAnchor::Body(joint) = arm.anchor else { panic!("body capsule") };
    for trial in 0..20 {
        let x = state_near(&model, &mut rng, 0.6, 0.5);
        let u = rng.vec(model.nv, 5.0);
        let (r, rx, _, _, lx, _, pin) = ev.at(x.as_slice(), u.as_slice(), true);
        // 1. The Jacobian of |r| is exact.
        let n = &r / r.norm();
        let g = rx.transpose() * &n;
        let (gfd, _) = fd(&s, x.as_slice(), u.as_slice(), |x, u| DVector::from_element(1, ev.at(x, u, false).0.norm()), 1e-6);
        assert_close(&format!("trial {trial}: d|r|/dx"), &DMatrix::from_row_slice(1, g.len(), g.as_slice()), &gfd, 1e-6);
        // 2. Rx is the Jacobian of p1 held fixed on the forearm (minus a fixed p2).
        let p2 = {
            let (p1, p2) = memmo_mpc::residual::capsule_closest_points(&arm, &res.capsule2(), &pin);
            assert!(((p1 - p2) - Vec3::new(r[0], r[1], r[2])).norm() < 1e-14);
            p2
        };
        let p1_local = pin.o_mi[joint].act_inv_point(&(Vec3::new(r[0], r[1], r[2]) + p2));
        let (jfd, _) = fd(
            &s,
            x.as_slice(),
            u.as_slice(),
            |x, _| {
                let mut d = md::Data::new(&model);
                md::forward_kinematics(&model, &mut d, &x[..model.nq]).unwrap();
                let p = d.o_mi[joint].act_point(&p1_local) - p2;
                DVector::from_column_slice(p.as_slice())
            },
            1e-6,
        );
        assert_close(&format!("trial {trial}: Rx (fixed points)"), &rx, &jfd, 1e-6);
        // 3. The cost gradient (barrier active everywhere with alpha = 10) is exact.
        let (cfd, _) = fd(&s, x.as_slice(), u.as_slice(), |x, u| DVector::from_element(1, ev.at(x, u, false).3), 1e-6);
        assert_close(&format!("trial {trial}: Lx"), &DMatrix::from_row_slice(1, lx.len(), lx.as_slice()), &cfd, 1e-6);
    }
}

#[test]
fn capsule_pair_between_two_bodies_has_exact_distance_gradient() {
    // Left forearm against a capsule on the right forearm, and against one on the torso (wb22).
    let model = preset(Preset::TalosWb22);
    let (arm, _) = forearm_and_pole(&model);
    let r_elbow = model.frame_id("arm_right_4_joint").unwrap();
    let r_hand = model.frame_id("gripper_right_joint").unwrap();
    let other = Capsule::between_frames(&model, r_elbow, r_hand, 0.05).unwrap();
    let torso = model.frame_id("torso_2_link").unwrap();
    let chest = Capsule::on_frame(&model, torso, [0.0, 0.0, 0.0], [0.0, 0.0, 0.3], 0.15).unwrap();
    let mut rng = Lcg::new(5);
    for c2 in [other, chest] {
        let res = Arc::new(ResidualCapsulePair::new(&model, arm, c2).unwrap());
        let ev = Eval::new(&model, Actuation::FloatingBase, None, res.clone(), Activation::NormBarrier { alpha: 10.0 });
        let s = ev.state().clone();
        for trial in 0..6 {
            let x = state_near(&model, &mut rng, 0.5, 0.3);
            let u = zeros_u(&ev);
            let (r, rx, _, _, _, _, pin) = ev.at(x.as_slice(), &u, true);
            let g = rx.transpose() * (&r / r.norm());
            let (gfd, _) = fd(&s, x.as_slice(), &u, |x, u| DVector::from_element(1, ev.at(x, u, false).0.norm()), 1e-6);
            assert_close(&format!("body pair trial {trial}: d|r|/dx"), &DMatrix::from_row_slice(1, g.len(), g.as_slice()), &gfd, 1e-6);
            assert!((res.distance(&pin) - (r.norm() - 0.05 - c2.radius)).abs() < 1e-12);
        }
    }
}

#[test]
fn capsule_pair_reference_moves_the_obstacle_and_bad_inputs_are_errors() {
    let model = preset(Preset::TalosArm6);
    let (arm, pole) = forearm_and_pole(&model);
    let res = ResidualCapsulePair::new(&model, arm, pole).unwrap();
    assert_eq!(res.reference().unwrap(), vec![0.6, 0.3, -1.0, 0.6, 0.3, 1.0]);
    res.set_reference(&[0.5, 0.2, -1.0, 0.5, 0.2, 1.0]).unwrap();
    assert_eq!(res.capsule2().a, Vec3::new(0.5, 0.2, -1.0));
    assert!(res.set_reference(&[0.0; 5]).is_err());
    assert!(res.set_reference(&[f64::NAN; 6]).is_err());
    assert!(Capsule::vertical_pole(0.6, 0.3, 1.0, -1.0, 0.02).is_err());
    assert!(Capsule::fixed([0.0; 3], [1.0, 0.0, 0.0], -0.1).is_err());
    assert!(Capsule::fixed([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1).is_err());
    assert!(ResidualCapsulePair::new(&model, pole, pole).is_err());
    assert!(Capsule::on_frame(&model, 100_000, [0.0; 3], [0.0; 3], 0.1).is_err());
    // Frames on different joints do not make a rigid capsule.
    let wb = preset(Preset::TalosWb22);
    let e = Capsule::between_frames(&wb, wb.frame_id("arm_left_4_joint").unwrap(), wb.frame_id("arm_right_4_joint").unwrap(), 0.05);
    assert!(e.is_err());
}

// ------------------------------------------------------------------------------- feet collision

#[test]
fn feet_collision_distances_are_exact() {
    let model = preset(Preset::TalosLegs14);
    let lf = model.frame_id("left_sole_link").unwrap();
    let rf = model.frame_id("right_sole_link").unwrap();
    let res = Arc::new(ResidualPointDistances::feet(&model, lf, rf, 0.1).unwrap());
    assert_eq!(res.nr(), 9);
    let lb = DVector::from_element(9, 0.2);
    let ub = DVector::from_element(9, f64::INFINITY);
    let ev = Eval::new(&model, Actuation::FloatingBase, None, res.clone(), Activation::QuadraticBarrier { lb, ub });
    let mut rng = Lcg::new(3);
    // Half-sitting: the soles are 17 cm apart, below d_m = 20 cm (the barrier is active).
    let x0 = state_near(&model, &mut rng, 0.0, 0.0);
    let (r0, ..) = ev.at(x0.as_slice(), &zeros_u(&ev), false);
    assert!((r0[4] - 0.17).abs() < 2e-3, "centre-centre distance {}", r0[4]);
    assert!(r0[4] < 0.2);
    for trial in 0..8 {
        let x = state_near(&model, &mut rng, 0.3, 0.5);
        check_exact(&ev, x.as_slice(), &zeros_u(&ev), 1e-6, &format!("feet collision trial {trial}"));
    }
    assert!(ResidualPointDistances::new(vec![], vec![BodyPoint::on_frame(&model, lf, [0.0; 3]).unwrap()]).is_err());
    assert!(ResidualPointDistances::feet(&model, lf, rf, -1.0).is_err());
}

// ------------------------------------------------------------------------------- foot height, high fly

#[test]
fn foot_height_is_exact() {
    let model = preset(Preset::TalosLegs14);
    let rf = model.frame_id("right_sole_link").unwrap();
    let res = Arc::new(ResidualFootHeight::new(&model, rf, 0.02).unwrap());
    let ev = Eval::new(&model, Actuation::FloatingBase, None, res.clone(), Activation::QuadFlatLog { alpha: 0.04 });
    let mut rng = Lcg::new(17);
    let x0 = state_near(&model, &mut rng, 0.0, 0.0);
    let (r0, ..) = ev.at(x0.as_slice(), &zeros_u(&ev), false);
    assert!((r0[0] + 0.02).abs() < 1e-5, "sole height at half-sitting {}", r0[0] + 0.02);
    for trial in 0..8 {
        let x = state_near(&model, &mut rng, 0.3, 0.5);
        check_exact(&ev, x.as_slice(), &zeros_u(&ev), 1e-6, &format!("foot height trial {trial}"));
    }
    res.set_reference(&[0.1]).unwrap();
    assert_eq!(res.reference().unwrap(), vec![0.1]);
    assert!(res.set_reference(&[0.1, 0.2]).is_err());
}

/// A swing state: the right foot lifted by `lift` (m) and moving.
fn lifted_state(model: &Model, rng: &mut Lcg, lift: f64) -> DVector<f64> {
    let mut x = state_near(model, rng, 0.2, 0.8);
    // Lift the base: the feet go up with it.
    x[2] += lift;
    x
}

#[test]
fn high_fly_flat_is_exact() {
    let model = preset(Preset::TalosLegs14);
    let rf = model.frame_id("right_sole_link").unwrap();
    let res = Arc::new(ResidualHighFly::flat(&model, rf, 300.0, 0.0).unwrap());
    assert_eq!(res.kind(), "high_fly");
    let ev = Eval::new(&model, Actuation::FloatingBase, None, res.clone(), Activation::Quad);
    let mut rng = Lcg::new(23);
    for (trial, lift) in [0.0, 0.005, 0.01, 0.03, -0.005].iter().enumerate() {
        let x = lifted_state(&model, &mut rng, *lift);
        let (r, ..) = ev.at(x.as_slice(), &zeros_u(&ev), false);
        assert!(r.norm() > 0.0);
        check_exact(&ev, x.as_slice(), &zeros_u(&ev), 1e-6, &format!("high fly trial {trial}"));
    }
    // Value: v_xy exp(-gamma z).
    let x = lifted_state(&model, &mut rng, 0.01);
    let (r, ..) = ev.at(x.as_slice(), &zeros_u(&ev), false);
    let mut d = md::Data::new(&model);
    md::forward_kinematics_v(&model, &mut d, &x.as_slice()[..model.nq], &x.as_slice()[model.nq..]).unwrap();
    let p = md::update_frame_placement(&model, &mut d, rf).unwrap().translation;
    let v = md::frame_velocity(&model, &d, rf, md::ReferenceFrame::LocalWorldAligned).unwrap().linear;
    let e = (-300.0 * p.z).exp();
    assert!((r[0] - e * v.x).abs() < 1e-12 && (r[1] - e * v.y).abs() < 1e-12);
    assert!(ResidualHighFly::flat(&model, rf, -1.0, 0.0).is_err());
}

#[test]
fn high_fly_sigmoid_is_exact_and_reduces_to_flat_for_zero_height() {
    let model = preset(Preset::TalosLegs14);
    let rf = model.frame_id("right_sole_link").unwrap();
    let mut rng = Lcg::new(29);
    // A 10 cm step whose half-height is near the foot (x ~ 0): the sigmoid slope matters.
    let res = Arc::new(ResidualHighFly::sigmoid(&model, rf, 300.0, 0.13, 0.0, 0.01, [1.0, 0.0], 0.0).unwrap());
    assert_eq!(res.kind(), "high_fly_sigmoid");
    let ev = Eval::new(&model, Actuation::FloatingBase, None, res.clone(), Activation::Quad);
    for (trial, lift) in [0.0, 0.01, 0.07, 0.12, 0.2].iter().enumerate() {
        let x = lifted_state(&model, &mut rng, *lift);
        check_exact(&ev, x.as_slice(), &zeros_u(&ev), 1e-5, &format!("sigmoid trial {trial}"));
    }
    // Along a diagonal direction (normalised internally).
    let diag = Arc::new(ResidualHighFly::sigmoid(&model, rf, 100.0, 0.1, 0.02, 0.02, [1.0, 1.0], 0.0).unwrap());
    let ev2 = Eval::new(&model, Actuation::FloatingBase, None, diag, Activation::Quad);
    for trial in 0..3 {
        let x = lifted_state(&model, &mut rng, 0.05);
        check_exact(&ev2, x.as_slice(), &zeros_u(&ev2), 1e-5, &format!("diagonal sigmoid trial {trial}"));
    }
    // One-sided: exact derivatives above the sigmoid; below it, `r = v_xy` (no exponential
    // factor) and its Jacobian is the frame's.
    let one = Arc::new(ResidualHighFly::sigmoid(&model, rf, 300.0, 0.13, 0.0, 0.01, [1.0, 0.0], 0.0).unwrap().one_sided());
    let e1 = Eval::new(&model, Actuation::FloatingBase, None, one, Activation::Quad);
    let mut below = 0;
    for (trial, lift) in [0.0, 0.01, 0.12, 0.2, 0.3].iter().enumerate() {
        let x = lifted_state(&model, &mut rng, *lift);
        check_exact(&e1, x.as_slice(), &zeros_u(&e1), 1e-5, &format!("one-sided sigmoid trial {trial}"));
        let mut d = md::Data::new(&model);
        md::forward_kinematics_v(&model, &mut d, &x.as_slice()[..model.nq], &x.as_slice()[model.nq..]).unwrap();
        let p = md::update_frame_placement(&model, &mut d, rf).unwrap().translation;
        let (sz, _) = memmo_mpc::residual::sigmoid_height(p.x, 0.13, 0.0, 0.01);
        if p.z < sz {
            below += 1;
            let v = md::frame_velocity(&model, &d, rf, md::ReferenceFrame::LocalWorldAligned).unwrap().linear;
            let (r, ..) = e1.at(x.as_slice(), &zeros_u(&e1), false);
            assert!((r[0] - v.x).abs() < 1e-12 && (r[1] - v.y).abs() < 1e-12, "below the sigmoid: r {r:?}, v {v:?}");
        }
    }
    assert!(below > 0, "no trial below the sigmoid");
    // h = 0 with the foot above the ground: the flat form.
    let zero = Arc::new(ResidualHighFly::sigmoid(&model, rf, 300.0, 0.0, 0.3, 0.01, [1.0, 0.0], 0.0).unwrap());
    let flat = Arc::new(ResidualHighFly::flat(&model, rf, 300.0, 0.0).unwrap());
    let ez = Eval::new(&model, Actuation::FloatingBase, None, zero, Activation::Quad);
    let ef = Eval::new(&model, Actuation::FloatingBase, None, flat, Activation::Quad);
    let x = lifted_state(&model, &mut rng, 0.01);
    let (a, ax, ..) = ez.at(x.as_slice(), &zeros_u(&ez), true);
    let (b, bx, ..) = ef.at(x.as_slice(), &zeros_u(&ef), true);
    assert!((a - b).amax() < 1e-14 && (ax - bx).amax() < 1e-10);
    // Reference updates (thesis: h = r_z + 0.03, x_h = r_x - 0.16, w = 0.01).
    res.set_reference(&[0.09, 0.14, 0.01]).unwrap();
    assert_eq!(res.reference().unwrap(), vec![0.09, 0.14, 0.01]);
    assert!(res.set_reference(&[0.09, 0.14, 0.0]).is_err());
    assert!(ResidualHighFly::sigmoid(&model, rf, 300.0, 0.1, 0.0, -0.01, [1.0, 0.0], 0.0).is_err());
    assert!(ResidualHighFly::sigmoid(&model, rf, 300.0, 0.1, 0.0, 0.01, [0.0, 0.0], 0.0).is_err());
}

// ------------------------------------------------------------------------------- CoP (5.5)

#[test]
fn cop_ratio_is_exact_under_contact_dynamics() {
    let model = preset(Preset::TalosLegs14);
    let lf = model.frame_id("left_sole_link").unwrap();
    let rf = model.frame_id("right_sole_link").unwrap();
    let mut rng = Lcg::new(31);
    let x0 = state_near(&model, &mut rng, 0.0, 0.0);
    let contacts = feet_contacts(&model, &x0.as_slice()[..model.nq], [true, true]);
    let res = Arc::new(ResidualContactCoPRatio::new(&model, lf, 0.05, 1.0).unwrap());
    let ev = Eval::new(&model, Actuation::FloatingBase, Some(contacts), res.clone(), Activation::Quad);
    // Quasi-static torque of the double support.
    let iam = memmo_mpc::IntegratedActionModelEuler::new(Arc::new(ev_dam_clone(&ev)), 0.01).unwrap();
    let mut ad = iam.create_data();
    let uq = iam.quasi_static(&mut ad, x0.as_slice(), 50, 1e-10).unwrap();
    for trial in 0..6 {
        let x = state_near(&model, &mut rng, 0.02, 0.1);
        let u = &uq + rng.vec(uq.len(), 2.0);
        let (r, ..) = ev.at(x.as_slice(), u.as_slice(), false);
        assert!(r.norm() > 0.0);
        check_exact(&ev, x.as_slice(), u.as_slice(), 1e-5, &format!("cop trial {trial}"));
    }
    // Inactive contact: zero residual and Jacobians.
    let only_right = feet_contacts(&model, &x0.as_slice()[..model.nq], [false, true]);
    let ev2 = Eval::new(&model, Actuation::FloatingBase, Some(only_right), res, Activation::Quad);
    let (r, rx, ru, ..) = ev2.at(x0.as_slice(), uq.as_slice(), true);
    assert!(r.amax() == 0.0 && rx.amax() == 0.0 && ru.amax() == 0.0);
    assert!(ResidualContactCoPRatio::new(&model, rf, 0.0, 1.0).is_err());
    assert!(ResidualContactCoPRatio::new(&model, rf, 0.05, 0.0).is_err());
}

fn ev_dam_clone(ev: &Eval) -> DifferentialActionModel {
    let d = &ev.dam;
    match &d.dynamics {
        memmo_mpc::Dynamics::Contact { contacts, damping } => {
            DifferentialActionModel::contact(d.state.clone(), d.actuation, contacts.clone(), d.costs.clone(), *damping).unwrap()
        }
        memmo_mpc::Dynamics::Free => DifferentialActionModel::free(d.state.clone(), d.actuation, d.costs.clone()).unwrap(),
    }
}

#[test]
fn high_fly_is_exact_under_contact_dynamics_and_at_the_terminal_knot() {
    // The kinematic derivatives the residuals read come from different routines in the free,
    // contact and terminal models: check the single-support contact model and the terminal one.
    let model = preset(Preset::TalosLegs14);
    let rf = model.frame_id("right_sole_link").unwrap();
    let mut rng = Lcg::new(37);
    let x0 = state_near(&model, &mut rng, 0.0, 0.0);
    let left_only = feet_contacts(&model, &x0.as_slice()[..model.nq], [true, false]);
    let res: Arc<dyn ResidualModel> = Arc::new(ResidualHighFly::sigmoid(&model, rf, 300.0, 0.1, 0.05, 0.01, [1.0, 0.0], 0.0).unwrap());
    let ev = Eval::new(&model, Actuation::FloatingBase, Some(left_only), res.clone(), Activation::Quad);
    for trial in 0..4 {
        let x = lifted_state(&model, &mut rng, 0.02);
        let u = rng.vec(ev.dam.nu(), 10.0);
        check_exact(&ev, x.as_slice(), u.as_slice(), 1e-5, &format!("contact high fly trial {trial}"));
    }
    // Terminal knot (kinematics only).
    let x = lifted_state(&model, &mut rng, 0.02);
    let mut d = ev.dam.create_data();
    ev.dam.calc(&mut d, x.as_slice(), None).unwrap();
    ev.dam.calc_diff(&mut d, x.as_slice(), None).unwrap();
    let rx = d.costs.terms[0].residual.rx.clone();
    let (jx, _) = fd(
        ev.state(),
        x.as_slice(),
        &[],
        |x, _| {
            let mut d = ev.dam.create_data();
            ev.dam.calc(&mut d, x, None).unwrap();
            d.costs.terms[0].residual.r.clone()
        },
        1e-6,
    );
    assert_close("terminal high fly Rx", &rx, &jx, 1e-5);
}

/// A residual whose derivatives panic (a stand-in for a bug in user code).
#[derive(Debug)]
struct PanickingResidual;

impl ResidualModel for PanickingResidual {
    fn nr(&self) -> usize {
        1
    }
    fn kind(&self) -> &'static str {
        "panicking"
    }
    fn dependencies(&self) -> memmo_mpc::residual::Dependencies {
        memmo_mpc::residual::Dependencies { q: true, v: false, u: false }
    }
    fn calc(&self, d: &mut memmo_mpc::residual::ResidualData, k: &memmo_mpc::residual::Knot<'_>) {
        d.r[0] = k.x[0];
    }
    fn calc_diff(&self, _d: &mut memmo_mpc::residual::ResidualData, _k: &memmo_mpc::residual::Knot<'_>) {
        panic!("a residual's derivatives panicked");
    }
}

/// A panic in one knot's derivatives reaches the caller of `solve` for any thread count (with
/// threads, calcDiff overlaps the backward pass, which waits for every knot: it must not wait
/// for the panicked one forever).
#[test]
fn a_panicking_knot_panics_the_solve_and_never_hangs_it() {
    for nt in [1, 2, 3] {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let model = preset(Preset::TalosArm6);
            let state = StateMultibody::new(model.clone());
            let knot = |bomb: bool| {
                let mut costs = CostModelSum::new();
                let ureg = memmo_mpc::residual::ResidualControl::new(&vec![0.0; model.nv]).unwrap();
                costs.add_cost("ureg", CostModelResidual::quad(Arc::new(ureg)), 1e-3).unwrap();
                if bomb {
                    costs.add_cost("bomb", CostModelResidual::quad(Arc::new(PanickingResidual)), 1.0).unwrap();
                }
                let dam = DifferentialActionModel::free(state.clone(), Actuation::Full, Arc::new(costs)).unwrap();
                Arc::new(memmo_mpc::IntegratedActionModelEuler::new(Arc::new(dam), 0.01).unwrap())
            };
            let running: Vec<_> = (0..12).map(|t| knot(t == 5)).collect();
            let x0 = vec![0.0; model.nq + model.nv];
            let mut p = memmo_mpc::ShootingProblem::new(&x0, running, knot(false)).unwrap();
            p.set_nthreads(nt).unwrap();
            let mut s = memmo_mpc::SolverFDDP::new(p);
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| s.solve(None, None, 3, false, None)));
            let msg = r.err().and_then(|e| e.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| e.downcast_ref::<String>().cloned()));
            tx.send(msg).ok();
        });
        let msg = rx.recv_timeout(std::time::Duration::from_secs(60)).unwrap_or_else(|_| panic!("{nt} threads: the solve hangs"));
        assert_eq!(msg.as_deref(), Some("a residual's derivatives panicked"), "{nt} threads");
    }
}
