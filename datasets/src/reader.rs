//! Loading and validating a library ([`Library::open`]).

use std::collections::HashSet;
use std::fs::File;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use arrow_array::{Array, RecordBatch};
use arrow_schema::Schema;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::metadata::KeyValue;
use serde_json::Value;

use crate::checksum;
use crate::columns::{is_integer, is_list_f64, is_list_list_f64, is_string, F64Col, IntCol, ListCol, StrCol};
use crate::error::{DatasetError, Result};
use crate::index::TaskIndex;
use crate::meta::{keys, Expectation, LibraryMeta};
use crate::record::{Optimization, TrajectoryRecord};
use crate::schema as col;
use crate::writer::{write_library, WriteSummary};

/// A whole library in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Library {
    /// File-level metadata.
    pub meta: LibraryMeta,
    /// The rows in file order (sorted by id for files written by the shard merge).
    pub records: Vec<TrajectoryRecord>,
}

/// Rows decoded per Arrow batch.
const BATCH_ROWS: usize = 1024;

impl Library {
    /// Loads and validates a library. Checks, in order: the file is a readable Parquet file;
    /// the required metadata is present and parseable and matches `expected`; the required
    /// columns (`id`, `theta`, `x0`, `xs`, `us`, `status`) are present with allowed types
    /// (the optional ones, `cost` and the planner statistics, read as null when absent);
    /// every row satisfies the invariants of [`TrajectoryRecord`]; ids are unique; the
    /// content checksum matches when the file has one. Never panics on a corrupt file.
    pub fn open(path: impl AsRef<Path>, expected: Option<&Expectation>) -> Result<Library> {
        let path = path.as_ref();
        guarded(path, || open_inner(path, expected))
    }

    /// Reads and validates only the metadata (the file footer).
    pub fn read_meta(path: impl AsRef<Path>) -> Result<LibraryMeta> {
        let path = path.as_ref();
        guarded(path, || {
            let builder = reader_builder(path)?;
            meta_of(builder.metadata().file_metadata().key_value_metadata().map(Vec::as_slice))
        })
    }

    /// A library from parts, validated as [`Library::open`] validates a file.
    pub fn new(meta: LibraryMeta, records: Vec<TrajectoryRecord>) -> Result<Library> {
        meta.validate()?;
        validate_records(&meta, &records)?;
        Ok(Library { meta, records })
    }

    /// Writes the library to `path` (atomically, see [`crate::LibraryWriter`]).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<WriteSummary> {
        write_library(path, &self.meta, &self.records)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// The successful rows, in file order.
    pub fn ok_records(&self) -> impl Iterator<Item = &TrajectoryRecord> + '_ {
        self.records.iter().filter(|r| r.is_ok())
    }

    /// Number of successful rows.
    pub fn n_ok(&self) -> usize {
        self.ok_records().count()
    }

    /// The row of task `id` (binary search when rows are sorted by id, else a scan).
    pub fn get(&self, id: u64) -> Option<&TrajectoryRecord> {
        if let Ok(i) = self.records.binary_search_by_key(&id, |r| r.id) {
            if self.records[i].id == id {
                return Some(&self.records[i]);
            }
        }
        self.records.iter().find(|r| r.id == id)
    }

    /// The ids and task keys of the successful rows, in file order (the input of
    /// [`TaskIndex::build`]).
    pub fn thetas(&self) -> (Vec<u64>, Vec<Vec<f64>>) {
        self.ok_records().map(|r| (r.id, r.theta.clone())).unzip()
    }

    /// A K-D tree over the task keys of the successful rows; `scaling` defaults to 1 in
    /// every dimension.
    pub fn index(&self, scaling: Option<&[f64]>) -> Result<TaskIndex> {
        let (ids, thetas) = self.thetas();
        let ones = vec![1.0; self.meta.theta_dim];
        TaskIndex::build(&thetas, &ids, scaling.unwrap_or(&ones))
    }
}

/// Validates every record against `meta` and checks that ids are unique.
pub fn validate_records(meta: &LibraryMeta, records: &[TrajectoryRecord]) -> Result<()> {
    let mut seen = HashSet::with_capacity(records.len());
    for r in records {
        if !seen.insert(r.id) {
            return Err(DatasetError::DuplicateId { id: r.id, where_: None });
        }
        r.validate(meta)?;
    }
    Ok(())
}

