//! The builder under faults: a second builder on a held run folder, shard folders it must
//! not own, poison records, workers that exit, kills at exact points (fault injection
//! through `MEMMO_BUILDER_FAULT` in a child builder) and a full disk. After every resume the
//! library must hold each task once, row for row bit-equal to a clean build.
//!
//! Workers are the fake planner of `memmo-builder-testkit` (records are a pure function of
//! the task). Libraries are compared by rows (every value's bits) and metadata without
//! `created_utc`: the Parquet bytes differ only by that timestamp, so they cannot be equal.

use memmo_datasets::{Library, TrajectoryRecord};
use memmo_dynamics::RobotFiles;
use memmo_library_builder::codec::encode;
use memmo_library_builder::{build, BuildError, BuildOptions, BuildSummary, TaskResult};
use memmo_planner::CollisionGeometry;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const KIT: &str = env!("CARGO_BIN_EXE_memmo-builder-testkit");

/// The options `memmo-builder-testkit build` uses (seed 11), for in-process builds.
fn opts(out: &Path, mode: &str, n: usize, workers: usize, shard_rows: usize) -> BuildOptions {
    let mut o = BuildOptions::new("talos-arm6", out, KIT);
    o.worker_module = mode.into();
    o.n = n;
    o.workers = workers;
    o.shard_rows = shard_rows;
    o.seed = 11;
    o.progress = false;
    o.print_summary = false;
    o.robot_files = Some(RobotFiles::find_talos().expect("robot data (scripts/setup)"));
    o.optimize = false; // the fake plans are no reaching motions (see `optimize` tests)
    o
}

/// A child builder, optionally with a fault injected.
fn kit_build(
    out: &Path,
    n: usize,
    workers: usize,
    shard_rows: usize,
    mode: &str,
    fault: Option<&str>,
) -> Output {
    let mut c = Command::new(KIT);
    let args = [
        out.display().to_string(),
        n.to_string(),
        workers.to_string(),
        shard_rows.to_string(),
        mode.to_string(),
    ];
    c.arg("build").args(&args);
    c.env_remove("MEMMO_BUILDER_FAULT");
    if let Some(f) = fault {
        c.env("MEMMO_BUILDER_FAULT", f);
    }
    c.output().expect("run memmo-builder-testkit")
}

fn killed_by_abort(o: &Output) -> bool {
    use std::os::unix::process::ExitStatusExt;
    o.status.signal() == Some(6)
}

/// Every row's bytes (the worker frame encoding: ids, shapes and the bits of every value).
fn row_bytes(path: &Path) -> Vec<Vec<u8>> {
    let lib = Library::open(path, None).expect("open library");
    lib.records.iter().map(bits).collect()
}

fn bits(r: &TrajectoryRecord) -> Vec<u8> {
    encode(&TaskResult {
        record: r.clone(),
        t_task: 0.0,
        rng_exact: false,
        base_residual: 0.0,
    })
}

fn meta_without_time(path: &Path) -> Vec<(String, String)> {
    let m = Library::read_meta(path).expect("metadata");
    m.to_key_values()
        .into_iter()
        .filter(|(k, _)| k != "created_utc")
        .collect()
}

/// A clean build of the same run (n tasks), for comparison.
fn clean(dir: &Path, n: usize) -> PathBuf {
    let out = dir.join("clean.parquet");
    build(opts(&out, "fake", n, 2, 4)).expect("clean build");
    out
}

/// `a` holds `n` successful trajectories, tasks 0.. once each ending with the n-th success,
/// row for row and metadata as `b`.
fn assert_same_library(a: &Path, b: &Path, n: usize) {
    let (ra, rb) = (row_bytes(a), row_bytes(b));
    let lib = Library::open(a, None).unwrap();
    assert_eq!(lib.n_ok(), n);
    assert!(lib
        .records
        .iter()
        .enumerate()
        .all(|(i, r)| r.id == i as u64));
    assert!(
        lib.records.last().unwrap().is_ok(),
        "the library ends with its n-th success"
    );
    assert!(ra == rb, "rows differ from the clean build");
    assert_eq!(meta_without_time(a), meta_without_time(b));
}

