//! The in-process memory: lookup against brute force, refinement lowering the cost, k-NN
//! selection, thread safety, the cost evaluator, the task frame of free-flyer libraries and
//! errors. The library is made here from OCP solves (the planner needs Python), with the
//! metadata the library builder writes.

use memmo_datasets::{Library, LibraryMeta, TrajectoryRecord};
use memmo_dynamics::{load_preset, Model, Preset};
use memmo_memory::{CostEvaluator, Memory, MemoryError, MemoryOptions, OcpSpec, Query, Refiner, MAX_K};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::sync::{Arc, OnceLock};

fn arm6() -> Arc<Model> {
    static M: OnceLock<Arc<Model>> = OnceLock::new();
    M.get_or_init(|| Arc::new(load_preset(Preset::TalosArm6, None).expect("talos-arm6 (example-robot-data)"))).clone()
}

fn meta(model: &Model, name: &str) -> LibraryMeta {
    let mut m = LibraryMeta::new(name, model.nq + model.nv, if model.has_free_flyer() { model.nv - 6 } else { model.nv }, 3);
    m.model_hash = format!("{:016x}", model.fingerprint());
    m.ocp_params = json!({"T": 100, "dt": 0.01, "d_min": 0.15, "collision": [10000.0, 10000.0], "hand": [5.0, 50.0]});
    m.obstacle = json!({"type": "pole", "x": 0.6, "y": 0.3, "radius": 0.02, "length": 2.0});
    m
}

/// A small arm6 library: targets in front of the robot, trajectories from a few FDDP
/// iterations of the avoid OCP (so they are good but not optimal warm starts).
fn library(n: usize, seed: u64) -> Library {
    let model = arm6();
    let meta = meta(&model, "talos-arm6");
    let x0: Vec<f64> = {
        let q = model.reference_configuration("half_sitting").expect("half_sitting");
        q.iter().copied().chain(std::iter::repeat_n(0.0, model.nv)).collect()
    };
    let spec = OcpSpec::from_meta(&meta, &x0, Some(model.clone()), true, None).expect("spec");
    let mut refiner = Refiner::new(&spec).expect("refiner");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut records = Vec::new();
    for id in 0..n as u64 {
        let theta = vec![rng.random_range(0.3..0.5), rng.random_range(0.1..0.5), rng.random_range(-0.2..0.2)];
        if id % 7 == 3 {
            records.push(TrajectoryRecord::failed(id, theta, x0.clone(), "goal_in_collision"));
            continue;
        }
        let r = refiner.solve_static(spec.world_target(&theta), None, 4).expect("solve");
        let xs = r.xs.iter().map(|x| x.as_slice().to_vec()).collect();
        let us = r.us.iter().map(|u| u.as_slice().to_vec()).collect();
        records.push(TrajectoryRecord::ok(id, theta, x0.clone(), xs, us));
    }
    Library::new(meta, records).expect("valid library")
}

fn memory() -> &'static Memory {
    static M: OnceLock<Memory> = OnceLock::new();
    M.get_or_init(|| Memory::from_library(library(40, 7), &MemoryOptions { model: Some(arm6()), ..Default::default() }).expect("memory"))
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

#[test]
fn lookup_matches_brute_force() {
    let m = memory();
    let lib = library(40, 7);
    let ok: Vec<&TrajectoryRecord> = lib.ok_records().collect();
    assert_eq!(m.len(), ok.len());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..200 {
        let q = [rng.random_range(0.2..0.6), rng.random_range(0.0..0.6), rng.random_range(-0.3..0.3)];
        let mut brute: Vec<(u64, f64)> = ok.iter().map(|r| (r.id, dist(&r.theta, &q))).collect();
        brute.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let one = m.nearest(&q, 1).expect("nearest");
        assert_eq!(one[0].0, brute[0].0);
        assert!((one[0].1 - brute[0].1).abs() < 1e-12);
        let k = m.nearest(&q, 5).expect("k nearest");
        assert_eq!(k.iter().map(|c| c.0).collect::<Vec<_>>(), brute[..5].iter().map(|c| c.0).collect::<Vec<_>>());
    }
}

