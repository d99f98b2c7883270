//! Round trip, validation and robustness of the library format.

mod common;

use std::sync::Arc;

use arrow_array::builder::{Float64Builder, ListBuilder};
use arrow_array::{ArrayRef, Int64Array, StringArray};
use common::{drop_column, meta, records, replace_column, write_raw};
use memmo_datasets::{record_batch, temporary_path, write_library, DatasetError, Expectation, Library, LibraryMeta, LibraryWriter, TrajectoryRecord};
use parquet::file::reader::{FileReader, SerializedFileReader};

fn kv(m: &LibraryMeta) -> Vec<(String, String)> {
    m.to_key_values()
}

#[test]
fn round_trip_streaming_row_groups() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sub/lib.parquet");
    let m = meta(100);
    let recs = records(&m, 0, 50, 1);
    let mut w = LibraryWriter::create(&path, &m).unwrap();
    for chunk in recs.chunks(16) {
        w.write(chunk).unwrap();
        assert!(!path.exists(), "final path must not exist before finish");
        assert!(temporary_path(&path).exists());
    }
    w.write(&[]).unwrap();
    let s = w.finish().unwrap();
    assert_eq!((s.rows, s.row_groups), (50, 4));
    assert_eq!(s.rows_ok, recs.iter().filter(|r| r.is_ok()).count());
    assert!(path.exists() && !temporary_path(&path).exists());

    let reader = SerializedFileReader::new(std::fs::File::open(&path).unwrap()).unwrap();
    assert_eq!(reader.metadata().num_row_groups(), 4);

    let lib = Library::open(&path, Some(&Expectation::matching(&m))).unwrap();
    assert_eq!(lib.meta, m);
    assert_eq!(lib.records, recs);
    assert_eq!(lib.n_ok(), s.rows_ok);
    assert_eq!(lib.get(17), recs.iter().find(|r| r.id == 17));
    assert!(lib.get(1000).is_none());
    let (ids, thetas) = lib.thetas();
    assert_eq!(ids.len(), lib.n_ok());
    assert_eq!(thetas[0], lib.ok_records().next().unwrap().theta);
    assert_eq!(Library::read_meta(&path).unwrap(), m);
    let idx = lib.index(None).unwrap();
    let probe = lib.ok_records().nth(3).unwrap();
    assert_eq!(idx.nearest(&probe.theta).unwrap(), (probe.id, 0.0));
}

#[test]
fn empty_library_and_unsorted_ids() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(5);
    let p = dir.path().join("empty.parquet");
    write_library(&p, &m, &[]).unwrap();
    let lib = Library::open(&p, None).unwrap();
    assert!(lib.is_empty());
    assert!(matches!(lib.index(None).unwrap().nearest(&[0.0; 3]), Err(DatasetError::EmptyIndex)));

    let mut recs = records(&m, 0, 10, 2);
    recs.reverse();
    let p = dir.path().join("rev.parquet");
    write_library(&p, &m, &recs).unwrap();
    let lib = Library::open(&p, None).unwrap();
    assert_eq!(lib.records, recs);
    for r in &recs {
        assert_eq!(lib.get(r.id), Some(r));
    }
}

#[test]
fn dropping_a_writer_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lib.parquet");
    let m = meta(5);
    {
        let mut w = LibraryWriter::create(&path, &m).unwrap();
        w.write(&records(&m, 0, 5, 3)).unwrap();
    }
    assert!(!path.exists() && !temporary_path(&path).exists());
}

