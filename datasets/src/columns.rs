//! Decoding of Arrow columns into rows, tolerant of the physical variants other writers
//! produce (pyarrow, pandas, polars): list / large_list / fixed_size_list with any child
//! field name and nullability, utf8 / large_utf8 / utf8_view, signed or unsigned integers.

use std::ops::Range;

use arrow_array::{
    Array, FixedSizeListArray, Float64Array, Int32Array, Int64Array, LargeListArray, LargeStringArray, ListArray, StringArray, StringViewArray, UInt32Array,
    UInt64Array,
};
use arrow_buffer::NullBuffer;
use arrow_schema::DataType;

use crate::error::DatasetError;

/// Whether `dt` is an integer type accepted for `id` / `tree_nodes`.
pub(crate) fn is_integer(dt: &DataType) -> bool {
    matches!(dt, DataType::UInt64 | DataType::Int64 | DataType::UInt32 | DataType::Int32)
}

/// Whether `dt` is a string type accepted for `status`.
pub(crate) fn is_string(dt: &DataType) -> bool {
    matches!(dt, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View)
}

/// The child type of a list type, if `dt` is one.
pub(crate) fn list_child(dt: &DataType) -> Option<&DataType> {
    match dt {
        DataType::List(f) | DataType::LargeList(f) | DataType::FixedSizeList(f, _) => Some(f.data_type()),
        _ => None,
    }
}

/// Whether `dt` is a list of float64.
pub(crate) fn is_list_f64(dt: &DataType) -> bool {
    list_child(dt) == Some(&DataType::Float64)
}

/// Whether `dt` is a list of lists of float64.
pub(crate) fn is_list_list_f64(dt: &DataType) -> bool {
    list_child(dt).is_some_and(is_list_f64)
}

fn type_error(column: &'static str, expected: &'static str, found: &DataType) -> DatasetError {
    DatasetError::ColumnType { column, expected, found: found.to_string() }
}