#[test]
fn refinement_lowers_the_cost_and_starts_at_x0() {
    let m = memory();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..8 {
        let target = [rng.random_range(0.3..0.5), rng.random_range(0.1..0.5), rng.random_range(-0.2..0.2)];
        let raw = m.query(&Query { refine_iters: 0, ..Query::new(&target) }).expect("raw");
        let refined = m.query(&Query::new(&target)).expect("refined");
        assert_eq!(raw.neighbour, refined.neighbour);
        assert!(refined.refined.cost < raw.refined.cost, "{} !< {}", refined.refined.cost, raw.refined.cost);
        assert_eq!(refined.refined.iterations, 2);
        let cost0 = m.warm_start_cost(raw.neighbour, &target, None).expect("warm cost");
        assert_eq!(cost0, raw.refined.cost);
        assert_eq!(refined.refined.xs[0], m.spec().x0);
        assert_eq!(refined.refined.xs.len(), 101);
        assert_eq!(refined.refined.us.len(), 100);
        assert!(refined.timings.total_s >= refined.timings.refine_s && refined.timings.refine_s > 0.0);
    }
}

#[test]
fn query_from_another_state_replaces_x0() {
    let m = memory();
    let mut x0 = m.spec().x0.clone();
    x0[2] += 0.1;
    x0[7] = 0.2;
    let target = [0.45, 0.3, 0.0];
    let a = m.query(&Query { x0: Some(x0.as_slice().to_vec()), ..Query::new(&target) }).expect("query");
    assert_eq!(a.refined.xs[0], x0);
    assert!(a.refined.cost.is_finite());
}

#[test]
fn k_nearest_keeps_the_cheapest_refined_candidate() {
    let m = memory();
    let target = [0.42, 0.25, 0.05];
    let a = m.query(&Query { k: 4, ..Query::new(&target) }).expect("query");
    assert_eq!(a.candidates.len(), 4);
    let best = a.candidates.iter().map(|c| c.cost).fold(f64::INFINITY, f64::min);
    assert_eq!(a.refined.cost, best);
    assert!(a.candidates.windows(2).all(|w| w[0].distance <= w[1].distance));
    // Each candidate's cost is what refining it alone gives.
    for c in &a.candidates {
        let (xs, us) = m.trajectory(c.id).expect("stored");
        let world = m.spec().world_target(&target);
        let r = m.with_refiner(|r| r.refine(world, None, xs, us, 2)).expect("refine");
        assert_eq!(r.cost, c.cost);
    }
}

#[test]
fn concurrent_queries_equal_sequential_ones() {
    let m = memory();
    let targets: Vec<[f64; 3]> = (0..8).map(|i| [0.35 + 0.02 * i as f64, 0.15 + 0.04 * i as f64, -0.1 + 0.03 * i as f64]).collect();
    let seq: Vec<_> = targets.iter().map(|t| m.query(&Query::new(t)).expect("query")).collect();
    let par: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = targets.iter().map(|t| s.spawn(move || m.query(&Query::new(t)).expect("query"))).collect();
        hs.into_iter().map(|h| h.join().expect("thread")).collect()
    });
    for (a, b) in seq.iter().zip(&par) {
        assert_eq!(a.neighbour, b.neighbour);
        assert_eq!(a.refined.cost.to_bits(), b.refined.cost.to_bits());
        assert_eq!(a.refined.xs, b.refined.xs);
        assert_eq!(a.refined.us, b.refined.us);
    }
}

#[test]
fn cost_evaluator_matches_the_memory() {
    let lib = library(10, 3);
    let ev = CostEvaluator::new(lib.meta.clone(), Some(arm6()));
    let m = Memory::from_library(lib.clone(), &MemoryOptions { model: Some(arm6()), ..Default::default() }).expect("memory");
    for r in &lib.records {
        let c = ev.cost(r).expect("cost");
        if r.is_ok() {
            assert_eq!(c, Some(m.warm_start_cost(r.id, &r.theta, None).expect("warm cost")));
        } else {
            assert_eq!(c, None);
        }
    }
}

