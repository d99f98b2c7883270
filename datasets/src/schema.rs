//! Column names and the Arrow schema of the format (see `FORMAT.md`).

use std::collections::HashMap;
use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema};

/// `id`: uint64, the task index, never null.
pub const ID: &str = "id";
/// `theta`: `list<float64>` of length theta_dim, never null.
pub const THETA: &str = "theta";
/// `x0`: `list<float64>` of length nx, never null.
pub const X0: &str = "x0";
/// `xs`: `list<list<float64>>`, (T+1) x nx, null when the task failed.
pub const XS: &str = "xs";
/// `us`: `list<list<float64>>`, T x nu, null when the task failed.
pub const US: &str = "us";
/// `cost`: float64, nullable.
pub const COST: &str = "cost";
/// `status`: utf8, `"ok"` or the failure reason, never null.
pub const STATUS: &str = "status";
/// `planner_time_s`: float64, nullable.
pub const PLANNER_TIME_S: &str = "planner_time_s";
/// `tree_nodes`: uint64, nullable.
pub const TREE_NODES: &str = "tree_nodes";
/// `path_length`: float64, nullable.
pub const PATH_LENGTH: &str = "path_length";
/// `min_clearance`: float64, nullable.
pub const MIN_CLEARANCE: &str = "min_clearance";

/// Every column, in file order.
pub const COLUMNS: [&str; 11] = [ID, THETA, X0, XS, US, COST, STATUS, PLANNER_TIME_S, TREE_NODES, PATH_LENGTH, MIN_CLEARANCE];

/// `list<item: float64>` as pyarrow's `pa.list_(pa.float64())`.
pub fn list_f64() -> DataType {
    DataType::List(Arc::new(Field::new("item", DataType::Float64, true)))
}

/// `list<item: list<item: float64>>` as pyarrow's `pa.list_(pa.list_(pa.float64()))`.
pub fn list_list_f64() -> DataType {
    DataType::List(Arc::new(Field::new("item", list_f64(), true)))
}

/// The Arrow schema memmo writes, with the given key-value metadata attached.
pub fn arrow_schema(metadata: HashMap<String, String>) -> Schema {
    let f64n = |name: &str| Field::new(name, DataType::Float64, true);
    Schema::new_with_metadata(
        vec![
            Field::new(ID, DataType::UInt64, false),
            Field::new(THETA, list_f64(), false),
            Field::new(X0, list_f64(), false),
            Field::new(XS, list_list_f64(), true),
            Field::new(US, list_list_f64(), true),
            f64n(COST),
            Field::new(STATUS, DataType::Utf8, false),
            f64n(PLANNER_TIME_S),
            Field::new(TREE_NODES, DataType::UInt64, true),
            f64n(PATH_LENGTH),
            f64n(MIN_CLEARANCE),
        ],
        metadata,
    )
}