#[test]
fn writer_rejects_invalid_records() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(5);
    let mut w = LibraryWriter::create(dir.path().join("lib.parquet"), &m).unwrap();
    let good = records(&m, 0, 20, 4);
    let ok = good.iter().find(|r| r.is_ok()).unwrap().clone();
    let failed = good.iter().find(|r| !r.is_ok()).unwrap().clone();
    let mut cases: Vec<(TrajectoryRecord, &str)> = Vec::new();
    let mut r = ok.clone();
    r.xs.as_mut().unwrap().pop();
    cases.push((r, "xs has 5 rows, expected 6"));
    let mut r = ok.clone();
    r.us.as_mut().unwrap()[2].push(1.0);
    cases.push((r, "us[2] has length 7, expected 6"));
    let mut r = ok.clone();
    r.xs.as_mut().unwrap()[3][4] = f64::NAN;
    cases.push((r, "xs[3][4] = NaN is not finite"));
    let mut r = ok.clone();
    r.cost = Some(f64::INFINITY);
    cases.push((r, "cost = inf is not finite"));
    let mut r = ok.clone();
    r.theta.push(0.0);
    cases.push((r, "theta has length 4, expected theta_dim = 3"));
    let mut r = ok.clone();
    r.x0[0] = f64::NAN;
    cases.push((r, "x0[0] = NaN is not finite"));
    let mut r = ok.clone();
    r.us = None;
    cases.push((r, "status \"ok\" but xs or us is null"));
    let mut r = failed.clone();
    r.xs = ok.xs.clone();
    cases.push((r, "but xs/us are not null"));
    let mut r = failed.clone();
    r.cost = Some(1.0);
    cases.push((r, "but cost is not null"));
    let mut r = failed.clone();
    r.status.clear();
    cases.push((r, "empty status"));
    for (r, msg) in cases {
        let e = w.write(&[good[0].clone(), r.clone()]).unwrap_err();
        assert!(matches!(e, DatasetError::InvalidRow { id, .. } if id == r.id), "{e}");
        assert!(e.to_string().contains(msg), "{e} does not contain {msg}");
    }
    assert_eq!(w.rows(), 0, "nothing written from a rejected batch");
    w.write(&good[..3]).unwrap();
    let e = w.write(&good[2..4]).unwrap_err();
    assert!(matches!(e, DatasetError::DuplicateId { id: 2, .. }), "{e}");
    let e = w.write(&[good[5].clone(), good[5].clone()]).unwrap_err();
    assert!(matches!(e, DatasetError::DuplicateId { id: 5, .. }), "{e}");
}

#[test]
fn bad_metadata_is_rejected_at_create() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = meta(5);
    m.dt = 0.0;
    assert!(matches!(LibraryWriter::create(dir.path().join("a.parquet"), &m), Err(DatasetError::BadMetadata { .. })));
    let mut m = meta(5);
    m.extra.insert("nx".into(), "3".into());
    assert!(matches!(LibraryWriter::create(dir.path().join("a.parquet"), &m), Err(DatasetError::InvalidArgument(_))));
    let mut m = meta(5);
    m.ocp_params = serde_json::json!([1, 2]);
    assert!(LibraryWriter::create(dir.path().join("a.parquet"), &m).is_err());
}

