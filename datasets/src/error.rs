//! The error type of the crate: every fallible function returns [`DatasetError`].

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong while writing, reading, validating, merging or indexing a
/// trajectory library. Row-level errors carry the task `id` (or the row number when the id
/// itself is unreadable) and say what is wrong.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// An operating-system error on `path` (open, create, rename, remove, ...).
    #[error("{path}: {source}")]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a readable Parquet file (empty, truncated, corrupt footer or pages,
    /// unsupported encoding, ...), or the Parquet/Arrow library failed while writing.
    #[error("{path}: not a readable Parquet trajectory library: {reason}")]
    Corrupt {
        /// The file concerned.
        path: PathBuf,
        /// What the Parquet/Arrow layer reported.
        reason: String,
    },
    /// A required column is absent.
    #[error("missing column `{column}`")]
    MissingColumn {
        /// The column name.
        column: &'static str,
    },
    /// A column has a type that the format does not allow.
    #[error("column `{column}`: expected {expected}, found {found}")]
    ColumnType {
        /// The column name.
        column: &'static str,
        /// The allowed type(s).
        expected: &'static str,
        /// The type in the file.
        found: String,
    },
    /// A required metadata key is absent.
    #[error("missing metadata key `{key}`")]
    MissingMetadata {
        /// The key.
        key: &'static str,
    },
    /// A metadata value cannot be parsed or is out of range.
    #[error("metadata `{key}` = {value:?}: {reason}")]
    BadMetadata {
        /// The key.
        key: String,
        /// The raw value (as stored, JSON text).
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The file's format version is not one this crate reads.
    #[error("unsupported memmo_format {found:?} (this reader supports {supported:?})")]
    UnsupportedVersion {
        /// The version in the file.
        found: String,
        /// The version this crate writes and reads.
        supported: &'static str,
    },
    /// The library does not match what the caller expects (model, dimensions, time step...).
    #[error("library {field} is {found}, expected {expected}")]
    Mismatch {
        /// The metadata field.
        field: &'static str,
        /// The value the caller expects.
        expected: String,
        /// The value in the library.
        found: String,
    },
    /// One row (task) breaks the format: wrong shape, non-finite value, status inconsistent
    /// with the nulls, ...
    #[error("task id {id}: {what}")]
    InvalidRow {
        /// The task id of the row.
        id: u64,
        /// What is wrong.
        what: String,
    },
    /// A row whose id cannot even be read (null or negative id).
    #[error("row {row}: {what}")]
    InvalidRowIndex {
        /// The zero-based row number in the file.
        row: usize,
        /// What is wrong.
        what: String,
    },
    /// The same task id appears twice (in a file, or in two shards with different content).
    #[error("duplicate task id {id}{}", where_.as_ref().map(|w| format!(" ({w})")).unwrap_or_default())]
    DuplicateId {
        /// The id.
        id: u64,
        /// Where the duplicates were found, when known.
        where_: Option<String>,
    },
    /// The stored checksum (`memmo_checksum`) does not match the content read.
    #[error("{path}: content checksum mismatch (stored {stored}, computed {computed}): the file is corrupt")]
    ChecksumMismatch {
        /// The file concerned.
        path: PathBuf,
        /// The checksum in the metadata.
        stored: String,
        /// The checksum of the rows read.
        computed: String,
    },
    /// Two shards (or a shard and the target metadata) disagree on a metadata key.
    #[error("shard {path}: metadata `{key}` is {found}, expected {expected}")]
    ShardMismatch {
        /// The offending shard.
        path: PathBuf,
        /// The metadata key.
        key: String,
        /// The value the other shards (or the target metadata) have.
        expected: String,
        /// The value in this shard.
        found: String,
    },
    /// Invalid argument to a function (empty shard list, bad scaling, ...).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// A query or index-building input has the wrong dimension.
    #[error("dimension mismatch: expected {expected}, got {found}")]
    DimensionMismatch {
        /// The index dimension.
        expected: usize,
        /// The dimension given.
        found: usize,
    },
    /// A query point or key contains NaN or an infinity.
    #[error("non-finite {what}")]
    NonFinite {
        /// What is non-finite (e.g. "query", "theta of task 3", "scaling").
        what: String,
    },
    /// `k_nearest` with `k == 0`.
    #[error("k must be at least 1")]
    ZeroK,
    /// A query on an index without points.
    #[error("the index is empty")]
    EmptyIndex,
}

impl DatasetError {
    /// Shorthand for an [`DatasetError::Io`] error.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io { path: path.into(), source }
    }

    /// Shorthand for a [`DatasetError::Corrupt`] error.
    pub(crate) fn corrupt(path: impl Into<PathBuf>, reason: impl ToString) -> Self {
        DatasetError::Corrupt { path: path.into(), reason: reason.to_string() }
    }

    /// Shorthand for an [`DatasetError::InvalidRow`] error.
    pub(crate) fn row(id: u64, what: impl Into<String>) -> Self {
        DatasetError::InvalidRow { id, what: what.into() }
    }
}

/// The crate's result type.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
