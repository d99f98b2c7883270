//! The `memmo._core` Python extension: the Rust core of the `memmo` package.

// pyo3 functions return tuples of numpy arrays; `!(x > 0.0)` checks reject NaN too.
#![allow(clippy::type_complexity, clippy::neg_cmp_op_on_partial_ord)]

mod cli;
mod client;
mod control;
mod convert;
mod dynamics;
mod library;
mod memory;
mod ocp;
mod ocp_builders;
mod planner;
mod ray_task;
mod walk;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    dynamics::register(m)?;
    ocp::register(m)?;
    ocp_builders::register(m)?;
    planner::register(m)?;
    library::register(m)?;
    memory::register(m)?;
    client::register(m)?;
    control::register(m)?;
    walk::register(m)?;
    ray_task::register(m)?;
    m.add_function(wrap_pyfunction!(cli::cli_main, m)?)?;
    Ok(())
}
