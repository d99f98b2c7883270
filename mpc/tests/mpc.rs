//! Integration tests of memmo-mpc (one test binary; modules under `tests/mpc/`).

#[path = "mpc/residuals.rs"]
mod residuals;

#[path = "mpc/ocp.rs"]
mod ocp;

#[path = "mpc/params.rs"]
mod params;