#[test]
fn bad_queries_are_errors() {
    let m = memory();
    let t = [0.4, 0.3, 0.0];
    let invalid = |r: Result<memmo_memory::QueryResult, MemoryError>| matches!(r, Err(MemoryError::InvalidArgument(_)));
    assert!(invalid(m.query(&Query::new(&[0.4, 0.3]))));
    assert!(invalid(m.query(&Query::new(&[0.4, f64::NAN, 0.0]))));
    assert!(invalid(m.query(&Query::new(&[0.4, f64::INFINITY, 0.0]))));
    assert!(invalid(m.query(&Query { k: 0, ..Query::new(&t) })));
    assert!(invalid(m.query(&Query { k: MAX_K + 1, ..Query::new(&t) })));
    assert!(invalid(m.query(&Query { refine_iters: 100_000, ..Query::new(&t) })));
    assert!(invalid(m.query(&Query { x0: Some(vec![0.0; 3]), ..Query::new(&t) })));
    let mut bad = m.spec().x0.as_slice().to_vec();
    bad[8] = f64::NAN;
    assert!(invalid(m.query(&Query { x0: Some(bad), ..Query::new(&t) })));
    assert!(m.warm_start_cost(123_456, &t, None).is_err());
    // the memory still answers
    assert!(m.query(&Query::new(&t)).is_ok());
}

#[test]
fn unusable_libraries_are_refused() {
    let opts = MemoryOptions { model: Some(arm6()), ..Default::default() };
    let lib = library(6, 4);
    let failed_only = Library::new(lib.meta.clone(), lib.records.iter().filter(|r| !r.is_ok()).cloned().collect()).expect("valid");
    assert!(matches!(Memory::from_library(failed_only, &opts), Err(MemoryError::Unusable(_))));
    let mut other_ocp = lib.clone();
    other_ocp.meta.ocp = "walk".into();
    assert!(matches!(Memory::from_library(other_ocp, &opts), Err(MemoryError::Unusable(_))));
    let mut other_model = lib.clone();
    other_model.meta.model_hash = "0123456789abcdef".into();
    assert!(matches!(Memory::from_library(other_model.clone(), &opts), Err(MemoryError::Unusable(_))));
    assert!(Memory::from_library(other_model, &MemoryOptions { skip_fingerprint_check: true, ..opts.clone() }).is_ok());
    let mut no_pole = lib.clone();
    no_pole.meta.obstacle = json!({"type": "box"});
    assert!(matches!(Memory::from_library(no_pole, &opts), Err(MemoryError::Unusable(_))));
    let mut bad_weight = lib.clone();
    bad_weight.meta.ocp_params = json!({"hand": "heavy"});
    assert!(matches!(Memory::from_library(bad_weight, &opts), Err(MemoryError::Unusable(_))));
    assert!(matches!(Memory::from_library(lib, &MemoryOptions { scaling: Some(vec![1.0]), ..opts }), Err(MemoryError::InvalidArgument(_))));
    assert!(Memory::open("/nonexistent/lib.parquet", &MemoryOptions::default()).is_err());
}

#[test]
fn a_library_with_an_unknown_or_missing_metadata_field_is_refused_by_name() {
    let lib = library(3, 2);
    let opts = MemoryOptions { model: Some(arm6()), ..Default::default() };
    let refused = |lib: Library| match Memory::from_library(lib, &opts) {
        Err(MemoryError::Unusable(m)) => m,
        other => panic!("expected an unusable library, got {:?}", other.map(|m| m.len())),
    };
    let mut unknown = lib.clone();
    unknown.meta.ocp_params["w_hand"] = json!([5.0, 50.0]);
    let m = refused(unknown);
    assert!(m.contains("ocp_params: unknown field `w_hand`"), "{m}");
    let mut missing = lib.clone();
    missing.meta.obstacle = json!({"type": "pole", "y": 0.3});
    let m = refused(missing);
    assert!(m.contains("obstacle: missing field `x`"), "{m}");
    let mut other_grid = lib.clone();
    other_grid.meta.ocp_params["T"] = json!(50);
    let m = refused(other_grid);
    assert!(m.contains("T = 50") && m.contains("T = 100"), "{m}");
    // the builder's own parameters (the scenario crate's) are accepted as written
    let mut builder = lib;
    builder.meta.ocp_params = memmo_scenario::AvoidScenario::arm6().to_json();
    assert!(Memory::from_library(builder, &opts).is_ok());
}

