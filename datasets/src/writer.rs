//! Streaming writer: one Parquet row group per [`LibraryWriter::write`] call, atomic finish.

use std::collections::HashSet;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, ListBuilder, StringBuilder, UInt64Builder};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::SchemaRef;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;
use serde_json::Value;

use crate::checksum::RowDigest;
use crate::error::{DatasetError, Result};
use crate::meta::{keys, LibraryMeta};
use crate::record::TrajectoryRecord;
use crate::schema;

/// Rows per row group used by [`write_library`] and the shard merge.
pub const DEFAULT_ROW_GROUP_ROWS: usize = 256;

/// What [`LibraryWriter::finish`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WriteSummary {
    /// The final path.
    pub path: PathBuf,
    /// Rows written.
    pub rows: usize,
    /// Rows with `status == "ok"`.
    pub rows_ok: usize,
    /// Row groups written.
    pub row_groups: usize,
    /// The content checksum stored as `memmo_checksum`.
    pub checksum: String,
}

/// A streaming library writer.
///
/// Rows go to `<path>.tmp`; [`LibraryWriter::finish`] closes the file, syncs it and renames it
/// to `<path>`, so a crash never leaves a half-written file under the final name. Dropping
/// the writer without finishing removes the temporary file.
pub struct LibraryWriter {
    path: PathBuf,
    tmp: PathBuf,
    meta: LibraryMeta,
    schema: SchemaRef,
    writer: Option<ArrowWriter<File>>,
    digest: RowDigest,
    ids: HashSet<u64>,
    rows: usize,
    rows_ok: usize,
    row_groups: usize,
}

/// `<path>.tmp`: where a writer puts its rows until it finishes.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

impl LibraryWriter {
    /// Starts a library at `path` (parent folders are created). The metadata is validated
    /// and stored in the file's key-value metadata and in its Arrow schema.
    pub fn create(path: impl AsRef<Path>, meta: &LibraryMeta) -> Result<Self> {
        meta.validate()?;
        let path = path.as_ref().to_path_buf();
        if path.file_name().is_none() {
            return Err(DatasetError::InvalidArgument(format!("{}: not a file path", path.display())));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
        }
        let tmp = temporary_path(&path);
        let kv = meta.to_key_values();
        let schema = Arc::new(schema::arrow_schema(kv.iter().cloned().collect()));
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).map_err(|e| DatasetError::corrupt(&tmp, e))?))
            .set_dictionary_enabled(false)
            .set_column_dictionary_enabled(ColumnPath::from(schema::STATUS), true)
            .set_max_row_group_row_count(None)
            .set_max_row_group_bytes(None)
            .set_key_value_metadata(Some(kv.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect()))
            .build();
        let file = File::create(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
        let writer = match ArrowWriter::try_new(file, schema.clone(), Some(props)) {
            Ok(w) => w,
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                return Err(DatasetError::corrupt(&tmp, e));
            }
        };
        Ok(LibraryWriter {
            path,
            tmp,
            meta: meta.clone(),
            schema,
            writer: Some(writer),
            digest: RowDigest::default(),
            ids: HashSet::new(),
            rows: 0,
            rows_ok: 0,
            row_groups: 0,
        })
    }

    /// The metadata being written.
    pub fn meta(&self) -> &LibraryMeta {
        &self.meta
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Validates `records` (shapes, finiteness, status/null consistency, ids unique across the
    /// whole file) and writes them as one row group. Nothing is written if any record is
    /// invalid. An empty slice writes nothing. One batch may hold at most 2^30 state values
    /// (about 180 000 wb22 trajectories).
    pub fn write(&mut self, records: &[TrajectoryRecord]) -> Result<()> {
        if records.is_empty() {
            return Ok(());
        }
        // Arrow's 32-bit list offsets bound the values of one batch.
        let count = |m: &Option<Vec<Vec<f64>>>| m.as_ref().map_or(0, |m| m.iter().map(Vec::len).sum::<usize>());
        // the larger of the planned and optimised states: each column has its own offsets
        let values: usize = records.iter().map(|r| count(&r.xs).max(r.optimization.as_ref().map_or(0, |o| count(&o.xs)))).sum();
        if values > (1 << 30) {
            return Err(DatasetError::InvalidArgument(format!(
                "{} records hold {values} state values: write smaller batches (at most 2^30 values)",
                records.len()
            )));
        }
        let mut batch_ids = HashSet::with_capacity(records.len());
        for r in records {
            r.validate(&self.meta)?;
            if self.ids.contains(&r.id) || !batch_ids.insert(r.id) {
                return Err(DatasetError::DuplicateId { id: r.id, where_: Some(self.path.display().to_string()) });
            }
        }
        let batch = to_record_batch(&self.schema, records).map_err(|e| DatasetError::corrupt(&self.tmp, e))?;
        let Some(writer) = self.writer.as_mut() else {
            return Err(DatasetError::InvalidArgument("writer already finished".into()));
        };
        writer.write(&batch).map_err(|e| DatasetError::corrupt(&self.tmp, e))?;
        writer.flush().map_err(|e| DatasetError::corrupt(&self.tmp, e))?;
        for r in records {
            self.digest.add(r);
            if r.is_ok() {
                self.rows_ok += 1;
            }
        }
        self.ids.extend(batch_ids);
        self.rows += records.len();
        self.row_groups += 1;
        Ok(())
    }

    /// Writes the footer (with the `memmo_checksum` key), syncs the file and renames it to the
    /// final path, replacing any file there.
    pub fn finish(mut self) -> Result<WriteSummary> {
        let Some(mut writer) = self.writer.take() else {
            return Err(DatasetError::InvalidArgument("writer already finished".into()));
        };
        let checksum = self.digest.finish();
        writer.append_key_value_metadata(KeyValue::new(keys::CHECKSUM.to_owned(), Value::String(checksum.clone()).to_string()));
        let file = writer.into_inner().map_err(|e| DatasetError::corrupt(&self.tmp, e))?;
        file.sync_all().map_err(|e| DatasetError::io(&self.tmp, e))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| DatasetError::io(&self.path, e))?;
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            // Make the rename durable; best effort (not every platform can open a folder).
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(WriteSummary { path: self.path.clone(), rows: self.rows, rows_ok: self.rows_ok, row_groups: self.row_groups, checksum })
    }
}