#[test]
fn expectation_mismatches() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(5);
    let p = dir.path().join("lib.parquet");
    write_library(&p, &m, &records(&m, 0, 5, 5)).unwrap();
    let base = Expectation::matching(&m);
    let cases: Vec<(Expectation, &str)> = vec![
        (Expectation { model: Some("talos-wb22".into()), ..base.clone() }, "model"),
        (Expectation { model_hash: Some("other".into()), ..base.clone() }, "model_hash"),
        (Expectation { nx: Some(57), ..base.clone() }, "nx"),
        (Expectation { nu: Some(22), ..base.clone() }, "nu"),
        (Expectation { horizon: Some(100), ..base.clone() }, "T"),
        (Expectation { dt: Some(0.02), ..base.clone() }, "dt"),
        (Expectation { theta_dim: Some(4), ..base.clone() }, "theta_dim"),
        (Expectation { ocp: Some("reach".into()), ..base.clone() }, "ocp"),
    ];
    for (e, field) in cases {
        match Library::open(&p, Some(&e)) {
            Err(DatasetError::Mismatch { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    Library::open(&p, Some(&Expectation::default())).unwrap();
}

/// A valid file (T = 6) and its records, for the corruption tests.
fn fixture(dir: &std::path::Path) -> (std::path::PathBuf, LibraryMeta, Vec<TrajectoryRecord>) {
    let m = meta(6);
    let recs = records(&m, 0, 12, 6);
    let p = dir.join("valid.parquet");
    let mut w = LibraryWriter::create(&p, &m).unwrap();
    w.write(&recs[..6]).unwrap();
    w.write(&recs[6..]).unwrap();
    w.finish().unwrap();
    (p, m, recs)
}

#[test]
fn truncated_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (p, _, _) = fixture(dir.path());
    let bytes = std::fs::read(&p).unwrap();
    let n = bytes.len();
    let q = dir.path().join("cut.parquet");
    let mut cuts: Vec<usize> = vec![0, 1, 4, 7, 8, 100, n / 3, n / 2, n - 100, n - 9, n - 8, n - 5, n - 4, n - 1];
    cuts.extend((0..n).step_by(97));
    for cut in cuts {
        std::fs::write(&q, &bytes[..cut]).unwrap();
        let e = Library::open(&q, None).expect_err(&format!("cut at {cut} of {n}"));
        assert!(matches!(e, DatasetError::Corrupt { .. }), "cut {cut}: {e}");
        assert!(Library::read_meta(&q).is_err());
    }
    // Garbage and a missing file.
    std::fs::write(&q, b"definitely not parquet, definitely not parquet").unwrap();
    assert!(matches!(Library::open(&q, None), Err(DatasetError::Corrupt { .. })));
    assert!(matches!(Library::open(dir.path().join("nope.parquet"), None), Err(DatasetError::Io { .. })));
}

#[test]
fn flipped_bytes_never_panic_and_never_change_rows() {
    let dir = tempfile::tempdir().unwrap();
    let (p, _, recs) = fixture(dir.path());
    let bytes = std::fs::read(&p).unwrap();
    let q = dir.path().join("flip.parquet");
    let (mut errors, mut same) = (0, 0);
    let positions: Vec<usize> = (0..bytes.len()).step_by(7).chain(bytes.len().saturating_sub(300)..bytes.len()).collect();
    for (k, &pos) in positions.iter().enumerate() {
        let mut b = bytes.clone();
        b[pos] ^= [0x01, 0x80, 0xff, 0x10][k % 4];
        std::fs::write(&q, &b).unwrap();
        match Library::open(&q, None) {
            Err(_) => errors += 1,
            Ok(lib) => {
                // Whatever decodes must be the original rows (the checksum guards them).
                assert_eq!(lib.records, recs, "flip at {pos} silently changed rows");
                same += 1;
            }
        }
    }
    eprintln!("flips: {} positions, {errors} errors, {same} unchanged", positions.len());
    assert!(errors > positions.len() / 2, "{errors} errors, {same} unchanged");
}

#[test]
fn wrong_schema_and_content_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(6);
    let recs = records(&m, 0, 12, 8);
    let batch = record_batch(&recs).unwrap();
    let q = dir.path().join("bad.parquet");
    let ok_id = recs.iter().find(|r| r.is_ok()).unwrap().id;

    // Baseline: written raw (no checksum), the same file is valid.
    write_raw(&q, &batch, &kv(&m));
    assert_eq!(Library::open(&q, None).unwrap().records, recs);

    for col in ["id", "theta", "x0", "xs", "us", "status"] {
        write_raw(&q, &drop_column(&batch, col), &kv(&m));
        match Library::open(&q, None) {
            Err(DatasetError::MissingColumn { column }) => assert_eq!(column, col),
            other => panic!("dropping {col}: {other:?}"),
        }
    }
    // Optional columns read as null when absent.
    let mut b = batch.clone();
    for col in ["cost", "planner_time_s", "tree_nodes", "path_length", "min_clearance"] {
        b = drop_column(&b, col);
    }
    write_raw(&q, &b, &kv(&m));
    let lib = Library::open(&q, None).unwrap();
    assert!(lib.records.iter().all(|r| r.cost.is_none() && r.tree_nodes.is_none() && r.min_clearance.is_none()));

    // Wrong column type.
    let status_as_int: ArrayRef = Arc::new(Int64Array::from(vec![0i64; recs.len()]));
    write_raw(&q, &replace_column(&batch, "status", status_as_int), &kv(&m));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::ColumnType { column: "status", .. })));
    let theta_flat: ArrayRef = Arc::new(arrow_array::Float64Array::from(vec![0.0; recs.len()]));
    write_raw(&q, &replace_column(&batch, "theta", theta_flat), &kv(&m));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::ColumnType { column: "theta", .. })));

    // Negative id (int64 ids are accepted otherwise).
    let ids: Vec<i64> = recs.iter().map(|r| r.id as i64).collect();
    write_raw(&q, &replace_column(&batch, "id", Arc::new(Int64Array::from(ids.clone()))), &kv(&m));
    assert_eq!(Library::open(&q, None).unwrap().records, recs);
    let mut neg = ids.clone();
    neg[3] = -4;
    write_raw(&q, &replace_column(&batch, "id", Arc::new(Int64Array::from(neg))), &kv(&m));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::InvalidRowIndex { row: 3, .. })));
    let mut dup = ids;
    dup[3] = dup[2];
    write_raw(&q, &replace_column(&batch, "id", Arc::new(Int64Array::from(dup))), &kv(&m));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::DuplicateId { .. })));

    // Status "ok" on a failed row (xs null) and a failure status on an ok row.
    let mut st: Vec<String> = recs.iter().map(|r| r.status.clone()).collect();
    let failed_i = recs.iter().position(|r| !r.is_ok()).unwrap();
    st[failed_i] = "ok".into();
    write_raw(&q, &replace_column(&batch, "status", Arc::new(StringArray::from(st))), &kv(&m));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::InvalidRow { id, .. }) if id == recs[failed_i].id));

    // NaN in an ok row, written around the validation.
    let mut bad = recs.clone();
    let i = bad.iter().position(|r| r.id == ok_id).unwrap();
    bad[i].xs.as_mut().unwrap()[2][1] = f64::NAN;
    write_raw(&q, &record_batch(&bad).unwrap(), &kv(&m));
    let e = Library::open(&q, None).unwrap_err();
    assert!(matches!(e, DatasetError::InvalidRow { id, .. } if id == ok_id), "{e}");
    assert!(e.to_string().contains("xs[2][1] = NaN"), "{e}");

    // Wrong shape in an ok row.
    let mut bad = recs.clone();
    bad[i].us.as_mut().unwrap().pop();
    write_raw(&q, &record_batch(&bad).unwrap(), &kv(&m));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::InvalidRow { id, .. }) if id == ok_id));

    // A null inside a state vector.
    let mut xs = ListBuilder::new(ListBuilder::new(Float64Builder::new()));
    for r in &recs {
        match &r.xs {
            None => xs.append_null(),
            Some(rows) => {
                for (t, row) in rows.iter().enumerate() {
                    for (j, v) in row.iter().enumerate() {
                        if r.id == ok_id && t == 1 && j == 0 {
                            xs.values().values().append_null();
                        } else {
                            xs.values().values().append_value(*v);
                        }
                    }
                    xs.values().append(true);
                }
                xs.append(true);
            }
        }
    }
    write_raw(&q, &replace_column(&batch, "xs", Arc::new(xs.finish())), &kv(&m));
    let e = Library::open(&q, None).unwrap_err();
    assert!(e.to_string().contains("xs[1][0] is null"), "{e}");
}

