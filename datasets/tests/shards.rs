//! Resumable sharded generation: killed workers, corrupt shards, merge.

mod common;

use std::path::PathBuf;

use common::{meta, records};
use memmo_datasets::{
    completed_ids, list_shard_files, merge_shard_dir, merge_shards, scan_shard_dir, shard_path, temporary_path, write_library, DatasetError, Expectation,
    Library, LibraryMeta, LibraryWriter,
};

/// Tasks 0..40 in shards of 8, as 5 chunks.
fn write_shards(dir: &std::path::Path, m: &LibraryMeta) -> Vec<PathBuf> {
    let all = records(m, 0, 40, 21);
    all.chunks(8)
        .enumerate()
        .map(|(k, chunk)| {
            let p = shard_path(dir, k as u64);
            // Workers finish chunks in any order; rows inside a chunk may be unsorted.
            let mut rows = chunk.to_vec();
            rows.reverse();
            write_library(&p, m, &rows).unwrap();
            p
        })
        .collect()
}

#[test]
fn resume_after_a_kill() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(6);
    let paths = write_shards(dir.path(), &m);
    assert_eq!(paths[3].file_name().unwrap(), "shard-000003.parquet");

    // A worker killed while writing shard 5 leaves its temporary file; shard 2 was truncated
    // (e.g. copied by a tool that died) and shard 4 has garbage in it.
    {
        let mut w = LibraryWriter::create(shard_path(dir.path(), 5), &m).unwrap();
        w.write(&records(&m, 40, 8, 22)).unwrap();
        std::mem::forget(w); // as a kill: no finish, no cleanup
    }
    assert!(temporary_path(&shard_path(dir.path(), 5)).exists());
    let bytes = std::fs::read(&paths[2]).unwrap();
    std::fs::write(&paths[2], &bytes[..bytes.len() / 2]).unwrap();
    let mut bytes = std::fs::read(&paths[4]).unwrap();
    let n = bytes.len();
    for b in &mut bytes[n / 3..n / 3 + 64] {
        *b ^= 0x5a;
    }
    std::fs::write(&paths[4], &bytes).unwrap();
    std::fs::write(dir.path().join("notes.txt"), "ignored").unwrap();

    let scan = scan_shard_dir(dir.path(), Some(&Expectation::matching(&m)), false).unwrap();
    assert_eq!(scan.shards.len(), 3);
    assert_eq!(scan.corrupt.len(), 3, "{:?}", scan.corrupt);
    assert!(scan.removed.is_empty());
    let done = scan.done_ids();
    let expect: Vec<u64> = (0..16).chain(24..32).collect();
    assert_eq!(done.iter().copied().collect::<Vec<_>>(), expect);
    assert_eq!(list_shard_files(dir.path()).unwrap().len(), 6, "nothing removed yet");

    // The resume call removes the damaged files.
    let done = completed_ids(dir.path(), Some(&Expectation::matching(&m))).unwrap();
    assert_eq!(done.len(), 24);
    assert_eq!(list_shard_files(dir.path()).unwrap().len(), 3);

    // Redo the missing tasks as new shards, then merge.
    let all = records(&m, 0, 40, 21);
    let missing: Vec<_> = all.iter().filter(|r| !done.contains(&r.id)).cloned().collect();
    assert_eq!(missing.len(), 16);
    write_library(shard_path(dir.path(), 10), &m, &missing[..5]).unwrap();
    write_library(shard_path(dir.path(), 11), &m, &missing[5..]).unwrap();
    let out = dir.path().join("final/library.parquet");
    let report = merge_shard_dir(dir.path(), &out, None).unwrap();
    assert_eq!((report.shards, report.duplicates_dropped, report.summary.rows), (5, 0, 40));
    let lib = Library::open(&out, Some(&Expectation::matching(&m))).unwrap();
    assert_eq!(lib.records, all, "merged library is sorted by id and complete");
    assert_eq!(lib.meta.extra, m.extra);
    assert_eq!(lib.meta.model_hash, m.model_hash);
}

#[test]
fn merge_checks_consistency_and_duplicates() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(6);
    let paths = write_shards(dir.path(), &m);
    let out = dir.path().join("out.parquet");

    // Another seed in one shard: a metadata conflict, reported, never deleted.
    let mut other = m.clone();
    other.seed = 99;
    let odd = dir.path().join("shard-000009.parquet");
    write_library(&odd, &other, &records(&other, 100, 3, 1)).unwrap();
    let mut with_odd = paths.clone();
    with_odd.push(odd.clone());
    match merge_shards(&with_odd, &out, None) {
        Err(DatasetError::ShardMismatch { key, .. }) => assert_eq!(key, "seed"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(scan_shard_dir(dir.path(), None, true), Err(DatasetError::ShardMismatch { .. })));
    assert!(odd.exists());
    // Another model: a mismatch against the expectation.
    assert!(matches!(merge_shards(&paths, &out, Some(&LibraryMeta { nu: 7, ..m.clone() })), Err(DatasetError::Mismatch { field: "nu", .. })));
    std::fs::remove_file(&odd).unwrap();
    assert!(!out.exists());

    // Identical duplicates are dropped; differing ones are an error.
    let all = records(&m, 0, 40, 21);
    let dup = dir.path().join("shard-000020.parquet");
    write_library(&dup, &m, &all[3..6]).unwrap();
    let mut with_dup = paths.clone();
    with_dup.push(dup.clone());
    let r = merge_shards(&with_dup, &out, None).unwrap();
    assert_eq!((r.duplicates_dropped, r.summary.rows), (3, 40));
    let mut changed = all[3..6].to_vec();
    changed[1].planner_time_s = Some(123.0);
    write_library(&dup, &m, &changed).unwrap();
    assert!(matches!(merge_shards(&with_dup, &out, None), Err(DatasetError::DuplicateId { id: 4, .. })));

    // Extras that differ between shards are dropped unless the target metadata is given.
    let mut m2 = m.clone();
    m2.extra.insert("worker".into(), "1".into());
    write_library(&dup, &m2, &records(&m, 40, 2, 3)).unwrap();
    let r = merge_shards(&with_dup, &out, None).unwrap();
    assert_eq!(r.dropped_extra_keys, vec!["worker".to_string()]);
    let mut target = m.clone();
    target.extra.insert("n_ok".into(), "30".into());
    let r = merge_shards(&with_dup, &out, Some(&target)).unwrap();
    assert!(r.dropped_extra_keys.is_empty());
    assert_eq!(Library::open(&out, None).unwrap().meta, target);

    // Edge cases: nothing to merge.
    assert!(matches!(merge_shards(&[], &out, None), Err(DatasetError::InvalidArgument(_))));
    let r = merge_shards(&[], &out, Some(&m)).unwrap();
    assert_eq!(r.summary.rows, 0);
    assert!(scan_shard_dir(dir.path().join("missing"), None, true).unwrap().shards.is_empty());
}
