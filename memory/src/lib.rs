//! The memory of motion of memmo (thesis Sec. 7.2, SPEC section 8): a trajectory library
//! indexed by a K-D tree over its task keys, whose nearest trajectories are refined by a few
//! FDDP iterations of the library's `avoid` OCP from the current state, in process
//! ([`Memory`]), with the acceptance test of the thesis' Alg. 3 ([`accept`]). This crate is what
//! the library builder, the grid, the closed loop and Python use; the gRPC service
//! (`memory-server`) is the `memmo-memory-server` crate, built on this one.
//!
//! ```no_run
//! use memmo_memory::{Memory, MemoryOptions, Query};
//! # fn main() -> memmo_memory::Result<()> {
//! let memory = Memory::open("out/library/talos-arm6-avoid.parquet", &MemoryOptions::default())?;
//! let answer = memory.query(&Query::new(&[0.65, 0.45, 0.0]))?;
//! println!("neighbour {} at {:.3}, cost {:.3}", answer.neighbour, answer.distance, answer.refined.cost);
//! # Ok(()) }
//! ```

// `!(x > 0.0)` is how input checks reject NaN along with the out-of-range values.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]

pub mod accept;
pub mod error;
pub mod memory;
pub mod refine;

pub use error::{MemoryError, Result};
pub use memory::{Candidate, Memory, MemoryOptions, Query, QueryResult, StoredTrajectory, Timings, MAX_K};
pub use refine::{CostEvaluator, OcpSpec, Refined, Refiner, MAX_REFINE_ITERS};