#[test]
fn metadata_errors() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(6);
    let recs = records(&m, 0, 6, 9);
    let batch = record_batch(&recs).unwrap();
    let q = dir.path().join("meta.parquet");
    let edit = |key: &str, value: Option<&str>| -> Vec<(String, String)> {
        let mut kv = kv(&m);
        kv.retain(|(k, _)| k != key);
        if let Some(v) = value {
            kv.push((key.into(), v.into()));
        }
        kv
    };
    for key in memmo_datasets::meta::keys::REQUIRED {
        write_raw(&q, &batch, &edit(key, None));
        match Library::open(&q, None) {
            Err(DatasetError::MissingMetadata { key: k }) => assert_eq!(k, key),
            other => panic!("without {key}: {other:?}"),
        }
    }
    for (key, value) in [
        ("nx", "\"twelve\""),
        ("nx", "-3"),
        ("T", "1.5"),
        ("dt", "0"),
        ("dt", "\"0.01\""),
        ("ocp_params", "{broken"),
        ("ocp_params", "[1]"),
        ("generator", "\"memmo\""),
        ("seed", "-1"),
    ] {
        write_raw(&q, &batch, &edit(key, Some(value)));
        let e = Library::open(&q, None).unwrap_err();
        assert!(matches!(&e, DatasetError::BadMetadata { key: k, .. } if k == key), "{key}={value}: {e}");
    }
    write_raw(&q, &batch, &edit("memmo_format", Some("\"999\"")));
    assert!(matches!(Library::open(&q, None), Err(DatasetError::UnsupportedVersion { .. })));
    // A metadata value that contradicts the rows: nx changed.
    write_raw(&q, &batch, &edit("nx", Some("13")));
    let e = Library::open(&q, None).unwrap_err();
    assert!(e.to_string().contains("x0 has length 12, expected nx = 13"), "{e}");
    // A changed checksum.
    let mut kv2 = kv(&m);
    kv2.push(("memmo_checksum".into(), "\"fnv1a64:0000000000000000\"".into()));
    write_raw(&q, &batch, &kv2);
    assert!(matches!(Library::open(&q, None), Err(DatasetError::ChecksumMismatch { .. })));
}

