//! The `memmo._core` Python extension: the Rust core of the `memmo` package.

mod cli;
mod client;
mod control;
mod walk;
mod convert;
mod dynamics;
mod ocp;
mod ocp_builders;
mod library;
mod memory;
mod planner;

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
    m.add_function(wrap_pyfunction!(cli::cli_main, m)?)?;
    Ok(())
}
