//! The mesh collision model (Coal on the URDF meshes) against the capsule and hull models on
//! random configurations: every model is sound with respect to the finer one (a capsule
//! contains its hull, a hull its mesh), the distances are ordered the same way, and a mesh
//! missing from the robot description is an error that names it. (The cross-check against
//! python-fcl on the same meshes is tests/python/test_planner.py.)

use memmo_dynamics::{Preset, RobotFiles};
use memmo_planner::collision::CollisionGeometry;
use memmo_planner::{PlannerError, Problem, ProblemOptions, Reject};
use rand::{Rng, SeedableRng};

fn problem(p: Preset, g: CollisionGeometry) -> Problem {
    if let Err(e) = RobotFiles::find_talos() {
        panic!("example-robot-data not found ({e}): the planner tests need the Talos files");
    }
    let mut o = ProblemOptions::for_preset(p);
    o.collision.geometry = g;
    Problem::new(p, None, o).expect("problem")
}

fn hit(p: &Problem, ws: &mut memmo_planner::problem::Workspace, x: &[f64]) -> bool {
    matches!(p.reject_x(ws, x), Some(Reject::Collision(_)))
}

#[test]
fn meshes_hulls_and_capsules_are_nested_on_random_arm6_configurations() {
    let caps = problem(Preset::TalosArm6, CollisionGeometry::Capsules);
    let hulls = problem(Preset::TalosArm6, CollisionGeometry::Hulls);
    let mesh = problem(Preset::TalosArm6, CollisionGeometry::Meshes);
    assert_eq!(mesh.collision.geometry, CollisionGeometry::Meshes, "meshes are the default model");
    assert!(mesh.collision.bodies.iter().filter(|b| b.name != "forearm").all(|b| b.shape.is_some()));
    assert!(caps.collision.bodies.iter().all(|b| b.shape.is_none()));
    // the capsules drop the pairs that overlap at half_sitting; the meshes keep them
    assert!(mesh.collision.self_pairs.len() >= caps.collision.self_pairs.len());
    let (mut wc, mut wh, mut wm) = (caps.workspace(), hulls.workspace(), mesh.workspace());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (mut n_caps, mut n_hull, mut n_mesh) = (0, 0, 0);
    let n = 3000;
    for _ in 0..n {
        let x: Vec<f64> = (0..6).map(|k| rng.random_range(mesh.lo[k]..mesh.hi[k])).collect();
        let (c, h, m) = (hit(&caps, &mut wc, &x), hit(&hulls, &mut wh, &x), hit(&mesh, &mut wm, &x));
        n_caps += c as usize;
        n_hull += h as usize;
        n_mesh += m as usize;
        // pairs the capsule model dropped are not checked by it: compare on the pole and the
        // common pairs only through the clearance below, and on the verdicts where the capsule
        // model checks every pair the mesh model checks
        if caps.collision.dropped_pairs.is_empty() {
            assert!(!m || c, "a mesh collision the capsules miss at {x:?}");
        }
        assert!(!m || h, "a mesh collision the hulls miss at {x:?}");
        // distances to the pole: capsule <= hull <= mesh (to rounding); the mesh model's
        // clearance is its hulls'
        let dc = caps.collision.pole_clearance(&wc.cd);
        let dh = hulls.collision.pole_clearance(&wh.cd);
        let dm = mesh.collision.pole_clearance(&wm.cd);
        if dh > 0.0 {
            assert!(dc <= dh + 1e-9 && (dm - dh).abs() < 1e-9, "pole clearance capsule {dc}, hull {dh}, mesh model {dm} at {x:?}");
            for &i in &mesh.collision.pole_bodies {
                let exact = mesh.collision.pole_distance(&wm.cd, i);
                assert!(exact >= dh - 1e-6, "{}: mesh distance {exact} below the hull clearance {dh}", mesh.collision.bodies[i].name);
            }
        }
    }
    eprintln!("arm6, {n} random states in collision: capsules {n_caps}, hulls {n_hull}, meshes {n_mesh}");
    assert!(n_mesh > 0 && n_mesh < n, "the sample must have both kinds of states");
    assert!(n_mesh <= n_hull, "meshes {n_mesh} > hulls {n_hull}");
}