/// A file written by pyarrow 26 (tests/data/pyarrow_fixture.parquet, made by
/// tests/data/make_pyarrow_fixture.py): int64 ids, default list field names, no checksum.
#[test]
fn reads_pyarrow_written_file() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pyarrow_fixture.parquet");
    let lib = Library::open(&p, Some(&Expectation { nx: Some(4), nu: Some(2), horizon: Some(5), ..Default::default() })).unwrap();
    assert_eq!(lib.meta.model, "toy-pendulum");
    assert_eq!(lib.meta.extra_json("note"), Some(serde_json::json!({"written_by": "pyarrow"})));
    assert_eq!(lib.len(), 4);
    assert_eq!(lib.n_ok(), 2);
    let r = lib.get(2).unwrap();
    assert_eq!(r.status, "ok");
    assert_eq!(r.xs.as_ref().unwrap().len(), 6);
    assert_eq!(r.xs.as_ref().unwrap()[5], vec![2.0 + 5.0, 1.0, 2.0, 3.0]);
    assert_eq!(r.us.as_ref().unwrap()[4], vec![4.0, -4.0]);
    assert_eq!(r.tree_nodes, Some(42));
    assert_eq!(r.cost, None);
    let f = lib.get(1).unwrap();
    assert_eq!((f.status.as_str(), f.status_kind()), ("dense_invalid:collision@37", "dense_invalid"));
    assert!(f.xs.is_none() && f.us.is_none());
}

/// Timing at the thesis scale (1000 wb22 tasks): `cargo test --release -p memmo-datasets
/// --test format -- --ignored --nocapture`.
#[test]
#[ignore]
fn wb22_scale_timing() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = LibraryMeta::new("talos-wb22", 57, 22, 3);
    m.horizon = 100;
    let recs = records(&m, 0, 1000, 1);
    let p = dir.path().join("wb22.parquet");
    let t0 = std::time::Instant::now();
    let s = write_library(&p, &m, &recs).unwrap();
    let tw = t0.elapsed();
    let size = std::fs::metadata(&p).unwrap().len();
    let t0 = std::time::Instant::now();
    let lib = Library::open(&p, None).unwrap();
    let tr = t0.elapsed();
    let t0 = std::time::Instant::now();
    let idx = lib.index(None).unwrap();
    let tb = t0.elapsed();
    eprintln!(
        "wb22 x1000 ({} ok): write {:.3} s, {:.1} MB, open+validate {:.3} s, index build {:.1} us ({} keys)",
        s.rows_ok,
        tw.as_secs_f64(),
        size as f64 / 1e6,
        tr.as_secs_f64(),
        tb.as_secs_f64() * 1e6,
        idx.len()
    );
}