/// Runs `f`, turning a panic inside the Parquet/Arrow decoders into [`DatasetError::Corrupt`].
fn guarded<T>(path: &Path, f: impl FnOnce() -> Result<T>) -> Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(DatasetError::corrupt(path, format!("decoder panicked: {msg}")))
        }
    }
}

fn reader_builder(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let len = file.metadata().map_err(|e| DatasetError::io(path, e))?.len();
    if len == 0 {
        return Err(DatasetError::corrupt(path, "empty file"));
    }
    ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| DatasetError::corrupt(path, e))
}

fn meta_of(kv: Option<&[KeyValue]>) -> Result<LibraryMeta> {
    let kv = kv.unwrap_or(&[]);
    LibraryMeta::from_key_values(kv.iter().map(|k| (k.key.as_str(), k.value.as_deref())))
}

fn stored_checksum(kv: Option<&[KeyValue]>) -> Option<String> {
    let v = kv?.iter().find(|k| k.key == keys::CHECKSUM)?.value.as_deref()?;
    match serde_json::from_str::<Value>(v) {
        Ok(Value::String(s)) => Some(s),
        _ => Some(v.to_owned()),
    }
}

/// Column positions in the file's Arrow schema (`None` for an absent optional column).
struct Layout {
    id: usize,
    theta: usize,
    x0: usize,
    xs: usize,
    us: usize,
    status: usize,
    cost: Option<usize>,
    planner_time_s: Option<usize>,
    tree_nodes: Option<usize>,
    path_length: Option<usize>,
    min_clearance: Option<usize>,
    opt_status: Option<usize>,
    xs_opt: Option<usize>,
    us_opt: Option<usize>,
    cost_opt: Option<usize>,
    opt_iterations: Option<usize>,
    opt_time_s: Option<usize>,
    opt_min_clearance: Option<usize>,
}

impl Layout {
    fn of(schema: &Schema) -> Result<Layout> {
        let find = |name: &'static str| schema.fields().iter().position(|f| f.name() == name);
        let check = |name: &'static str, ok: fn(&arrow_schema::DataType) -> bool, expected: &'static str| {
            let i = find(name);
            if let Some(i) = i {
                let dt = schema.field(i).data_type();
                if !ok(dt) {
                    return Err(DatasetError::ColumnType { column: name, expected, found: dt.to_string() });
                }
            }
            Ok(i)
        };
        let required = |name: &'static str, ok: fn(&arrow_schema::DataType) -> bool, expected: &'static str| {
            check(name, ok, expected)?.ok_or(DatasetError::MissingColumn { column: name })
        };
        let is_f64 = |dt: &arrow_schema::DataType| *dt == arrow_schema::DataType::Float64;
        Ok(Layout {
            id: required(col::ID, is_integer, "uint64")?,
            theta: required(col::THETA, is_list_f64, "list<float64>")?,
            x0: required(col::X0, is_list_f64, "list<float64>")?,
            xs: required(col::XS, is_list_list_f64, "list<list<float64>>")?,
            us: required(col::US, is_list_list_f64, "list<list<float64>>")?,
            status: required(col::STATUS, is_string, "utf8")?,
            cost: check(col::COST, is_f64, "float64")?,
            planner_time_s: check(col::PLANNER_TIME_S, is_f64, "float64")?,
            tree_nodes: check(col::TREE_NODES, is_integer, "uint64")?,
            path_length: check(col::PATH_LENGTH, is_f64, "float64")?,
            min_clearance: check(col::MIN_CLEARANCE, is_f64, "float64")?,
            opt_status: check(col::OPT_STATUS, is_string, "utf8")?,
            xs_opt: check(col::XS_OPT, is_list_list_f64, "list<list<float64>>")?,
            us_opt: check(col::US_OPT, is_list_list_f64, "list<list<float64>>")?,
            cost_opt: check(col::COST_OPT, is_f64, "float64")?,
            opt_iterations: check(col::OPT_ITERATIONS, is_integer, "uint64")?,
            opt_time_s: check(col::OPT_TIME_S, is_f64, "float64")?,
            opt_min_clearance: check(col::OPT_MIN_CLEARANCE, is_f64, "float64")?,
        })
    }
}

