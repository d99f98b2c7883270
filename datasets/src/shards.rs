//! Shards for resumable, parallel library generation.
//!
//! Workers each write small libraries ("shards", e.g. one per chunk of tasks) with
//! [`crate::LibraryWriter`] into one folder, under [`shard_path`] names. Each shard is
//! renamed into place only when complete, so a killed worker leaves at most a
//! `*.parquet.tmp` file. On restart, [`scan_shard_dir`] lists the task ids already done,
//! ignoring (and optionally deleting) unfinished or corrupt shards, so only the missing tasks
//! are run again; [`merge_shards`] then writes the final library sorted by id.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result};
use crate::meta::{keys, now_utc, Expectation, LibraryMeta};
use crate::reader::Library;
use crate::record::TrajectoryRecord;
use crate::writer::{LibraryWriter, WriteSummary, DEFAULT_ROW_GROUP_ROWS};

/// The path of shard number `index` in `dir`: `dir/shard-000042.parquet`.
pub fn shard_path(dir: impl AsRef<Path>, index: u64) -> PathBuf {
    dir.as_ref().join(format!("shard-{index:06}.parquet"))
}

/// A complete, valid shard.
#[derive(Clone, Debug)]
pub struct ShardInfo {
    /// Its path.
    pub path: PathBuf,
    /// Its metadata.
    pub meta: LibraryMeta,
    /// The task ids it holds, in file order.
    pub ids: Vec<u64>,
    /// How many of them succeeded.
    pub n_ok: usize,
}

/// The result of scanning shard files.
#[derive(Debug, Default)]
pub struct ShardScan {
    /// The valid shards, in path order.
    pub shards: Vec<ShardInfo>,
    /// Unfinished (`*.parquet.tmp`) or unreadable/invalid shards, with the reason.
    pub corrupt: Vec<(PathBuf, DatasetError)>,
    /// The corrupt files that were deleted.
    pub removed: Vec<PathBuf>,
}

impl ShardScan {
    /// The task ids held by the valid shards.
    pub fn done_ids(&self) -> BTreeSet<u64> {
        self.shards.iter().flat_map(|s| s.ids.iter().copied()).collect()
    }

    /// Paths of the valid shards.
    pub fn paths(&self) -> Vec<PathBuf> {
        self.shards.iter().map(|s| s.path.clone()).collect()
    }
}

/// The metadata keys that every shard of one library must agree on (all required keys but
/// `created_utc`), with their encoded values.
fn consistency_values(meta: &LibraryMeta) -> BTreeMap<String, String> {
    meta.to_key_values().into_iter().filter(|(k, _)| keys::REQUIRED.contains(&k.as_str()) && k != keys::CREATED_UTC).collect()
}

fn check_consistent(path: &Path, reference: &LibraryMeta, meta: &LibraryMeta) -> Result<()> {
    let want = consistency_values(reference);
    let have = consistency_values(meta);
    for (k, w) in &want {
        let h = have.get(k).cloned().unwrap_or_default();
        if &h != w {
            return Err(DatasetError::ShardMismatch { path: path.to_path_buf(), key: k.clone(), expected: w.clone(), found: h });
        }
    }
    Ok(())
}

/// Errors that mean "this shard is damaged or unfinished" rather than "this shard belongs
/// to another library" or "the system failed".
fn is_damage(e: &DatasetError) -> bool {
    !matches!(e, DatasetError::Io { .. } | DatasetError::Mismatch { .. } | DatasetError::ShardMismatch { .. })
}

/// Opens every shard in `paths` (fully: schema, rows and checksum are validated). Damaged
/// shards (truncated, corrupt, invalid rows, `*.tmp` leftovers) go to
/// [`ShardScan::corrupt`] and are deleted when `remove_corrupt` is set; they never make the
/// scan fail. A shard that does not match `expected`, or whose metadata disagrees with the
/// first valid shard (besides `created_utc` and extras), or an I/O error, is an error: such
/// files are never deleted.
pub fn scan_shards(paths: &[PathBuf], expected: Option<&Expectation>, remove_corrupt: bool) -> Result<ShardScan> {
    let mut scan = ShardScan::default();
    let mut paths = paths.to_vec();
    paths.sort();
    for path in paths {
        let is_tmp = path.extension().is_some_and(|e| e == "tmp");
        let opened = if is_tmp { Err(DatasetError::corrupt(&path, "unfinished shard (temporary file)")) } else { Library::open(&path, expected) };
        match opened {
            Ok(lib) => {
                if let Some(first) = scan.shards.first() {
                    check_consistent(&path, &first.meta, &lib.meta)?;
                }
                let n_ok = lib.n_ok();
                scan.shards.push(ShardInfo { path, ids: lib.records.iter().map(|r| r.id).collect(), meta: lib.meta, n_ok });
            }
            Err(e) if is_damage(&e) => {
                if remove_corrupt {
                    match std::fs::remove_file(&path) {
                        Ok(()) => scan.removed.push(path.clone()),
                        Err(err) if err.kind() == std::io::ErrorKind::NotFound => {}
                        Err(err) => return Err(DatasetError::io(&path, err)),
                    }
                }
                scan.corrupt.push((path, e));
            }
            Err(e) => return Err(e),
        }
    }
    Ok(scan)
}