#[test]
fn mesh_pole_clearance_is_coals_distance_where_the_capsules_say_close() {
    // at half_sitting the left hand is in front of the torso, the pole 0.6 m ahead
    let caps = problem(Preset::TalosArm6, CollisionGeometry::Capsules);
    let mesh = problem(Preset::TalosArm6, CollisionGeometry::Meshes);
    let (mut wc, mut wm) = (caps.workspace(), mesh.workspace());
    assert!(caps.reject_x(&mut wc, &caps.x0).is_none() && mesh.reject_x(&mut wm, &mesh.x0).is_none());
    let (dc, dm) = (caps.collision.pole_clearance(&wc.cd), mesh.collision.pole_clearance(&wm.cd));
    assert!(dm.is_finite() && dm >= dc && dm - dc < 0.1, "capsule {dc}, mesh {dm}");
}

#[test]
fn the_whole_body_model_builds_on_meshes_and_accepts_its_start() {
    let p = problem(Preset::TalosWb22, CollisionGeometry::Meshes);
    let mut ws = p.workspace();
    assert!(p.reject_x(&mut ws, &p.x0).is_none());
    assert!(!p.collision.self_pairs.is_empty());
}

#[test]
fn a_missing_mesh_is_an_error_naming_the_link_and_the_file() {
    let files = RobotFiles::find_talos().expect("example-robot-data");
    let dir = tempfile::tempdir().unwrap();
    // the same layout under a new share folder, with one collision mesh renamed away
    let robots = dir.path().join("example-robot-data/robots");
    let urdf_dir = robots.join("talos_data/robots");
    std::fs::create_dir_all(&urdf_dir).unwrap();
    let share = files.urdf.ancestors().nth(5).unwrap().to_path_buf();
    let text = std::fs::read_to_string(&files.urdf).unwrap();
    let text = text.replace("package://", &format!("file://{}/", share.display()));
    let at = text.find("<link name=\"arm_left_4_link\"").expect("the URDF has arm_left_4_link");
    let col = at + text[at..].find("<collision>").expect("arm_left_4_link has a collision element");
    let k = col + text[col..].find("arm_4_collision.STL").expect("arm_left_4_link has a collision mesh");
    let text = format!("{}arm_4_collision_gone.STL{}", &text[..k], &text[k + "arm_4_collision.STL".len()..]);
    let urdf = urdf_dir.join("talos_reduced.urdf");
    std::fs::write(&urdf, text).unwrap();
    let moved = RobotFiles { urdf, srdf: files.srdf.clone() };
    let mut o = ProblemOptions::for_preset(Preset::TalosArm6);
    for g in [CollisionGeometry::Meshes, CollisionGeometry::Capsules] {
        o.collision.geometry = g;
        match Problem::new(Preset::TalosArm6, Some(&moved), o.clone()) {
            Err(PlannerError::Io(m)) => assert!(m.contains("arm_left_4_link") && m.contains("arm_4_collision_gone.STL"), "{m}"),
            Err(e) => panic!("{g}: expected an i/o error naming the mesh, got {e}"),
            Ok(_) => panic!("{g}: a missing mesh must be an error"),
        }
    }
}

#[test]
fn the_collision_option_parses_its_names() {
    for g in [CollisionGeometry::Meshes, CollisionGeometry::Hulls, CollisionGeometry::Capsules] {
        assert_eq!(g.to_string().parse::<CollisionGeometry>().unwrap(), g);
    }
    assert!(matches!("mesh".parse::<CollisionGeometry>(), Err(PlannerError::InvalidArgument(m)) if m.contains("meshes, hulls or capsules")));
}