fn open_inner(path: &Path, expected: Option<&Expectation>) -> Result<Library> {
    let builder = reader_builder(path)?;
    let kv = builder.metadata().file_metadata().key_value_metadata().cloned();
    let meta = meta_of(kv.as_deref())?;
    if let Some(e) = expected {
        meta.check(e)?;
    }
    let layout = Layout::of(builder.schema())?;
    let total = usize::try_from(builder.metadata().file_metadata().num_rows()).unwrap_or(0);
    let reader = builder.with_batch_size(BATCH_ROWS).build().map_err(|e| DatasetError::corrupt(path, e))?;
    let mut records = Vec::with_capacity(total.min(1 << 20));
    for batch in reader {
        let batch = batch.map_err(|e| DatasetError::corrupt(path, e))?;
        decode_batch(&batch, &layout, records.len(), &mut records)?;
    }
    if records.len() != total {
        return Err(DatasetError::corrupt(path, format!("read {} rows, footer says {total}", records.len())));
    }
    validate_records(&meta, &records)?;
    if let Some(stored) = stored_checksum(kv.as_deref()) {
        let computed = checksum::checksum(&records);
        if stored != computed {
            return Err(DatasetError::ChecksumMismatch { path: path.to_path_buf(), stored, computed });
        }
    }
    Ok(Library { meta, records })
}

