//! The MuJoCo plant against memmo's dynamics on the same preset: at random configurations the
//! total mass, centre of mass, joint-space inertia matrix and generalised gravity agree (relative
//! 1e-6 as the issue asks; they agree to rounding), so that a closed-loop result is the
//! controller's and not a model mismatch. Also the state round trip and the contact classes.

use memmo_control::{MujocoPlant, PlantConfig, Pole};
use memmo_dynamics as md;
use memmo_dynamics::{Data, Preset};
use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / (1.0 + b.abs())
}

fn random_state(model: &md::Model, rng: &mut ChaCha8Rng) -> DVector<f64> {
    use rand::Rng;
    let mut q = md::random_configuration(model, rng).expect("finite limits");
    if model.has_free_flyer() {
        // a random base orientation and position (the preset bounds are +-1)
        md::normalize(model, q.as_mut_slice()).unwrap();
    }
    let mut x = DVector::zeros(model.nq + model.nv);
    x.rows_mut(0, model.nq).copy_from(&q);
    for i in 0..model.nv {
        x[model.nq + i] = rng.random_range(-1.0..1.0);
    }
    x
}

fn check_preset(preset: Preset, n: usize) {
    let model = md::load_preset(preset, None).expect("preset");
    let config = PlantConfig { pole: Some(Pole::from_z_range(0.6, 0.3, -1.0, 1.0, 0.02)), ..PlantConfig::default() };
    let mut plant = MujocoPlant::from_preset(&model, preset, None, &config).expect("plant");
    assert_eq!(plant.dims(), (model.nq, model.nv), "{}: plant and model dimensions", preset.name());
    assert!(rel(plant.total_mass(), model.total_mass()) < 1e-12, "{}: mass {} vs {}", preset.name(), plant.total_mass(), model.total_mass());
    let mut data = Data::new(&model);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst = [0.0f64; 4];
    for _ in 0..n {
        let x = random_state(&model, &mut rng);
        plant.set_state(x.as_slice()).unwrap();
        // the state round trip is exact
        let back = plant.state();
        for (a, b) in back.iter().zip(x.iter()) {
            assert!((a - b).abs() < 1e-14, "{}: state round trip {a} vs {b}", preset.name());
        }
        let q = &x.as_slice()[..model.nq];
        let c = md::center_of_mass(&model, &mut data, q).unwrap();
        let pc = plant.center_of_mass();
        worst[0] = worst[0].max((0..3).map(|k| rel(pc[k], c[k])).fold(0.0, f64::max));
        let m = md::crba(&model, &mut data, q).unwrap().clone();
        let m = DVector::from_iterator(
            m.len(),
            (0..model.nv).flat_map(|i| (0..model.nv).map(move |j| (i, j))).map(|(i, j)| if i <= j { m[(i, j)] } else { m[(j, i)] }),
        );
        let pm = plant.mass_matrix();
        worst[1] = worst[1].max((0..model.nv * model.nv).map(|k| rel(pm[(k / model.nv, k % model.nv)], m[k])).fold(0.0, f64::max));
        // gravity: the bias forces at zero velocity
        let mut x0 = x.clone();
        x0.rows_mut(model.nq, model.nv).fill(0.0);
        plant.set_state(x0.as_slice()).unwrap();
        let g = md::compute_generalized_gravity(&model, &mut data, q).unwrap().clone();
        let pg = plant.bias_forces();
        worst[2] = worst[2].max((0..model.nv).map(|k| rel(pg[k], g[k])).fold(0.0, f64::max));
        // and the full bias C(q, v) v + g(q) at the random velocity (RNEA with zero acceleration)
        plant.set_state(x.as_slice()).unwrap();
        let b = md::nonlinear_effects(&model, &mut data, q, &x.as_slice()[model.nq..]).unwrap().clone();
        // qvel = T v gives qacc = T a + (dT/dt) v, with (dT/dt) v = R (w x v_lin) for a free
        // flyer: memmo's bias is T^T b_mujoco + M (w x v_lin, 0, ...)
        let mut pb = plant.bias_forces();
        if model.has_free_flyer() {
            let v = &x.as_slice()[model.nq..];
            let w = nalgebra::Vector3::new(v[3], v[4], v[5]).cross(&nalgebra::Vector3::new(v[0], v[1], v[2]));
            let mut dv = DVector::zeros(model.nv);
            dv.rows_mut(0, 3).copy_from(&w);
            pb += &pm * dv;
        }
        worst[3] = worst[3].max((0..model.nv).map(|k| rel(pb[k], b[k])).fold(0.0, f64::max));
    }
    println!("{}: worst relative differences: CoM {:.1e}, M {:.1e}, g {:.1e}, C v + g {:.1e}", preset.name(), worst[0], worst[1], worst[2], worst[3]);
    for (w, what) in worst.iter().zip(["CoM", "mass matrix", "gravity", "bias forces"]) {
        assert!(*w < 1e-6, "{}: {what} differs by {w:.2e} (relative)", preset.name());
    }
}

#[test]
fn arm6_plant_equals_the_model() {
    check_preset(Preset::TalosArm6, 50);
}

#[test]
fn wb22_plant_equals_the_model() {
    check_preset(Preset::TalosWb22, 50);
}

#[test]
fn legs14_plant_equals_the_model() {
    check_preset(Preset::TalosLegs14, 20);
}

#[test]
fn standing_robot_touches_the_floor_with_its_soles_only() {
    let model = md::load_preset(Preset::TalosWb22, None).unwrap();
    let mut plant = MujocoPlant::from_preset(&model, Preset::TalosWb22, None, &PlantConfig::default()).unwrap();
    let q = model.reference_configuration("half_sitting").unwrap().clone();
    let mut x = DVector::zeros(model.nq + model.nv);
    x.rows_mut(0, model.nq).copy_from(&q);
    plant.set_state(x.as_slice()).unwrap();
    // gravity compensation of the joints only: the robot settles on its soles
    let tau = vec![0.0; plant.nu()];
    plant.step(&tau, 1).unwrap();
    let c = plant.contacts();
    assert!(c.sole_floor >= 4, "the sole boxes touch the floor at half_sitting: {c:?}");
    assert_eq!(c.body_floor, 0, "{c:?}");
    assert_eq!(c.robot_pole, 0, "{c:?}");
    // the sole frames of the plant are where memmo puts them (z = 0 at half_sitting)
    let mut data = Data::new(&model);
    md::frames_forward_kinematics(&model, &mut data, q.as_slice()).unwrap();
    for sole in ["left_sole_link", "right_sole_link"] {
        let p = plant.body_position(plant.body_id(sole).unwrap());
        let f = data.o_mf[model.frame_id(sole).unwrap()].translation;
        for k in 0..3 {
            assert!((p[k] - f[k]).abs() < 1e-9, "{sole}: plant {p:?} vs memmo {f:?}");
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let model = md::load_preset(Preset::TalosArm6, None).unwrap();
    let mut plant = MujocoPlant::from_preset(&model, Preset::TalosArm6, None, &PlantConfig::default()).unwrap();
    assert!(plant.set_state(&[0.0; 3]).is_err());
    let mut x = vec![0.0; 12];
    x[2] = f64::NAN;
    assert!(plant.set_state(&x).is_err());
    assert!(plant.step(&[0.0; 2], 1).is_err());
    assert!(plant.body_id("no_such_link").is_err());
    let bad = PlantConfig { timestep: 0.0, ..PlantConfig::default() };
    assert!(MujocoPlant::from_preset(&model, Preset::TalosArm6, None, &bad).is_err());
}