impl Drop for LibraryWriter {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes a whole library at once (row groups of [`DEFAULT_ROW_GROUP_ROWS`] rows).
pub fn write_library(path: impl AsRef<Path>, meta: &LibraryMeta, records: &[TrajectoryRecord]) -> Result<WriteSummary> {
    let mut w = LibraryWriter::create(path, meta)?;
    for chunk in records.chunks(DEFAULT_ROW_GROUP_ROWS) {
        w.write(chunk)?;
    }
    w.finish()
}

/// The Arrow record batch of `records` in the library schema (without metadata), **without
/// validation**: for handing rows to other Arrow consumers (and for tests that need to
/// write invalid files). Use [`LibraryWriter`] to write files.
pub fn record_batch(records: &[TrajectoryRecord]) -> Result<RecordBatch> {
    let schema = Arc::new(schema::arrow_schema(Default::default()));
    to_record_batch(&schema, records).map_err(|e| DatasetError::InvalidArgument(format!("arrow: {e}")))
}

fn list_builder() -> ListBuilder<Float64Builder> {
    ListBuilder::new(Float64Builder::new())
}

fn to_record_batch(schema: &SchemaRef, records: &[TrajectoryRecord]) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let n = records.len();
    let mut id = UInt64Builder::with_capacity(n);
    let mut theta = list_builder();
    let mut x0 = list_builder();
    let mut xs = ListBuilder::new(list_builder());
    let mut us = ListBuilder::new(list_builder());
    let mut cost = Float64Builder::with_capacity(n);
    let mut status = StringBuilder::new();
    let mut planner_time = Float64Builder::with_capacity(n);
    let mut tree_nodes = UInt64Builder::with_capacity(n);
    let mut path_length = Float64Builder::with_capacity(n);
    let mut clearance = Float64Builder::with_capacity(n);
    let mut opt_status = StringBuilder::new();
    let mut xs_opt = ListBuilder::new(list_builder());
    let mut us_opt = ListBuilder::new(list_builder());
    let mut cost_opt = Float64Builder::with_capacity(n);
    let mut opt_iterations = UInt64Builder::with_capacity(n);
    let mut opt_time = Float64Builder::with_capacity(n);
    let mut opt_clearance = Float64Builder::with_capacity(n);
    let nested = |b: &mut ListBuilder<ListBuilder<Float64Builder>>, m: &Option<Vec<Vec<f64>>>| match m {
        None => b.append_null(),
        Some(rows) => {
            for r in rows {
                b.values().values().append_slice(r);
                b.values().append(true);
            }
            b.append(true);
        }
    };
    for r in records {
        id.append_value(r.id);
        theta.values().append_slice(&r.theta);
        theta.append(true);
        x0.values().append_slice(&r.x0);
        x0.append(true);
        nested(&mut xs, &r.xs);
        nested(&mut us, &r.us);
        cost.append_option(r.cost);
        status.append_value(&r.status);
        planner_time.append_option(r.planner_time_s);
        tree_nodes.append_option(r.tree_nodes);
        path_length.append_option(r.path_length);
        clearance.append_option(r.min_clearance);
        let o = r.optimization.as_ref();
        opt_status.append_option(o.map(|o| o.status.as_str()));
        nested(&mut xs_opt, o.map_or(&None, |o| &o.xs));
        nested(&mut us_opt, o.map_or(&None, |o| &o.us));
        cost_opt.append_option(o.and_then(|o| o.cost));
        opt_iterations.append_option(o.and_then(|o| o.iterations));
        opt_time.append_option(o.and_then(|o| o.time_s));
        opt_clearance.append_option(o.and_then(|o| o.min_clearance));
    }
    let columns: Vec<ArrayRef> = vec![
        Arc::new(id.finish()),
        Arc::new(theta.finish()),
        Arc::new(x0.finish()),
        Arc::new(xs.finish()),
        Arc::new(us.finish()),
        Arc::new(cost.finish()),
        Arc::new(status.finish()),
        Arc::new(planner_time.finish()),
        Arc::new(tree_nodes.finish()),
        Arc::new(path_length.finish()),
        Arc::new(clearance.finish()),
        Arc::new(opt_status.finish()),
        Arc::new(xs_opt.finish()),
        Arc::new(us_opt.finish()),
        Arc::new(cost_opt.finish()),
        Arc::new(opt_iterations.finish()),
        Arc::new(opt_time.finish()),
        Arc::new(opt_clearance.finish()),
    ];
    RecordBatch::try_new(schema.clone(), columns)
}