#[test]
fn pole_override_moves_the_collision_term() {
    let lib = library(6, 5);
    let base = Memory::from_library(lib.clone(), &MemoryOptions { model: Some(arm6()), ..Default::default() }).expect("memory");
    let moved = Memory::from_library(lib, &MemoryOptions { model: Some(arm6()), pole: Some([0.4, 0.2]), ..Default::default() }).expect("memory");
    assert_eq!((base.spec().params.pole.x, base.spec().params.pole.y), (0.6, 0.3));
    assert_eq!((moved.spec().params.pole.x, moved.spec().params.pole.y), (0.4, 0.2));
    let (id, _) = base.nearest(&[0.4, 0.2, 0.0], 1).expect("nearest")[0];
    let (xs, _) = base.trajectory(id).expect("stored");
    let c0 = base.with_refiner(|r| r.min_clearance(xs)).expect("clearance");
    let c1 = moved.with_refiner(|r| r.min_clearance(xs)).expect("clearance");
    assert!(c1 < c0, "moving the pole next to the target must reduce the clearance: {c1} vs {c0}");
}

#[test]
fn free_flyer_task_keys_are_in_the_base_frame() {
    let model = Arc::new(load_preset(Preset::TalosWb22, None).expect("talos-wb22"));
    let meta = meta(&model, "talos-wb22");
    let q = model.reference_configuration("half_sitting").expect("half_sitting");
    let x0: Vec<f64> = q.iter().copied().chain(std::iter::repeat_n(0.0, model.nv)).collect();
    let spec = OcpSpec::from_meta(&meta, &x0, Some(model.clone()), true, None).expect("spec");
    let base = [x0[0], x0[1], x0[2]];
    let w = spec.world_target(&[0.4, 0.3, 0.0]);
    for k in 0..3 {
        assert!((w[k] - ([0.4, 0.3, 0.0][k] + base[k])).abs() < 1e-12, "{w:?} vs base {base:?}");
    }
    let back = spec.theta_of_world(&w);
    assert!(dist(&back, &[0.4, 0.3, 0.0]) < 1e-12);
    // the pole goes through the same base-frame point
    assert!((spec.params.pole.x - (0.6 + base[0])).abs() < 1e-12 && (spec.params.pole.y - (0.3 + base[1])).abs() < 1e-12);
    // a refiner of the whole-body OCP refines its static warm start
    let mut r = Refiner::new(&spec).expect("refiner");
    let a = r.solve_static(w, None, 1).expect("one iteration");
    let zero: Vec<DVector<f64>> = a.xs.clone();
    assert!(a.cost.is_finite() && zero.len() == 101);
}

/// A library over a pole range: keys `(target, pole x, pole y)`, each trajectory solved with
/// its task's pole.
fn keyed_library(n: usize, seed: u64) -> Library {
    let model = arm6();
    let mut meta = meta(&model, "talos-arm6");
    meta.theta_dim = 5;
    meta.obstacle = json!({"type": "pole", "x": 0.6, "y": 0.3, "range": {"x": [0.5, 0.7], "y": [0.2, 0.4]}});
    let x0: Vec<f64> = {
        let q = model.reference_configuration("half_sitting").expect("half_sitting");
        q.iter().copied().chain(std::iter::repeat_n(0.0, model.nv)).collect()
    };
    let spec = OcpSpec::from_meta(&meta, &x0, Some(model.clone()), true, None).expect("spec");
    assert!(spec.key_pole.is_some());
    let mut refiner = Refiner::new(&spec).expect("refiner");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let records = (0..n as u64)
        .map(|id| {
            let theta = vec![
                rng.random_range(0.3..0.5),
                rng.random_range(0.1..0.5),
                rng.random_range(-0.2..0.2),
                rng.random_range(0.5..0.7),
                rng.random_range(0.2..0.4),
            ];
            refiner.set_pole(&spec.world_pole(&theta).expect("keyed")).expect("pole");
            let r = refiner.solve_static(spec.world_target(&theta), None, 3).expect("solve");
            let xs = r.xs.iter().map(|x| x.as_slice().to_vec()).collect();
            let us = r.us.iter().map(|u| u.as_slice().to_vec()).collect();
            TrajectoryRecord::ok(id, theta, x0.clone(), xs, us)
        })
        .collect();
    Library::new(meta, records).expect("valid library")
}