/// The shard files of a folder: every `*.parquet` and `*.parquet.tmp` file directly in
/// `dir`, sorted. A missing folder has no shards.
pub fn list_shard_files(dir: impl AsRef<Path>) -> Result<Vec<PathBuf>> {
    let dir = dir.as_ref();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(DatasetError::io(dir, e)),
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_file() && (name.ends_with(".parquet") || name.ends_with(".parquet.tmp")) {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// [`scan_shards`] over [`list_shard_files`] of `dir`.
pub fn scan_shard_dir(dir: impl AsRef<Path>, expected: Option<&Expectation>, remove_corrupt: bool) -> Result<ShardScan> {
    scan_shards(&list_shard_files(dir)?, expected, remove_corrupt)
}

/// The task ids already done in the shard folder `dir`, deleting damaged shards (the call
/// to make before resuming a generation).
pub fn completed_ids(dir: impl AsRef<Path>, expected: Option<&Expectation>) -> Result<BTreeSet<u64>> {
    Ok(scan_shard_dir(dir, expected, true)?.done_ids())
}

/// What [`merge_shards`] did.
#[derive(Clone, Debug)]
pub struct MergeReport {
    /// The written file.
    pub summary: WriteSummary,
    /// Shards merged.
    pub shards: usize,
    /// Identical duplicate rows dropped (the same task id with the same content in two
    /// shards).
    pub duplicates_dropped: usize,
    /// Extra metadata keys dropped because the shards disagree on them (only when no target
    /// metadata is given).
    pub dropped_extra_keys: Vec<String>,
}

/// Merges complete shards into one library at `out`, sorted by id (written atomically).
///
/// Every shard is fully validated and must agree with the others, and with `meta` when
/// given, on every required metadata key except `created_utc`. The output metadata is
/// `meta` if given; otherwise the first shard's, with `created_utc` set to now and only the
/// extra keys on which all shards agree. A task id present in two shards with identical
/// rows is kept once; with different rows it is an error. Damaged shards are errors here:
/// scan first ([`scan_shard_dir`]) to exclude them.
pub fn merge_shards(paths: &[PathBuf], out: impl AsRef<Path>, meta: Option<&LibraryMeta>) -> Result<MergeReport> {
    if paths.is_empty() && meta.is_none() {
        return Err(DatasetError::InvalidArgument("no shards to merge and no metadata given".into()));
    }
    let expected = meta.map(Expectation::matching);
    let mut reference: Option<LibraryMeta> = meta.cloned();
    let mut extras: Option<BTreeMap<String, String>> = None;
    let mut dropped: BTreeSet<String> = BTreeSet::new();
    let mut rows: Vec<(TrajectoryRecord, usize)> = Vec::new();
    for (k, path) in paths.iter().enumerate() {
        let lib = Library::open(path, expected.as_ref())?;
        match &reference {
            Some(r) => check_consistent(path, r, &lib.meta)?,
            None => reference = Some(lib.meta.clone()),
        }
        extras = Some(match extras {
            None => lib.meta.extra.clone(),
            Some(mut e) => {
                e.retain(|key, v| {
                    let same = lib.meta.extra.get(key) == Some(v);
                    if !same {
                        dropped.insert(key.clone());
                    }
                    same
                });
                dropped.extend(lib.meta.extra.keys().filter(|key| !e.contains_key(*key)).cloned());
                e
            }
        });
        rows.extend(lib.records.into_iter().map(|r| (r, k)));
    }
    let Some(mut out_meta) = reference else {
        return Err(DatasetError::InvalidArgument("no shards to merge and no metadata given".into()));
    };
    if meta.is_none() {
        out_meta.created_utc = now_utc();
        out_meta.extra = extras.unwrap_or_default();
    } else {
        dropped.clear();
    }
    rows.sort_by_key(|(r, k)| (r.id, *k));
    let mut merged: Vec<TrajectoryRecord> = Vec::with_capacity(rows.len());
    let mut last_shard = usize::MAX;
    let mut duplicates = 0;
    for (r, k) in rows {
        if let Some(prev) = merged.last() {
            if prev.id == r.id {
                if *prev == r {
                    duplicates += 1;
                    continue;
                }
                return Err(DatasetError::DuplicateId {
                    id: r.id,
                    where_: Some(format!("different rows in {} and {}", paths[last_shard].display(), paths[k].display())),
                });
            }
        }
        last_shard = k;
        merged.push(r);
    }
    let mut w = LibraryWriter::create(out, &out_meta)?;
    for chunk in merged.chunks(DEFAULT_ROW_GROUP_ROWS) {
        w.write(chunk)?;
    }
    let summary = w.finish()?;
    Ok(MergeReport { summary, shards: paths.len(), duplicates_dropped: duplicates, dropped_extra_keys: dropped.into_iter().collect() })
}

/// Scans `dir` (deleting damaged shards) and merges the valid shards into `out`.
pub fn merge_shard_dir(dir: impl AsRef<Path>, out: impl AsRef<Path>, meta: Option<&LibraryMeta>) -> Result<MergeReport> {
    let expected = meta.map(Expectation::matching);
    let scan = scan_shard_dir(dir, expected.as_ref(), true)?;
    merge_shards(&scan.paths(), out, meta)
}
