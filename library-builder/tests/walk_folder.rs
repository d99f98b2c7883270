//! The walking-library builder follows the reaching builder's run-folder rules: a folder held by
//! another builder is refused at once naming its pid; a shard folder holding the output, or a
//! non-empty folder that is not a run folder, is refused; nothing is solved or deleted then.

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
    let mut f = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(dir.join("builder.lock")).unwrap();
    // SAFETY: flock on a descriptor owned by `f`, alive for the test.
    assert_eq!(unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) }, 0);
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
    assert!(matches!(build_walk_library(&o), Err(BuildError::InvalidArgument(m)) if m.contains("holds the output")));
    let foreign = t.path().join("mine");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("data.parquet"), b"not the builder's").unwrap();
    o.shard_dir = Some(foreign.clone());
    assert!(matches!(build_walk_library(&o), Err(BuildError::InvalidArgument(m)) if m.contains("not a run folder")));
    assert_eq!(std::fs::read(foreign.join("data.parquet")).unwrap(), b"not the builder's");
}
