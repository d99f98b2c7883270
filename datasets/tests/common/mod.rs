//! Shared fixtures of the integration tests.
#![allow(dead_code)]

use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::RecordBatch;
use memmo_datasets::{LibraryMeta, TrajectoryRecord};
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// arm6-like metadata with a short horizon.
pub fn meta(horizon: usize) -> LibraryMeta {
    let mut m = LibraryMeta::new("talos-arm6", 12, 6, 3);
    m.horizon = horizon;
    m.model_hash = "sha256:0123abcd".into();
    m.seed = 7;
    m.ocp_params = serde_json::json!({"w_collision": 10000.0, "d_min": 0.15});
    m.extra.insert("n".into(), "40".into());
    m.extra.insert("planner".into(), "\"RRTConnect\"".into());
    m
}

const FAILURES: [&str; 5] = ["goal_in_collision", "ik_failed", "plan_timeout", "dense_invalid:collision@37", "error:ValueError"];

/// `n` records with ids `first..first+n`, about a quarter failed.
pub fn records(meta: &LibraryMeta, first: u64, n: usize, seed: u64) -> Vec<TrajectoryRecord> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x0: Vec<f64> = (0..meta.nx).map(|i| i as f64 * 0.1).collect();
    (0..n as u64)
        .map(|k| {
            let id = first + k;
            let theta: Vec<f64> = (0..meta.theta_dim).map(|_| rng.random_range(-0.5..0.5)).collect();
            if rng.random_bool(0.25) {
                let mut r = TrajectoryRecord::failed(id, theta, x0.clone(), FAILURES[(id % 5) as usize]);
                r.planner_time_s = Some(rng.random_range(0.0..2.0));
                r
            } else {
                let xs = (0..=meta.horizon).map(|_| (0..meta.nx).map(|_| rng.random_range(-3.0..3.0)).collect()).collect();
                let us = (0..meta.horizon).map(|_| (0..meta.nu).map(|_| rng.random_range(-50.0..50.0)).collect()).collect();
                let mut r = TrajectoryRecord::ok(id, theta, x0.clone(), xs, us);
                r.cost = rng.random_bool(0.7).then(|| rng.random_range(0.0..100.0));
                r.planner_time_s = Some(rng.random_range(0.0..0.1));
                r.tree_nodes = Some(rng.random_range(2..5000));
                r.path_length = Some(rng.random_range(0.5..5.0));
                r.min_clearance = rng.random_bool(0.9).then(|| rng.random_range(0.01..0.3));
                r
            }
        })
        .collect()
}

/// Writes `batch` as a Parquet file with the given key-value metadata, bypassing every
/// memmo check (to make invalid files).
pub fn write_raw(path: &Path, batch: &RecordBatch, kv: &[(String, String)]) {
    let props = WriterProperties::builder().set_key_value_metadata(Some(kv.iter().map(|(k, v)| KeyValue::new(k.clone(), v.clone())).collect())).build();
    let file = File::create(path).unwrap();
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).unwrap();
    w.write(batch).unwrap();
    w.close().unwrap();
}

/// `batch` without column `name`.
pub fn drop_column(batch: &RecordBatch, name: &str) -> RecordBatch {
    let schema = batch.schema();
    let keep: Vec<usize> = (0..schema.fields().len()).filter(|&i| schema.field(i).name() != name).collect();
    batch.project(&keep).unwrap()
}

/// `batch` with column `name` replaced.
pub fn replace_column(batch: &RecordBatch, name: &str, array: arrow_array::ArrayRef) -> RecordBatch {
    let schema = batch.schema();
    let mut fields: Vec<arrow_schema::Field> = schema.fields().iter().map(|f| f.as_ref().clone()).collect();
    let mut cols = batch.columns().to_vec();
    let i = fields.iter().position(|f| f.name() == name).unwrap();
    fields[i] = arrow_schema::Field::new(name, array.data_type().clone(), true);
    cols[i] = array;
    RecordBatch::try_new(Arc::new(arrow_schema::Schema::new(fields)), cols).unwrap()
}