/// Resumes in-process keeping the shards, and checks no task is in two shards and none of
/// the library's is missing.
fn resume_and_check(out: &Path, n: usize) -> BuildSummary {
    let mut o = opts(out, "fake", n, 2, 4);
    o.keep_shards = true;
    let s = build(o).expect("resume");
    assert_eq!(s.resumed + s.ran, s.attempts, "{s:?}");
    assert_eq!(s.ok, n, "{s:?}");
    let dir = memmo_library_builder::build::default_shard_dir(out);
    let mut ids: Vec<u64> = Vec::new();
    for p in memmo_datasets::list_shard_files(&dir).unwrap() {
        ids.extend(
            Library::open(&p, None)
                .unwrap()
                .records
                .iter()
                .map(|r| r.id),
        );
    }
    ids.sort();
    let k = ids.len();
    ids.dedup();
    assert_eq!(ids.len(), k, "a task in two shards");
    // tasks past the library's last row may be in shards (planned in parallel), not in it
    assert!(
        (0..s.attempts as u64).all(|i| ids.binary_search(&i).is_ok()),
        "a task lost"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    s
}

#[test]
fn kill_between_shard_rename_and_journal_truncation_loses_and_duplicates_nothing() {
    let t = tempfile::tempdir().unwrap();
    let n = 13;
    let out = t.path().join("lib.parquet");
    let o = kit_build(&out, n, 2, 4, "fake", Some("shard-renamed:2"));
    assert!(killed_by_abort(&o), "{o:?}");
    let dir = t.path().join("lib.parquet.shards");
    assert_eq!(memmo_datasets::list_shard_files(&dir).unwrap().len(), 2);
    assert!(
        std::fs::metadata(dir.join("journal.bin")).unwrap().len() > 0,
        "the journal still holds the shard's rows"
    );
    assert!(!out.exists());
    let s = resume_and_check(&out, n);
    assert!(s.resumed >= 8, "{s:?}");
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn kill_during_the_merge_keeps_the_run() {
    let t = tempfile::tempdir().unwrap();
    let n = 9;
    let out = t.path().join("lib.parquet");
    let o = kit_build(&out, n, 2, 4, "fake", Some("merge-written"));
    assert!(killed_by_abort(&o), "{o:?}");
    assert!(
        !out.exists(),
        "the output is only renamed into place once checked"
    );
    let merging = t.path().join("lib.parquet.merging");
    assert!(merging.is_file());
    // the next run removes the killed merge's file as soon as it holds the run folder (here
    // it is killed right then, before it could merge and rename a file of its own)
    let o = kit_build(&out, n, 2, 4, "fake", Some("run-locked"));
    assert!(killed_by_abort(&o), "{o:?}");
    assert!(!merging.exists(), "the leftover merge file is removed");
    assert!(!out.exists());
    let s = resume_and_check(&out, n);
    assert_eq!((s.ran, s.resumed), (0, s.attempts));
    assert!(!t.path().join("lib.parquet.merging").exists());
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn kill_after_the_output_is_replaced_resumes_to_the_same_library() {
    let t = tempfile::tempdir().unwrap();
    let n = 9;
    let out = t.path().join("lib.parquet");
    let o = kit_build(&out, n, 2, 4, "fake", Some("output-renamed"));
    assert!(killed_by_abort(&o), "{o:?}");
    assert!(out.is_file() && t.path().join("lib.parquet.shards").is_dir());
    let s = build(opts(&out, "fake", n, 2, 4)).expect("resume");
    assert_eq!(s.ran, 0);
    assert!(!t.path().join("lib.parquet.shards").exists());
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn disk_full_on_the_journal_or_a_shard_loses_nothing() {
    for fault in ["enospc-journal:6", "enospc-shard:2"] {
        let t = tempfile::tempdir().unwrap();
        let n = 14;
        let out = t.path().join("lib.parquet");
        let o = kit_build(&out, n, 2, 4, "fake", Some(fault));
        assert!(!o.status.success(), "{fault}: {o:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("os error 28"), "{fault}: {err}");
        assert!(!out.exists());
        resume_and_check(&out, n);
        assert_same_library(&out, &clean(t.path(), n), n);
    }
}

/// A real full disk: a small tmpfs, grown after the failure. Needs the right to mount
/// (root with CAP_SYS_ADMIN); elsewhere the injected ENOSPC above stands for it.
#[test]
fn a_real_full_tmpfs_then_more_space_resumes_to_the_clean_library() {
    let t = tempfile::tempdir().unwrap();
    let fs = t.path().join("fs");
    std::fs::create_dir(&fs).unwrap();
    let mounted = Command::new("mount")
        .args([
            "-t",
            "tmpfs",
            "-o",
            "size=192k",
            "tmpfs",
            &fs.display().to_string(),
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !mounted {
        eprintln!("not run: cannot mount a tmpfs here (needs CAP_SYS_ADMIN); the injected ENOSPC test covers the write sites");
        return;
    }
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _guard = Unmount(fs.clone());
    let n = 40;
    let out = fs.join("lib.parquet");
    let e = build(opts(&out, "fake", n, 2, 4)).expect_err("the disk is too small");
    assert!(
        e.to_string().contains("No space left") || e.to_string().contains("os error 28"),
        "{e}"
    );
    let grown = Command::new("mount")
        .args(["-o", "remount,size=64m", &fs.display().to_string()])
        .status()
        .unwrap();
    assert!(grown.success());
    resume_and_check(&out, n);
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn a_second_builder_fails_at_once_naming_the_holder() {
    let t = tempfile::tempdir().unwrap();
    let n = 6;
    let out = t.path().join("lib.parquet");
    // a builder whose workers never answer: it holds the run folder until killed
    let mut child = Command::new(KIT)
        .arg("build")
        .args([
            out.display().to_string(),
            n.to_string(),
            "1".into(),
            "4".into(),
            "hang".into(),
        ])
        .env_remove("MEMMO_BUILDER_FAULT")
        .spawn()
        .unwrap();
    let lock = t.path().join("lib.parquet.shards/builder.lock");
    let pid = child.id().to_string();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let run = t.path().join("lib.parquet.shards/run.json");
    let held = || {
        std::fs::read_to_string(&lock).is_ok_and(|s| s.trim() == pid)
            && std::fs::read_to_string(&run)
                .is_ok_and(|s| serde_json::from_str::<serde_json::Value>(&s).is_ok())
    };
    while !held() {
        assert!(
            std::time::Instant::now() < deadline,
            "the child builder never took the lock"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let run_json = std::fs::read(t.path().join("lib.parquet.shards/run.json")).unwrap();
    match build(opts(&out, "fake", n, 1, 4)) {
        Err(BuildError::Locked(m)) => assert!(m.contains(&format!("pid {pid}")), "{m}"),
        other => panic!("expected a lock error, got {other:?}"),
    }
    // the holder's files are untouched
    assert_eq!(
        std::fs::read(t.path().join("lib.parquet.shards/run.json")).unwrap(),
        run_json
    );
    child.kill().unwrap();
    child.wait().unwrap();
    // the kernel released the lock with the process
    build(opts(&out, "fake", n, 1, 4)).expect("build after the holder died");
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn shard_folders_holding_the_output_or_foreign_files_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let sub = t.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    let out = sub.join("lib.parquet");
    for dir in [
        sub.clone(),
        t.path().to_path_buf(),
        sub.join("..").join("sub"),
    ] {
        let mut o = opts(&out, "fake", 4, 1, 4);
        o.shard_dir = Some(dir.clone());
        match build(o) {
            Err(BuildError::InvalidArgument(m)) => assert!(m.contains("holds the output"), "{m}"),
            other => panic!("{}: expected a refusal, got {other:?}", dir.display()),
        }
    }
    // a folder with somebody else's Parquet file: refused, the file kept
    let foreign = t.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("data.parquet"), b"not a shard").unwrap();
    let mut o = opts(&out, "fake", 4, 1, 4);
    o.shard_dir = Some(foreign.clone());
    match build(o) {
        Err(BuildError::InvalidArgument(m)) => assert!(m.contains("not a run folder"), "{m}"),
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert_eq!(
        std::fs::read(foreign.join("data.parquet")).unwrap(),
        b"not a shard"
    );
    assert!(!out.exists());
}

#[test]
fn the_builder_deletes_only_its_own_files() {
    let t = tempfile::tempdir().unwrap();
    let n = 6;
    let out = t.path().join("lib.parquet");
    let shards = t.path().join("shards");
    let mut o = opts(&out, "fake", n, 2, 4);
    o.shard_dir = Some(shards.clone());
    o.keep_shards = true;
    build(o).unwrap();
    // somebody drops a file into the (marked) run folder; a rebuild must neither take it
    // for a damaged shard nor delete it with the folder
    std::fs::write(shards.join("notes.parquet"), b"mine").unwrap();
    std::fs::remove_file(&out).unwrap();
    let mut o = opts(&out, "fake", n, 2, 4);
    o.shard_dir = Some(shards.clone());
    build(o).unwrap();
    assert_eq!(
        std::fs::read(shards.join("notes.parquet")).unwrap(),
        b"mine"
    );
    let left: Vec<_> = std::fs::read_dir(&shards)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, vec![std::ffi::OsString::from("notes.parquet")]);
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn a_poison_record_becomes_a_failed_row() {
    let t = tempfile::tempdir().unwrap();
    let n = 10;
    let out = t.path().join("lib.parquet");
    let s =
        build(opts(&out, "poison:3", n, 2, 4)).expect("a bad record is a failed row, not an error");
    assert_eq!(s.failed.get("error:invalid_record"), Some(&1), "{s:?}");
    let lib = Library::open(&out, None).unwrap();
    let bad = &lib.records[3];
    assert!(
        bad.status.starts_with("error:invalid_record:") && bad.status.contains("xs"),
        "{}",
        bad.status
    );
    assert!(bad.xs.is_none());
    let c = clean(t.path(), n);
    let (a, b) = (row_bytes(&out), row_bytes(&c));
    // the poisoned task failed: more attempts than the clean build for as many successes,
    // the same rows otherwise
    assert!(a.len() > b.len(), "{} {}", a.len(), b.len());
    for i in (0..b.len()).filter(|&i| i != 3) {
        assert!(a[i] == b[i], "row {i}");
    }
}

#[test]
fn a_poison_record_in_an_old_journal_does_not_block_the_resume() {
    let t = tempfile::tempdir().unwrap();
    let n = 10;
    let out = t.path().join("lib.parquet");
    // a killed run (shard 1 written, journal not yet truncated)...
    let o = kit_build(&out, n, 1, 4, "fake", Some("shard-renamed:1"));
    assert!(killed_by_abort(&o), "{o:?}");
    // ...whose journal also holds an unchecked bad record, as earlier versions wrote them
    let mut rec = TrajectoryRecord::ok(
        7,
        vec![0.6, 0.2, 0.0],
        vec![0.0; 12],
        vec![vec![0.0; 12]; 3],
        vec![vec![0.0; 6]; 2],
    );
    rec.cost = Some(1.0);
    let frame = encode(&TaskResult {
        record: rec,
        t_task: 0.0,
        rng_exact: true,
        base_residual: 0.0,
    });
    let journal = t.path().join("lib.parquet.shards/journal.bin");
    let mut bytes = std::fs::read(&journal).unwrap();
    bytes.extend_from_slice(&frame);
    std::fs::write(&journal, bytes).unwrap();
    build(opts(&out, "fake", n, 2, 4)).expect("resume");
    let lib = Library::open(&out, None).unwrap();
    assert!(
        lib.records[7].status.starts_with("error:invalid_record:"),
        "{}",
        lib.records[7].status
    );
    assert_eq!(lib.n_ok(), n);
    // and the next resume is not blocked either: the library is complete
    assert_eq!(build(opts(&out, "fake", n, 2, 4)).unwrap().ran, 0);
}

#[test]
fn workers_that_exit_with_tasks_left_are_replaced() {
    // each worker takes two tasks, closes its input and exits after answering them: the
    // builder's next send fails, so no task is in flight when it exits (this hung before)
    let t = tempfile::tempdir().unwrap();
    let n = 8;
    let out = t.path().join("lib.parquet");
    let s =
        build(opts(&out, "close-after-two", n, 1, 4)).expect("respawned workers finish the run");
    assert_eq!((s.ran, s.ok), (s.attempts, n));
    assert!(!s.failed.keys().any(|k| k.starts_with("error")), "{s:?}");
    assert_same_library(&out, &clean(t.path(), n), n);
}

#[test]
fn workers_that_never_work_end_the_build_with_an_error() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("lib.parquet");
    match build(opts(&out, "exit-at-once", 40, 2, 4)) {
        Err(BuildError::Worker(m)) => assert!(m.contains("keep exiting"), "{m}"),
        other => panic!("expected a worker error, got {other:?}"),
    }
    assert!(!out.exists());
}

#[test]
fn a_diverging_grid_solve_is_a_failed_cell() {
    let t = tempfile::tempdir().unwrap();
    let lib = t.path().join("lib.parquet");
    build(opts(&lib, "fake", 12, 2, 4)).unwrap();
    let g = t.path().join("grid");
    let o = Command::new(KIT)
        .arg("grid")
        .args([&lib, &g])
        .env("MEMMO_BUILDER_FAULT", "grid-diverge:0")
        .output()
        .unwrap();
    assert!(o.status.success(), "{o:?}");
    let rows = memmo_library_builder::grid::read_grid_csv(&g.join("grid.csv")).unwrap();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert_eq!(r.error.is_some(), r.target == 0, "{r:?}");
        if r.target == 0 {
            assert!(!r.converged && r.iterations == 5 && r.cost.is_nan());
            assert!(r.error.as_deref().unwrap().contains("injected divergence"));
        }
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(g.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["static"]["failed"], 1);
    assert!(
        summary["static"]["mean_cost"].is_number(),
        "failed cells stay out of the means"
    );
    assert!(!g.join("journal.csv").exists());
}

#[test]
fn a_merged_library_that_fails_its_check_leaves_the_output_as_it_was() {
    let t = tempfile::tempdir().unwrap();
    let n = 9;
    let out = t.path().join("lib.parquet");
    // whatever is at the output (here not a library, so the run does not take it for done)
    std::fs::write(&out, b"the old output").unwrap();
    let o = kit_build(&out, n, 2, 4, "fake", Some("merge-corrupt"));
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    let line = err.trim();
    assert_eq!(line.lines().count(), 1, "one line: {line}");
    assert!(
        line.contains("failed its check") && line.contains(" rows, expected tasks 0.."),
        "{line}"
    );
    assert!(
        line.contains(&format!("{} is left as it was", out.display())),
        "{line}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"the old output");
    assert!(!t.path().join("lib.parquet.merging").exists());
    // nothing planned is lost: the shards are kept and a resume merges them
    std::fs::remove_file(&out).unwrap();
    let s = resume_and_check(&out, n);
    assert_eq!(s.ran, 0);
    assert_same_library(&out, &clean(t.path(), n), n);
}

fn kit_grid(lib: &Path, out: &Path, fault: Option<&str>) -> Output {
    let mut c = Command::new(KIT);
    c.arg("grid")
        .args([lib, out])
        .env_remove("MEMMO_BUILDER_FAULT");
    if let Some(f) = fault {
        c.env("MEMMO_BUILDER_FAULT", f);
    }
    c.output().unwrap()
}

/// A grid row as text without its wall time (every other value to the bit: the CSV holds
/// each float's shortest round-trip form).
fn grid_rows(path: &Path) -> Vec<String> {
    memmo_library_builder::grid::read_grid_csv(path)
        .unwrap()
        .into_iter()
        .map(|mut r| {
            r.time_s = 0.0;
            format!("{r:?}")
        })
        .collect()
}

#[test]
fn a_panicking_grid_solve_is_a_failed_cell_and_the_grid_goes_on() {
    let t = tempfile::tempdir().unwrap();
    let lib = t.path().join("lib.parquet");
    build(opts(&lib, "fake", 12, 2, 4)).unwrap();
    let clean_dir = t.path().join("clean");
    let o = kit_grid(&lib, &clean_dir, None);
    assert!(o.status.success(), "{o:?}");
    let clean = grid_rows(&clean_dir.join("grid.csv"));
    assert_eq!(clean.len(), 4);
    assert!(clean.iter().all(|r| r.contains("error: None")), "{clean:?}");

    // every solve of target 0 panics inside its solver: failed cells, the grid goes on
    let g = t.path().join("panic");
    let o = kit_grid(&lib, &g, Some("grid-panic:0"));
    assert!(o.status.success(), "{o:?}");
    let rows = memmo_library_builder::grid::read_grid_csv(&g.join("grid.csv")).unwrap();
    assert_eq!(rows.len(), 4);
    for r in rows.iter().filter(|r| r.target == 0) {
        let why = r.error.as_deref().unwrap_or_default();
        assert!(
            why.starts_with("panicked: ")
                && why.contains(&format!("injected panic in the {} solve", r.method)),
            "{r:?}"
        );
        assert!(!r.converged && !r.success && r.iterations == 5 && r.cost.is_nan());
    }
    let panicked = grid_rows(&g.join("grid.csv"));
    assert_eq!(
        panicked[2..],
        clean[2..],
        "the other cells are those of a clean run"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(g.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        (
            summary["static"]["failed"].as_u64(),
            summary["memory"]["failed"].as_u64()
        ),
        (Some(1), Some(1))
    );

    // killed after three journalled solves (the two failed cells among them): the resume
    // keeps the failed cells from the journal and solves the last one
    let r = t.path().join("resume");
    let o = kit_grid(&lib, &r, Some("grid-panic:0,grid-abort:3"));
    assert!(killed_by_abort(&o), "{o:?}");
    let journal = grid_rows(&r.join("journal.csv"));
    assert_eq!(journal.len(), 3);
    assert!(
        journal[..2].iter().all(|r| r.contains("panicked")),
        "{journal:?}"
    );
    let journalled = memmo_library_builder::grid::read_grid_csv(&r.join("journal.csv")).unwrap();
    let o = kit_grid(&lib, &r, None);
    assert!(o.status.success(), "{o:?}");
    assert_eq!(grid_rows(&r.join("grid.csv")), panicked);
    let resumed = memmo_library_builder::grid::read_grid_csv(&r.join("grid.csv")).unwrap();
    for (a, b) in journalled.iter().zip(&resumed) {
        assert_eq!(
            a.time_s.to_bits(),
            b.time_s.to_bits(),
            "journalled cells are not redone"
        );
    }
    assert!(!r.join("journal.csv").exists());
}

// ---- issue 13 section 1: N means N trajectories ----

#[test]
fn n_counts_successful_trajectories_and_the_failures_stay_recorded() {
    let t = tempfile::tempdir().unwrap();
    let n = 10;
    let out = t.path().join("lib.parquet");
    let s = build(opts(&out, "fake", n, 2, 4)).unwrap();
    let lib = Library::open(&out, None).unwrap();
    assert_eq!((s.ok, lib.n_ok()), (n, n), "{s:?}");
    assert_eq!(s.attempts, lib.records.len());
    assert!(s.attempts > n && s.attempts <= 3 * n, "{s:?}");
    assert!(lib
        .records
        .iter()
        .enumerate()
        .all(|(i, r)| r.id == i as u64));
    assert!(
        lib.records.last().unwrap().is_ok(),
        "the last attempt is the n-th success"
    );
    // the failed attempts, each with its reason: the fake planner's every fifth task, and the
    // targets rejected before planning
    let failed: Vec<&TrajectoryRecord> = lib.records.iter().filter(|r| !r.is_ok()).collect();
    assert_eq!(failed.len(), s.attempts - n);
    for r in &failed {
        assert!(r.xs.is_none());
        assert!(
            (r.id % 5 == 4 && r.status == "goal_in_collision") || r.status.starts_with("rejected:"),
            "{} {}",
            r.id,
            r.status
        );
    }
    assert_eq!(s.ok + s.failed.values().sum::<usize>(), s.attempts, "{s:?}");
    // the metadata says what the run came to
    let m = Library::read_meta(&out).unwrap();
    assert_eq!(m.extra_json("n"), Some(serde_json::json!(n)));
    assert_eq!(m.extra_json("ok"), Some(serde_json::json!(n)));
    assert_eq!(
        m.extra_json("attempts"),
        Some(serde_json::json!(s.attempts))
    );
    assert_eq!(m.extra_json("max_attempts"), Some(serde_json::json!(3 * n)));
    // the memory holds the n trajectories only
    let mem = memmo_memory::Memory::open(&out, &memmo_memory::MemoryOptions::default()).unwrap();
    assert_eq!(mem.len(), n);
    for r in &failed {
        assert!(mem.trajectory(r.id).is_none());
    }
    // the same command again does nothing
    let again = build(opts(&out, "fake", n, 2, 4)).unwrap();
    assert_eq!((again.ran, again.ok, again.attempts), (0, n, s.attempts));
}

#[test]
fn the_same_trajectories_for_any_worker_count_and_shard_size() {
    let t = tempfile::tempdir().unwrap();
    let n = 12;
    let a = t.path().join("a.parquet");
    let b = t.path().join("b.parquet");
    build(opts(&a, "fake", n, 1, 100)).unwrap();
    build(opts(&b, "fake", n, 3, 2)).unwrap();
    assert_same_library(&a, &b, n);
}

#[test]
fn max_attempts_below_n_is_a_one_line_error() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("lib.parquet");
    let mut o = opts(&out, "fake", 6, 1, 4);
    o.max_attempts = Some(5);
    match build(o) {
        Err(BuildError::InvalidArgument(m)) => {
            assert!(
                m.contains("--max-attempts 5 is below --n 6") && !m.contains('\n'),
                "{m}"
            )
        }
        other => panic!("expected an argument error, got {other:?}"),
    }
    assert!(!out.exists() && !t.path().join("lib.parquet.shards").exists());
}

#[test]
fn exhausted_attempts_say_how_many_succeeded_and_more_attempts_resume() {
    let t = tempfile::tempdir().unwrap();
    let n = 10;
    let out = t.path().join("lib.parquet");
    let exhausted = |max: usize| {
        let mut o = opts(&out, "fake", n, 2, 4);
        o.max_attempts = Some(max);
        build(o)
    };
    let m = match exhausted(n) {
        Err(BuildError::Exhausted(m)) => m,
        other => panic!("expected the attempts to run out, got {other:?}"),
    };
    let lib = Library::open(&out, None).unwrap();
    assert_eq!(lib.records.len(), n, "every attempt is recorded");
    let k = lib.n_ok();
    assert!(k < n);
    assert!(
        m.contains(&format!("only {k} of the {n} trajectories asked for succeeded in {n} attempts (--max-attempts {n})")),
        "{m}"
    );
    assert!(!m.contains('\n'), "{m}");
    // the same command says it again without planning anything
    match exhausted(n) {
        Err(BuildError::Exhausted(again)) => assert_eq!(again, m),
        other => panic!("{other:?}"),
    }
    // more attempts go on from the kept run folder, to the library of a clean build
    let mut o = opts(&out, "fake", n, 2, 4);
    o.max_attempts = Some(4 * n);
    let s = build(o).unwrap();
    assert_eq!(s.resumed, n, "{s:?}");
    let c = t.path().join("clean.parquet");
    let mut o = opts(&c, "fake", n, 2, 4);
    o.max_attempts = Some(4 * n);
    build(o).unwrap();
    assert_same_library(&out, &c, n);
}

/// Distance of a target (base frame) to the pole axis at (0.6, 0.3).
fn pole_distance(theta: &[f64]) -> f64 {
    ((theta[0] - 0.6).powi(2) + (theta[1] - 0.3).powi(2)).sqrt()
}

#[test]
fn targets_inside_the_pole_are_rejected_before_planning_and_counted() {
    let t = tempfile::tempdir().unwrap();
    let n = 6;
    let out = t.path().join("lib.parquet");
    // a box around the pole: many targets put the hand (and its forearm capsule) in it; the
    // capsule model, whose forearm capsule makes the rejected region 8 cm wide (the mesh
    // model's test is the next one)
    let mut o = opts(&out, "fake", n, 2, 4);
    o.collision = CollisionGeometry::Capsules;
    o.targets = memmo_library_builder::Targets::Uniform {
        lo: [0.5, 0.2, -0.1],
        hi: [0.7, 0.4, 0.1],
    };
    let s = build(o).unwrap();
    let lib = Library::open(&out, None).unwrap();
    let rejected: Vec<&TrajectoryRecord> = lib
        .records
        .iter()
        .filter(|r| r.status.starts_with("rejected:"))
        .collect();
    assert!(!rejected.is_empty(), "{s:?}");
    assert_eq!(s.rejected, rejected.len());
    assert_eq!(
        s.failed.get("rejected:inside_pole"),
        Some(&rejected.len()),
        "{s:?}"
    );
    // the forearm capsule (radius 0.05) ends at the hand: within 0.02 + 0.05 + 0.01 m of the
    // axis no configuration is valid; the planner's answers for the others are kept
    for r in &lib.records {
        let d = pole_distance(&r.theta);
        if r.status == "rejected:inside_pole" {
            assert!(d < 0.08 + 0.03, "{} at {d}", r.id);
            assert!(r.xs.is_none() && r.planner_time_s.is_none());
        } else {
            assert!(d >= 0.08 - 1e-9, "{} at {d} was planned", r.id);
        }
    }
    let m = Library::read_meta(&out).unwrap();
    assert_eq!(
        m.extra_json("rejected"),
        Some(serde_json::json!({"inside_pole": rejected.len()}))
    );
    assert_eq!(lib.n_ok(), n);
}

#[test]
fn with_the_mesh_model_the_rejected_targets_are_those_the_hand_meshes_prove_in_collision() {
    use memmo_library_builder::region::ReachRegion;
    use memmo_planner::{Problem, ProblemOptions};
    use rand::{Rng, SeedableRng};
    let files = RobotFiles::find_talos().expect("robot data (scripts/setup)");
    let preset = memmo_dynamics::Preset::TalosArm6;
    let mut po = ProblemOptions::for_preset(preset);
    assert_eq!(
        po.collision.geometry,
        CollisionGeometry::Meshes,
        "meshes are the default"
    );
    // many IK seeds: a rejected target must have no collision-free goal at all
    po.goal_tries = 200;
    let problem = Problem::new(preset, Some(&files), po).unwrap();
    let region = ReachRegion::new(&problem);
    let clear = region
        .pole_clearance()
        .expect("the hand's meshes bound the pole test");
    eprintln!("mesh model: targets within {clear:.4} m of the pole's axis are rejected");
    assert!(clear > 0.03 && clear < 0.08, "{clear}");
    let mut ws = problem.workspace();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut n_rejected = 0;
    for k in 0..40 {
        // targets on both sides of the bound, at heights across the box
        let (r, a) = (
            rng.random_range(0.0..1.3 * clear),
            rng.random_range(0.0..std::f64::consts::TAU),
        );
        let theta = [
            0.6 + r * a.cos(),
            0.3 + r * a.sin(),
            rng.random_range(-0.2..0.2),
        ];
        let why = region.reject(&memmo_library_builder::Task {
            target: theta,
            pole: None,
        });
        assert_eq!(why.is_some(), r < clear - 1e-9, "task {k} at {r}: {why:?}");
        if why.is_some() {
            n_rejected += 1;
            // sound: no configuration that puts the hand there is collision-free
            let (goals, reason) = problem
                .goals(&mut ws, &problem.target_world(&theta), &mut rng)
                .unwrap();
            assert!(
                goals.is_empty(),
                "rejected target {theta:?} ({r} m from the axis) has a valid goal"
            );
            assert!(reason.is_some());
        }
    }
    assert!(n_rejected > 10, "{n_rejected}");
}

#[test]
fn targets_inside_the_fixed_body_are_rejected_before_planning() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("lib.parquet");
    // a box in the pelvis (the base frame's origin), which no joint of talos-arm6 moves; the
    // capsule model (Coal sees no collision for a mesh inside another, so the mesh model
    // leaves such targets to the planner's goal checks)
    let mut o = opts(&out, "fake", 2, 1, 4);
    o.collision = CollisionGeometry::Capsules;
    o.targets = memmo_library_builder::Targets::Uniform {
        lo: [-0.02, -0.02, -0.02],
        hi: [0.02, 0.02, 0.02],
    };
    o.max_attempts = Some(5);
    match build(o) {
        Err(BuildError::Exhausted(m)) => assert!(m.contains("only 0 of the 2"), "{m}"),
        other => panic!("expected every target rejected, got {other:?}"),
    }
    let lib = Library::open(&out, None).unwrap();
    assert_eq!(lib.records.len(), 5);
    assert!(lib
        .records
        .iter()
        .all(|r| r.status == "rejected:inside_body"));
    let m = Library::read_meta(&out).unwrap();
    assert_eq!(
        m.extra_json("rejected"),
        Some(serde_json::json!({"inside_body": 5}))
    );
}

/// Rows without the optimisation's wall time (the one value that differs between two runs).
fn rows_without_opt_time(path: &Path) -> Vec<Vec<u8>> {
    let lib = Library::open(path, None).expect("open library");
    lib.records
        .iter()
        .map(|r| {
            let mut r = r.clone();
            if let Some(o) = r.optimization.as_mut() {
                o.time_s = None;
            }
            bits(&r)
        })
        .collect()
}

/// `--optimize` is done when a shard is written, from the plans the journal holds: a builder
/// killed between a shard's rename and the journal's truncation resumes to the rows of a clean
/// optimised build (each row's optimisation a function of the row), and every successful row
/// carries an optimisation.
#[test]
fn an_optimised_build_killed_and_resumed_equals_a_clean_one() {
    let t = tempfile::tempdir().unwrap();
    let n = 9;
    let optimised = |out: &Path| {
        let mut o = opts(out, "fake", n, 2, 4);
        o.optimize = true;
        o.optimize_max_iter = 3;
        o
    };
    let clean = t.path().join("clean.parquet");
    let s = build(optimised(&clean)).expect("clean optimised build");
    assert_eq!(
        s.optimized + s.optimization_failed.values().sum::<usize>(),
        s.ok,
        "{s:?}"
    );
    let lib = Library::open(&clean, None).unwrap();
    assert!(lib
        .records
        .iter()
        .all(|r| r.is_ok() == r.optimization.is_some()));
    assert!(
        lib.meta
            .extra
            .get("optimization")
            .is_some_and(|v| v.contains("\"max_iter\":3")),
        "{:?}",
        lib.meta.extra
    );
    let out = t.path().join("lib.parquet");
    let mut c = Command::new(KIT);
    c.arg("build")
        .arg(&out)
        .args(["9", "2", "4", "fake"])
        .env("MEMMO_BUILDER_FAULT", "shard-renamed:2")
        .env("MEMMO_TESTKIT_OPT_ITERS", "3");
    let o = c.output().expect("run memmo-builder-testkit");
    assert!(killed_by_abort(&o), "{o:?}");
    let s = build(optimised(&out)).expect("resume");
    assert!(s.resumed >= 8 && s.ok == n, "{s:?}");
    assert!(
        rows_without_opt_time(&out) == rows_without_opt_time(&clean),
        "rows differ from the clean optimised build"
    );
    // a run folder of the other option is another run: refused, not mixed
    let plain = t.path().join("plain.parquet");
    let mut c = Command::new(KIT);
    c.arg("build")
        .arg(&plain)
        .args(["9", "2", "4", "fake"])
        .env("MEMMO_BUILDER_FAULT", "shard-renamed:1");
    assert!(killed_by_abort(&c.output().unwrap()));
    let e = build(optimised(&plain)).unwrap_err().to_string();
    assert!(e.contains("another run") || e.contains("differ"), "{e}");
}