/// An integer column read as `u64` (negative values are reported as errors).
pub(crate) enum IntCol<'a> {
    U64(&'a UInt64Array),
    I64(&'a Int64Array),
    U32(&'a UInt32Array),
    I32(&'a Int32Array),
}

impl<'a> IntCol<'a> {
    pub(crate) fn new(a: &'a dyn Array, column: &'static str) -> Result<Self, DatasetError> {
        let any = a.as_any();
        if let Some(x) = any.downcast_ref::<UInt64Array>() {
            Ok(IntCol::U64(x))
        } else if let Some(x) = any.downcast_ref::<Int64Array>() {
            Ok(IntCol::I64(x))
        } else if let Some(x) = any.downcast_ref::<UInt32Array>() {
            Ok(IntCol::U32(x))
        } else if let Some(x) = any.downcast_ref::<Int32Array>() {
            Ok(IntCol::I32(x))
        } else {
            Err(type_error(column, "an integer type (uint64)", a.data_type()))
        }
    }

    /// `Ok(None)` for null, `Err(value)` for a negative value.
    pub(crate) fn get(&self, i: usize) -> Result<Option<u64>, i64> {
        let (null, v): (bool, i128) = match self {
            IntCol::U64(x) => (x.is_null(i), i128::from(x.value(i))),
            IntCol::I64(x) => (x.is_null(i), i128::from(x.value(i))),
            IntCol::U32(x) => (x.is_null(i), i128::from(x.value(i))),
            IntCol::I32(x) => (x.is_null(i), i128::from(x.value(i))),
        };
        if null {
            Ok(None)
        } else {
            u64::try_from(v).map(Some).map_err(|_| v as i64)
        }
    }
}

/// A string column.
pub(crate) enum StrCol<'a> {
    Utf8(&'a StringArray),
    Large(&'a LargeStringArray),
    View(&'a StringViewArray),
}

impl<'a> StrCol<'a> {
    pub(crate) fn new(a: &'a dyn Array, column: &'static str) -> Result<Self, DatasetError> {
        let any = a.as_any();
        if let Some(x) = any.downcast_ref::<StringArray>() {
            Ok(StrCol::Utf8(x))
        } else if let Some(x) = any.downcast_ref::<LargeStringArray>() {
            Ok(StrCol::Large(x))
        } else if let Some(x) = any.downcast_ref::<StringViewArray>() {
            Ok(StrCol::View(x))
        } else {
            Err(type_error(column, "utf8", a.data_type()))
        }
    }

    pub(crate) fn get(&self, i: usize) -> Option<String> {
        match self {
            StrCol::Utf8(x) => (!x.is_null(i)).then(|| x.value(i).to_owned()),
            StrCol::Large(x) => (!x.is_null(i)).then(|| x.value(i).to_owned()),
            StrCol::View(x) => (!x.is_null(i)).then(|| x.value(i).to_owned()),
        }
    }
}

/// A float64 column (or the leaf values of a list column).
pub(crate) struct F64Col<'a> {
    values: &'a [f64],
    nulls: Option<&'a NullBuffer>,
}

impl<'a> F64Col<'a> {
    pub(crate) fn new(a: &'a dyn Array, column: &'static str) -> Result<Self, DatasetError> {
        match a.as_any().downcast_ref::<Float64Array>() {
            Some(x) => Ok(F64Col { values: x.values(), nulls: x.nulls().filter(|n| n.null_count() > 0) }),
            None => Err(type_error(column, "float64", a.data_type())),
        }
    }

    /// `None` for null (or an out-of-range index in a corrupt file).
    pub(crate) fn get(&self, i: usize) -> Option<f64> {
        if self.nulls.is_some_and(|n| n.is_null(i)) {
            return None;
        }
        self.values.get(i).copied()
    }

    /// The values in `r`; `Err(Some(k))` if element `k` of the range is null, `Err(None)` if
    /// the range is out of bounds.
    pub(crate) fn slice(&self, r: Range<usize>) -> Result<Vec<f64>, Option<usize>> {
        let Some(v) = self.values.get(r.clone()) else {
            return Err(None);
        };
        if let Some(n) = self.nulls {
            if let Some(k) = r.clone().position(|i| n.is_null(i)) {
                return Err(Some(k));
            }
        }
        Ok(v.to_vec())
    }
}

/// A list column of any physical flavour: row ranges into its child array.
pub(crate) struct ListCol<'a> {
    kind: ListKind<'a>,
    nulls: Option<&'a NullBuffer>,
    child: &'a dyn Array,
}

enum ListKind<'a> {
    I32(&'a [i32]),
    I64(&'a [i64]),
    Fixed(&'a FixedSizeListArray),
}

impl<'a> ListCol<'a> {
    pub(crate) fn new(a: &'a dyn Array, column: &'static str, expected: &'static str) -> Result<Self, DatasetError> {
        let any = a.as_any();
        let nulls = a.nulls().filter(|n| n.null_count() > 0);
        if let Some(x) = any.downcast_ref::<ListArray>() {
            Ok(ListCol { kind: ListKind::I32(x.value_offsets()), nulls, child: x.values().as_ref() })
        } else if let Some(x) = any.downcast_ref::<LargeListArray>() {
            Ok(ListCol { kind: ListKind::I64(x.value_offsets()), nulls, child: x.values().as_ref() })
        } else if let Some(x) = any.downcast_ref::<FixedSizeListArray>() {
            Ok(ListCol { kind: ListKind::Fixed(x), nulls, child: x.values().as_ref() })
        } else {
            Err(type_error(column, expected, a.data_type()))
        }
    }

    pub(crate) fn child(&self) -> &'a dyn Array {
        self.child
    }

    /// `Ok(None)` for a null row, `Err(())` for inconsistent offsets (corrupt file).
    pub(crate) fn range(&self, i: usize) -> Result<Option<Range<usize>>, ()> {
        if self.nulls.is_some_and(|n| n.is_null(i)) {
            return Ok(None);
        }
        let (a, b) = match self.kind {
            ListKind::I32(o) => {
                let (Some(&a), Some(&b)) = (o.get(i), o.get(i + 1)) else { return Err(()) };
                (usize::try_from(a).map_err(|_| ())?, usize::try_from(b).map_err(|_| ())?)
            }
            ListKind::I64(o) => {
                let (Some(&a), Some(&b)) = (o.get(i), o.get(i + 1)) else { return Err(()) };
                (usize::try_from(a).map_err(|_| ())?, usize::try_from(b).map_err(|_| ())?)
            }
            ListKind::Fixed(x) => {
                if i >= x.len() {
                    return Err(());
                }
                let a = x.value_offset_at(i);
                (a, a + usize::try_from(x.value_length()).map_err(|_| ())?)
            }
        };
        if a > b {
            return Err(());
        }
        Ok(Some(a..b))
    }
}