#[test]
fn a_library_over_a_pole_range_is_queried_with_the_pole_and_refines_with_it() {
    let lib = keyed_library(24, 11);
    let opts = MemoryOptions { model: Some(arm6()), ..Default::default() };
    // the metric: Euclidean over (target, pole) scaled per dimension
    for w in [1.0, 3.0] {
        let scaling = vec![1.0, 1.0, 1.0, w, w];
        let m = Memory::from_library(lib.clone(), &MemoryOptions { scaling: Some(scaling.clone()), ..opts.clone() }).expect("keyed memory");
        assert!(m.keys_carry_pole());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let q: Vec<f64> = [(0.3, 0.5), (0.1, 0.5), (-0.2, 0.2), (0.5, 0.7), (0.2, 0.4)].iter().map(|&(a, b)| rng.random_range(a..b)).collect();
            let scaled = |t: &[f64]| -> Vec<f64> { t.iter().zip(&scaling).map(|(a, s)| a * s).collect() };
            let brute = lib.ok_records().map(|r| (r.id, dist(&scaled(&r.theta), &scaled(&q)))).min_by(|a, b| a.1.total_cmp(&b.1)).expect("rows");
            let got = m.nearest(&q, 1).expect("nearest")[0];
            assert_eq!(got.0, brute.0);
            assert!((got.1 - brute.1).abs() < 1e-12);
            assert_eq!(m.key(&q[..3], Some([q[3], q[4]])).expect("key"), q);
        }
    }
    // the refinement OCP has the query's pole: the same warm start refined by a memory over the
    // same trajectories keyed by the target only, opened with that pole, gives the same iterate
    let keyed = Memory::from_library(lib.clone(), &opts).expect("keyed memory");
    let default_pole = keyed.with_refiner(|r| Ok(r.pole_axis())).expect("pole").expect("collision pair");
    let mut plain_lib = lib.clone();
    plain_lib.meta.theta_dim = 3;
    plain_lib.meta.obstacle = json!({"type": "pole", "x": 0.6, "y": 0.3});
    for r in plain_lib.records.iter_mut() {
        r.theta.truncate(3);
    }
    for (key, id) in [(vec![0.42, 0.33, 0.05, 0.52, 0.37], 4u64), (vec![0.35, 0.2, -0.1, 0.68, 0.22], 9)] {
        let at = Memory::from_library(plain_lib.clone(), &MemoryOptions { pole: Some([key[3], key[4]]), ..opts.clone() }).expect("memory at the pole");
        let (xs, us) = keyed.trajectory(id).expect("stored");
        let world = keyed.spec().world_target(&key);
        let a = keyed.with_refiner_for(&key, |r| r.refine(world, None, xs, us, 2)).expect("keyed refine");
        let b = at.with_refiner(|r| r.refine(world, None, xs, us, 2)).expect("refine at the pole");
        assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "{} vs {}", a.cost, b.cost);
        assert!(a.xs.iter().zip(&b.xs).all(|(p, q)| p == q));
        // the cost column of a keyed record is under its own pole
        let rec = lib.get(id).expect("record");
        let c = CostEvaluator::new(lib.meta.clone(), Some(arm6())).cost(rec).expect("cost").expect("ok row");
        let w = keyed.warm_start_cost(id, &rec.theta, None).expect("warm-start cost");
        assert_eq!(c.to_bits(), w.to_bits());
        // and the query refines with the key's pole, then gives the refiner back with the default
        let q = keyed.query(&Query { target: key.clone(), x0: None, k: 1, refine_iters: 2 }).expect("query");
        let (n, _) = keyed.nearest(&key, 1).expect("nearest")[0];
        let (nxs, nus) = keyed.trajectory(n).expect("stored");
        let c = at.with_refiner(|r| r.refine(world, None, nxs, nus, 2)).expect("refine");
        assert_eq!(q.refined.cost.to_bits(), c.cost.to_bits());
        assert_eq!(keyed.with_refiner(|r| Ok(r.pole_axis())).expect("pole"), Some(default_pole));
    }
    assert_ne!(default_pole.0[0], 0.52);
}

