//! A small fixture for the Python-side format checks (tests/python/test_datasets_format.py).
//!
//! `write_fixture PATH` writes a 10-task arm6-shaped library (nx 12, nu 6, T 100, 3-D keys)
//! with known values: for task `k`, `theta = [0.55 + 0.01k, 0.05 + 0.02k, -0.25 + 0.03k]`,
//! `xs[t][j] = k + 0.01 t + 0.0001 j`, `us[t][j] = -k + 0.5 t + j`, `x0 = xs[0]`; tasks with
//! `k % 3 == 1` fail (`ik_failed`, `plan_timeout`, `dense_invalid:collision@37`, ...); ok
//! tasks have `cost = 1.5 k` when k is even, `tree_nodes = 100 + k`, `path_length = 1 + 0.1 k`,
//! `min_clearance = 0.02`; every task has `planner_time_s = 0.001 k`. Two row groups.
//!
//! `write_fixture --read PATH` opens a library with memmo's reader and prints a JSON summary
//! on stdout (exit code 2 and `{"error": ...}` when the file is rejected).

use std::process::ExitCode;

use memmo_datasets::{Library, LibraryMeta, LibraryWriter, TrajectoryRecord};
use serde_json::json;

fn fixture_records(meta: &LibraryMeta) -> Vec<TrajectoryRecord> {
    let failures = ["ik_failed", "plan_timeout", "dense_invalid:collision@37", "goal_in_collision"];
    (0..10u64)
        .map(|k| {
            let kf = k as f64;
            let theta = vec![0.55 + 0.01 * kf, 0.05 + 0.02 * kf, -0.25 + 0.03 * kf];
            let xs: Vec<Vec<f64>> = (0..=meta.horizon).map(|t| (0..meta.nx).map(|j| kf + 0.01 * t as f64 + 0.0001 * j as f64).collect()).collect();
            let x0 = xs[0].clone();
            let mut r = if k % 3 == 1 {
                TrajectoryRecord::failed(k, theta, x0, failures[(k / 3) as usize % failures.len()])
            } else {
                let us = (0..meta.horizon).map(|t| (0..meta.nu).map(|j| -kf + 0.5 * t as f64 + j as f64).collect()).collect();
                let mut r = TrajectoryRecord::ok(k, theta, x0, xs, us);
                r.cost = (k % 2 == 0).then_some(1.5 * kf);
                r.tree_nodes = Some(100 + k);
                r.path_length = Some(1.0 + 0.1 * kf);
                r.min_clearance = Some(0.02);
                r
            };
            r.planner_time_s = Some(0.001 * kf);
            r
        })
        .collect()
}

fn write(path: &str) -> Result<serde_json::Value, memmo_datasets::DatasetError> {
    let mut meta = LibraryMeta::new("talos-arm6", 12, 6, 3);
    meta.model_hash = "fixture-hash".into();
    meta.seed = 42;
    meta.ocp_params = json!({"w_collision": 10000.0, "d_min": 0.15, "w_hand": [5.0, 50.0]});
    // the format stores any obstacle; this is the baseline pipeline's pole
    meta.obstacle = json!({"type": "pole", "x": 0.6, "y": 0.3, "radius": 0.02, "length": 2.0});
    meta.extra.insert("fixture".into(), "true".into());
    meta.extra.insert("n".into(), "10".into());
    let recs = fixture_records(&meta);
    let mut w = LibraryWriter::create(path, &meta)?;
    w.write(&recs[..6])?;
    w.write(&recs[6..])?;
    let s = w.finish()?;
    Ok(json!({"path": path, "rows": s.rows, "rows_ok": s.rows_ok, "row_groups": s.row_groups, "checksum": s.checksum}))
}

fn read(path: &str) -> Result<serde_json::Value, memmo_datasets::DatasetError> {
    let lib = Library::open(path, None)?;
    let rows: Vec<serde_json::Value> = lib
        .records
        .iter()
        .map(|r| {
            json!({
                "id": r.id,
                "status": r.status,
                "theta": r.theta,
                "x0_len": r.x0.len(),
                "xs_shape": r.xs.as_ref().map(|x| [x.len(), x.first().map_or(0, Vec::len)]),
                "us_shape": r.us.as_ref().map(|u| [u.len(), u.first().map_or(0, Vec::len)]),
                "xs_last": r.xs.as_ref().and_then(|x| x.last().cloned()),
                "cost": r.cost,
                "planner_time_s": r.planner_time_s,
                "tree_nodes": r.tree_nodes,
                "path_length": r.path_length,
                "min_clearance": r.min_clearance,
            })
        })
        .collect();
    let m = &lib.meta;
    Ok(json!({
        "rows": lib.len(),
        "n_ok": lib.n_ok(),
        "meta": {
            "model": m.model, "model_hash": m.model_hash, "ocp": m.ocp, "ocp_params": m.ocp_params,
            "dt": m.dt, "T": m.horizon, "nx": m.nx, "nu": m.nu, "theta_dim": m.theta_dim,
            "obstacle": m.obstacle, "generator": {"name": m.generator.name, "version": m.generator.version},
            "seed": m.seed, "created_utc": m.created_utc, "extra": m.extra,
        },
        "records": rows,
    }))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.as_slice() {
        [flag, path] if flag == "--read" => read(path),
        [path] if !path.starts_with('-') => write(path),
        _ => {
            eprintln!("usage: write_fixture PATH | write_fixture --read PATH");
            return ExitCode::from(1);
        }
    };
    match result {
        Ok(v) => {
            println!("{v}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            println!("{}", json!({"error": e.to_string()}));
            ExitCode::from(2)
        }
    }
}
