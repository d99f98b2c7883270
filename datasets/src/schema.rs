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

/// `opt_status`: utf8, null when the row was not optimised, else `"ok"` or the reason.
pub const OPT_STATUS: &str = "opt_status";
/// `xs_opt`: `list<list<float64>>`, (T+1) x nx, the optimised states (`opt_status == "ok"`).
pub const XS_OPT: &str = "xs_opt";
/// `us_opt`: `list<list<float64>>`, T x nu, the optimised controls (`opt_status == "ok"`).
pub const US_OPT: &str = "us_opt";
/// `cost_opt`: float64, nullable: cost of the optimiser's last iterate.
pub const COST_OPT: &str = "cost_opt";
/// `opt_iterations`: uint64, nullable.
pub const OPT_ITERATIONS: &str = "opt_iterations";
/// `opt_time_s`: float64, nullable.
pub const OPT_TIME_S: &str = "opt_time_s";
/// `opt_min_clearance`: float64, nullable.
pub const OPT_MIN_CLEARANCE: &str = "opt_min_clearance";

/// Every column, in file order.
pub const COLUMNS: [&str; 18] = [
    ID,
    THETA,
    X0,
    XS,
    US,
    COST,
    STATUS,
    PLANNER_TIME_S,
    TREE_NODES,
    PATH_LENGTH,
    MIN_CLEARANCE,
    OPT_STATUS,
    XS_OPT,
    US_OPT,
    COST_OPT,
    OPT_ITERATIONS,
    OPT_TIME_S,
    OPT_MIN_CLEARANCE,
];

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
            Field::new(OPT_STATUS, DataType::Utf8, true),
            Field::new(XS_OPT, list_list_f64(), true),
            Field::new(US_OPT, list_list_f64(), true),
            f64n(COST_OPT),
            Field::new(OPT_ITERATIONS, DataType::UInt64, true),
            f64n(OPT_TIME_S),
            f64n(OPT_MIN_CLEARANCE),
        ],
        metadata,
    )
}
