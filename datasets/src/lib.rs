//! The memmo trajectory-library format: one Parquet file per library, one row per task
//! (the task key `theta`, the initial state, the planned states and quasi-static torques or
//! the failure reason, the OCP cost and planner statistics) with JSON metadata; a streaming
//! atomic writer, shards for resumable parallel generation, a validating reader and the
//! K-D tree index of the memory of motion (SPEC section 8). The format is documented in
//! `FORMAT.md` next to this crate's manifest.
//!
//! ```no_run
//! use memmo_datasets::{Library, LibraryMeta, LibraryWriter, TrajectoryRecord};
//! # fn main() -> Result<(), memmo_datasets::DatasetError> {
//! let meta = LibraryMeta::new("talos-arm6", 12, 6, 3);
//! let mut w = LibraryWriter::create("lib.parquet", &meta)?;
//! w.write(&[TrajectoryRecord::failed(0, vec![0.6, 0.3, 0.0], vec![0.0; 12], "goal_in_collision")])?;
//! w.finish()?;
//! let lib = Library::open("lib.parquet", None)?;
//! let index = lib.index(None)?;
//! # Ok(()) }
//! ```

#![warn(missing_docs)]

pub mod checksum;
mod columns;
pub mod error;
pub mod index;
pub mod meta;
pub mod reader;
pub mod record;
pub mod schema;
pub mod shards;
pub mod writer;

pub use error::{DatasetError, Result};
pub use index::TaskIndex;
pub use meta::{Expectation, Generator, LibraryMeta, FORMAT_VERSION};
pub use reader::{validate_records, Library};
pub use record::{Optimization, TrajectoryRecord, STATUS_OK};
pub use shards::{completed_ids, list_shard_files, merge_shard_dir, merge_shards, scan_shard_dir, scan_shards, shard_path, MergeReport, ShardInfo, ShardScan};
pub use writer::{record_batch, temporary_path, write_library, LibraryWriter, WriteSummary, DEFAULT_ROW_GROUP_ROWS};