#[test]
fn pole_keys_and_libraries_that_do_not_match_are_errors() {
    let keyed = Memory::from_library(keyed_library(4, 2), &MemoryOptions { model: Some(arm6()), ..Default::default() }).expect("keyed");
    let e = keyed.nearest(&[0.4, 0.3, 0.0], 1).unwrap_err().to_string();
    assert!(e.contains("needs the current pole position"), "{e}");
    let e = keyed.key(&[0.4, 0.3, 0.0, 0.5, 0.3], Some([0.5, 0.3])).unwrap_err().to_string();
    assert!(e.contains("the target has 3 entries"), "{e}");
    let e = keyed.query(&Query::new(&[0.4, 0.3, 0.0, f64::NAN, 0.3])).unwrap_err().to_string();
    assert!(e.contains("target[3] is not finite"), "{e}");
    let e = memory().key(&[0.4, 0.3, 0.0], Some([0.5, 0.3])).unwrap_err().to_string();
    assert!(e.contains("no obstacle position"), "{e}");
    let e = memory().nearest(&[0.4, 0.3, 0.0, 0.5, 0.3], 1).unwrap_err().to_string();
    assert!(e.contains("target has 5 entries"), "{e}");
    // a range with keys that cannot hold the pole, an empty range, a range through the base
    let mut lib = keyed_library(2, 3);
    for (obstacle, dim, what) in [
        (json!({"type": "pole", "x": 0.6, "y": 0.3, "range": {"x": [0.5, 0.7], "y": [0.2, 0.4]}}), 3, "theta_dim is 3"),
        (json!({"type": "pole", "x": 0.6, "y": 0.3, "range": {"x": [0.7, 0.5], "y": [0.2, 0.4]}}), 5, "range is empty"),
        (json!({"type": "pole", "x": 0.6, "y": 0.3, "range": {"x": [-0.1, 0.7], "y": [-0.1, 0.4]}}), 5, "overlaps the robot base"),
        (json!({"type": "pole", "x": 0.6, "y": 0.3, "range": {"x": [0.5, 0.7], "z": [0.2, 0.4]}}), 5, "unknown field `z`"),
    ] {
        lib.meta.obstacle = obstacle;
        lib.meta.theta_dim = dim;
        let e = OcpSpec::from_meta(&lib.meta, &lib.records[0].x0, Some(arm6()), true, None).unwrap_err().to_string();
        assert!(e.contains(what), "{what}: {e}");
    }
}

/// The memory returns a row's optimised trajectory where it has one (else its plan), and the
/// plans with `StoredTrajectory::Planned`.
#[test]
fn the_memory_returns_the_optimised_or_the_planned_trajectory() {
    use memmo_datasets::Optimization;
    use memmo_memory::StoredTrajectory;
    let mut lib = library(8, 4);
    let opt_of = |r: &TrajectoryRecord| {
        let xs: Vec<Vec<f64>> = r.xs.as_ref().unwrap().iter().map(|x| x.iter().map(|v| v + 1e-3).collect()).collect();
        Optimization {
            status: "ok".into(),
            xs: Some(xs),
            us: r.us.clone(),
            cost: Some(1.0),
            iterations: Some(10),
            time_s: Some(0.1),
            min_clearance: Some(0.05),
        }
    };
    let ok: Vec<u64> = lib.records.iter().filter(|r| r.is_ok()).map(|r| r.id).collect();
    for r in lib.records.iter_mut().filter(|r| r.is_ok()) {
        r.optimization = Some(if r.id == ok[0] { Optimization::failed("not_converged:500", Some(2.0), Some(500), None) } else { opt_of(r) });
    }
    let lib = Library::new(lib.meta.clone(), lib.records.clone()).expect("valid library");
    let open = |t: StoredTrajectory| Memory::from_library(lib.clone(), &MemoryOptions { model: Some(arm6()), trajectory: t, ..Default::default() }).unwrap();
    let (opt, plan) = (open(StoredTrajectory::Optimized), open(StoredTrajectory::Planned));
    assert_eq!((opt.optimized_len(), plan.optimized_len()), (ok.len() - 1, 0));
    assert_eq!((opt.stored_trajectory(), plan.stored_trajectory()), (StoredTrajectory::Optimized, StoredTrajectory::Planned));
    for r in lib.records.iter().filter(|r| r.is_ok()) {
        let at3 = |m: &Memory| m.trajectory(r.id).unwrap().0[3].as_slice().to_vec();
        let planned = r.xs.as_ref().unwrap()[3].clone();
        assert_eq!(at3(&plan), planned);
        match r.optimized() {
            Some((xs, _)) => assert_eq!(at3(&opt), xs[3]),
            None => assert_eq!(at3(&opt), planned, "a failed optimisation keeps the plan"),
        }
    }
    let e = "middle".parse::<StoredTrajectory>().unwrap_err().to_string();
    assert!(e.contains("'optimized' or 'planned'") && !e.contains('\n'), "{e}");
}