fn decode_batch(batch: &RecordBatch, l: &Layout, first_row: usize, out: &mut Vec<TrajectoryRecord>) -> Result<()> {
    let c = |i: usize| -> &dyn Array { batch.column(i).as_ref() };
    let id = IntCol::new(c(l.id), col::ID)?;
    let theta = ListCol::new(c(l.theta), col::THETA, "list<float64>")?;
    let theta_v = F64Col::new(theta.child(), col::THETA)?;
    let x0 = ListCol::new(c(l.x0), col::X0, "list<float64>")?;
    let x0_v = F64Col::new(x0.child(), col::X0)?;
    let xs = ListCol::new(c(l.xs), col::XS, "list<list<float64>>")?;
    let xs_in = ListCol::new(xs.child(), col::XS, "list<list<float64>>")?;
    let xs_v = F64Col::new(xs_in.child(), col::XS)?;
    let us = ListCol::new(c(l.us), col::US, "list<list<float64>>")?;
    let us_in = ListCol::new(us.child(), col::US, "list<list<float64>>")?;
    let us_v = F64Col::new(us_in.child(), col::US)?;
    let status = StrCol::new(c(l.status), col::STATUS)?;
    let opt_f64 = |i: Option<usize>, name: &'static str| i.map(|i| F64Col::new(c(i), name)).transpose();
    let cost = opt_f64(l.cost, col::COST)?;
    let planner_time = opt_f64(l.planner_time_s, col::PLANNER_TIME_S)?;
    let path_length = opt_f64(l.path_length, col::PATH_LENGTH)?;
    let clearance = opt_f64(l.min_clearance, col::MIN_CLEARANCE)?;
    let tree_nodes = l.tree_nodes.map(|i| IntCol::new(c(i), col::TREE_NODES)).transpose()?;
    // the optimisation columns (absent in libraries written before them: no optimisation)
    let opt_status = l.opt_status.map(|i| StrCol::new(c(i), col::OPT_STATUS)).transpose()?;
    let nested_opt = |i: Option<usize>, name: &'static str| -> Result<Option<(ListCol, ListCol, F64Col)>> {
        let Some(i) = i else { return Ok(None) };
        let outer = ListCol::new(c(i), name, "list<list<float64>>")?;
        let inner = ListCol::new(outer.child(), name, "list<list<float64>>")?;
        let leaf = F64Col::new(inner.child(), name)?;
        Ok(Some((outer, inner, leaf)))
    };
    let xs_opt = nested_opt(l.xs_opt, col::XS_OPT)?;
    let us_opt = nested_opt(l.us_opt, col::US_OPT)?;
    let cost_opt = opt_f64(l.cost_opt, col::COST_OPT)?;
    let opt_time = opt_f64(l.opt_time_s, col::OPT_TIME_S)?;
    let opt_clearance = opt_f64(l.opt_min_clearance, col::OPT_MIN_CLEARANCE)?;
    let opt_iterations = l.opt_iterations.map(|i| IntCol::new(c(i), col::OPT_ITERATIONS)).transpose()?;

    for i in 0..batch.num_rows() {
        let row = first_row + i;
        let id = match id.get(i) {
            Ok(Some(v)) => v,
            Ok(None) => return Err(DatasetError::InvalidRowIndex { row, what: "null id".into() }),
            Err(v) => return Err(DatasetError::InvalidRowIndex { row, what: format!("negative id {v}") }),
        };
        let bad = |what: String| DatasetError::row(id, what);
        let vector = |lc: &ListCol, leaf: &F64Col, name: &str| -> Result<Vec<f64>> {
            match lc.range(i) {
                Ok(Some(r)) => leaf.slice(r).map_err(|k| match k {
                    Some(k) => bad(format!("{name}[{k}] is null")),
                    None => bad(format!("{name}: inconsistent offsets")),
                }),
                Ok(None) => Err(bad(format!("{name} is null"))),
                Err(()) => Err(bad(format!("{name}: inconsistent offsets"))),
            }
        };
        let matrix = |outer: &ListCol, inner: &ListCol, leaf: &F64Col, name: &str| -> Result<Option<Vec<Vec<f64>>>> {
            let r = match outer.range(i) {
                Ok(Some(r)) => r,
                Ok(None) => return Ok(None),
                Err(()) => return Err(bad(format!("{name}: inconsistent offsets"))),
            };
            let mut rows = Vec::with_capacity(r.len());
            for (t, j) in r.enumerate() {
                match inner.range(j) {
                    Ok(Some(rr)) => rows.push(leaf.slice(rr).map_err(|k| match k {
                        Some(k) => bad(format!("{name}[{t}][{k}] is null")),
                        None => bad(format!("{name}: inconsistent offsets")),
                    })?),
                    Ok(None) => return Err(bad(format!("{name}[{t}] is null"))),
                    Err(()) => return Err(bad(format!("{name}: inconsistent offsets"))),
                }
            }
            Ok(Some(rows))
        };
        let f = |c: &Option<F64Col>| c.as_ref().and_then(|c| c.get(i));
        let tree_nodes = match &tree_nodes {
            None => None,
            Some(c) => c.get(i).map_err(|v| bad(format!("negative tree_nodes {v}")))?,
        };
        let optimization = match opt_status.as_ref().and_then(|s| s.get(i)) {
            None => None,
            Some(status) => {
                let m = |c: &Option<(ListCol, ListCol, F64Col)>, name: &str| match c {
                    Some((o, n, l)) => matrix(o, n, l, name),
                    None => Ok(None),
                };
                let iterations = match &opt_iterations {
                    None => None,
                    Some(c) => c.get(i).map_err(|v| bad(format!("negative opt_iterations {v}")))?,
                };
                Some(Optimization {
                    status,
                    xs: m(&xs_opt, col::XS_OPT)?,
                    us: m(&us_opt, col::US_OPT)?,
                    cost: f(&cost_opt),
                    iterations,
                    time_s: f(&opt_time),
                    min_clearance: f(&opt_clearance),
                })
            }
        };
        out.push(TrajectoryRecord {
            id,
            theta: vector(&theta, &theta_v, col::THETA)?,
            x0: vector(&x0, &x0_v, col::X0)?,
            xs: matrix(&xs, &xs_in, &xs_v, col::XS)?,
            us: matrix(&us, &us_in, &us_v, col::US)?,
            cost: f(&cost),
            status: status.get(i).ok_or_else(|| bad("null status".into()))?,
            planner_time_s: f(&planner_time),
            tree_nodes,
            path_length: f(&path_length),
            min_clearance: f(&clearance),
            optimization,
        });
    }
    Ok(())
}
