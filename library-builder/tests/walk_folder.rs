//! The walking-library builder follows the reaching builder's run-folder rules: a folder held by
//! another builder is refused at once naming its pid; a shard folder holding the output, or a
//! non-empty folder that is not a run folder, is refused; nothing is solved or deleted then.
//! Its merge is checked before it replaces the output, and a merge file left by a killed merge
//! is removed by the next run (faults injected in a child builder, `memmo-builder-testkit walk`).

use memmo_library_builder::{build_walk_library, BuildError, WalkLibraryOptions};
use std::io::Write;
use std::os::fd::AsRawFd;

fn opts(out: &std::path::Path) -> WalkLibraryOptions {
    let mut o = WalkLibraryOptions::new("talos-legs14", out);
    o.n = 2;
    o.workers = 1;
    o.progress = false;
    o
}

#[test]
fn a_held_run_folder_is_refused_naming_the_holder() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("walk.parquet");
    let dir = t.path().join("walk.parquet.shards");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(dir.join(".memmo-library-builder"), "run folder\n").unwrap();
    // Another holder: a flock on the lock file (a second open file description conflicts even
    // within this process).
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(dir.join("builder.lock"))
        .unwrap();
    // SAFETY: flock on a descriptor owned by `f`, alive for the test.
    assert_eq!(
        unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) },
        0
    );
    f.write_all(b"4242\n").unwrap();
    match build_walk_library(&opts(&out)) {
        Err(BuildError::Locked(m)) => assert!(m.contains("pid 4242"), "{m}"),
        other => panic!("expected a lock error, got {other:?}"),
    }
    assert!(!out.exists() && dir.join(".memmo-library-builder").is_file());
}

#[test]
fn shard_folders_holding_the_output_or_foreign_files_are_refused() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("walk.parquet");
    let mut o = opts(&out);
    o.shard_dir = Some(t.path().to_path_buf());
    assert!(
        matches!(build_walk_library(&o), Err(BuildError::InvalidArgument(m)) if m.contains("holds the output"))
    );
    let foreign = t.path().join("mine");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("data.parquet"), b"not the builder's").unwrap();
    o.shard_dir = Some(foreign.clone());
    assert!(
        matches!(build_walk_library(&o), Err(BuildError::InvalidArgument(m)) if m.contains("not a run folder"))
    );
    assert_eq!(
        std::fs::read(foreign.join("data.parquet")).unwrap(),
        b"not the builder's"
    );
}

const KIT: &str = env!("CARGO_BIN_EXE_memmo-builder-testkit");

fn kit_walk(out: &std::path::Path, n: usize, fault: &str) -> std::process::Output {
    std::process::Command::new(KIT)
        .arg("walk")
        .arg(out)
        .arg(n.to_string())
        .env("MEMMO_BUILDER_FAULT", fault)
        .output()
        .unwrap()
}

fn killed_by_abort(o: &std::process::Output) -> bool {
    use std::os::unix::process::ExitStatusExt;
    o.status.signal() == Some(6)
}

#[test]
fn a_merged_walk_library_that_fails_its_check_leaves_the_output_as_it_was() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("walk.parquet");
    let s = build_walk_library(&opts(&out)).unwrap();
    assert_eq!(s.n, 2);
    let before = std::fs::read(&out).unwrap();
    // a rebuild whose merge goes wrong (a row lost before the check)
    let o = kit_walk(&out, 2, "merge-corrupt");
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    let line = err.trim();
    assert_eq!(line.lines().count(), 1, "one line: {line}");
    assert!(
        line.contains("failed its check") && line.contains("1 rows, expected tasks 0..2"),
        "{line}"
    );
    assert!(
        line.contains(&format!("{} is left as it was", out.display())),
        "{line}"
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the old output is intact"
    );
    assert!(!t.path().join("walk.parquet.merging").exists());
}

#[test]
fn a_killed_walk_merge_leaves_a_file_the_next_run_removes() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("walk.parquet");
    let merging = t.path().join("walk.parquet.merging");
    let o = kit_walk(&out, 2, "merge-written");
    assert!(killed_by_abort(&o), "{o:?}");
    assert!(merging.is_file() && !out.exists());
    // the next run removes it once it holds the run folder (killed right then)
    let o = kit_walk(&out, 2, "run-locked");
    assert!(killed_by_abort(&o), "{o:?}");
    assert!(!merging.exists(), "the leftover merge file is removed");
    assert!(!out.exists());
    // and a resume merges the solved shards without solving again
    let s = build_walk_library(&opts(&out)).unwrap();
    assert_eq!((s.n, s.ran), (2, 0));
    assert_eq!(
        memmo_datasets::Library::open(&out, None)
            .unwrap()
            .records
            .len(),
        2
    );
    assert!(!merging.exists() && !t.path().join("walk.parquet.shards").exists());
}
