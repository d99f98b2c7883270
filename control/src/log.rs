//! Column tables of a closed-loop run, written as Parquet (readable with pyarrow, pandas or
//! polars alone): scalars, nullable scalars and fixed-width float vectors (one list per row).

use crate::error::{ControlError, Result};
use arrow_array::builder::{BooleanBuilder, FixedSizeListBuilder, Float64Builder, StringBuilder, UInt64Builder};
use arrow_array::{ArrayRef, RecordBatch};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use std::path::Path;
use std::sync::Arc;

/// One column.
#[derive(Clone, Debug)]
pub enum Column {
    /// Floats (nullable).
    F64(Vec<Option<f64>>),
    /// Unsigned integers.
    U64(Vec<u64>),
    /// Booleans (nullable).
    Bool(Vec<Option<bool>>),
    /// Fixed-width float vectors, row after row (`None`: a null row).
    Vector {
        /// Entries per row.
        width: usize,
        /// Rows' values (a null row still holds `width` zeros).
        values: Vec<f64>,
        /// Validity of each row.
        valid: Vec<bool>,
    },
    /// Text (nullable).
    Str(Vec<Option<String>>),
}

impl Column {
    fn len(&self) -> usize {
        match self {
            Column::F64(v) => v.len(),
            Column::U64(v) => v.len(),
            Column::Bool(v) => v.len(),
            Column::Vector { valid, .. } => valid.len(),
            Column::Str(v) => v.len(),
        }
    }

    fn array(&self) -> ArrayRef {
        match self {
            Column::F64(v) => {
                let mut b = Float64Builder::with_capacity(v.len());
                for x in v {
                    b.append_option(*x);
                }
                Arc::new(b.finish())
            }
            Column::U64(v) => {
                let mut b = UInt64Builder::with_capacity(v.len());
                b.append_slice(v);
                Arc::new(b.finish())
            }
            Column::Bool(v) => {
                let mut b = BooleanBuilder::with_capacity(v.len());
                for x in v {
                    b.append_option(*x);
                }
                Arc::new(b.finish())
            }
            Column::Vector { width, values, valid } => {
                let mut b = FixedSizeListBuilder::with_capacity(Float64Builder::with_capacity(values.len()), *width as i32, valid.len());
                for (i, ok) in valid.iter().enumerate() {
                    b.values().append_slice(&values[i * width..(i + 1) * width]);
                    b.append(*ok);
                }
                Arc::new(b.finish())
            }
            Column::Str(v) => {
                let mut b = StringBuilder::new();
                for x in v {
                    b.append_option(x.as_deref());
                }
                Arc::new(b.finish())
            }
        }
    }
}

/// A table: named columns of equal length.
#[derive(Clone, Debug, Default)]
pub struct Table {
    /// The columns, in order.
    pub columns: Vec<(String, Column)>,
}

impl Table {
    /// Adds a column.
    pub fn push(&mut self, name: &str, c: Column) {
        self.columns.push((name.to_string(), c));
    }

    /// Rows (the first column's length).
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| c.len())
    }

    /// Writes the table as one Parquet file (zstd), with `metadata` as file key-values.
    pub fn write(&self, path: &Path, metadata: &[(String, String)]) -> Result<()> {
        let io = |e: String| ControlError::Io { path: path.display().to_string(), reason: e };
        let n = self.rows();
        if let Some((name, c)) = self.columns.iter().find(|(_, c)| c.len() != n) {
            return Err(io(format!("column {name} has {} rows, the table {n}", c.len())));
        }
        let arrays: Vec<(String, ArrayRef)> = self.columns.iter().map(|(name, c)| (name.clone(), c.array())).collect();
        let batch = RecordBatch::try_from_iter(arrays).map_err(|e| io(e.to_string()))?;
        let kv = metadata.iter().map(|(k, v)| parquet::file::metadata::KeyValue::new(k.clone(), v.clone())).collect();
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).map_err(|e| io(e.to_string()))?))
            .set_key_value_metadata(Some(kv))
            .build();
        let tmp = path.with_extension("parquet.partial");
        let file = std::fs::File::create(&tmp).map_err(|e| io(e.to_string()))?;
        let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(|e| io(e.to_string()))?;
        w.write(&batch).map_err(|e| io(e.to_string()))?;
        w.close().map_err(|e| io(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| io(e.to_string()))?;
        Ok(())
    }
}
