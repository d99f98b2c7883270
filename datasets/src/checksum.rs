//! The optional content checksum (`memmo_checksum` metadata key).
//!
//! FNV-1a (64 bit) over a canonical little-endian serialisation of the rows in file order
//! (see `FORMAT.md`). It lets the reader detect corruption inside compressed pages that the
//! Parquet layer decodes without error. Files written by other tools simply omit it.

use crate::record::TrajectoryRecord;

/// Prefix of the stored checksum string.
pub const PREFIX: &str = "fnv1a64:";

/// A running FNV-1a 64 digest over rows.
#[derive(Clone, Debug)]
pub struct RowDigest {
    h: u64,
}

impl Default for RowDigest {
    fn default() -> Self {
        RowDigest { h: 0xcbf2_9ce4_8422_2325 }
    }
}

impl RowDigest {
    fn bytes(&mut self, b: &[u8]) {
        let mut h = self.h;
        for &x in b {
            h ^= u64::from(x);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self.h = h;
    }

    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }

    fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for x in v {
            self.u64(x.to_bits());
        }
    }

    fn opt_f64(&mut self, v: Option<f64>) {
        match v {
            None => self.bytes(&[0]),
            Some(x) => {
                self.bytes(&[1]);
                self.u64(x.to_bits());
            }
        }
    }

    fn matrix(&mut self, m: &Option<Vec<Vec<f64>>>) {
        match m {
            None => self.bytes(&[0]),
            Some(rows) => {
                self.bytes(&[1]);
                self.u64(rows.len() as u64);
                for r in rows {
                    self.f64s(r);
                }
            }
        }
    }

    /// Adds one row.
    pub fn add(&mut self, r: &TrajectoryRecord) {
        self.u64(r.id);
        self.f64s(&r.theta);
        self.f64s(&r.x0);
        self.matrix(&r.xs);
        self.matrix(&r.us);
        self.opt_f64(r.cost);
        self.u64(r.status.len() as u64);
        self.bytes(r.status.as_bytes());
        self.opt_f64(r.planner_time_s);
        match r.tree_nodes {
            None => self.bytes(&[0]),
            Some(n) => {
                self.bytes(&[1]);
                self.u64(n);
            }
        }
        self.opt_f64(r.path_length);
        self.opt_f64(r.min_clearance);
        // rows without an optimisation digest as before it existed (old files keep their sums)
        if let Some(o) = &r.optimization {
            self.bytes(&[1]);
            self.u64(o.status.len() as u64);
            self.bytes(o.status.as_bytes());
            self.matrix(&o.xs);
            self.matrix(&o.us);
            self.opt_f64(o.cost);
            match o.iterations {
                None => self.bytes(&[0]),
                Some(n) => {
                    self.bytes(&[1]);
                    self.u64(n);
                }
            }
            self.opt_f64(o.time_s);
            self.opt_f64(o.min_clearance);
        }
    }

    /// The checksum string, `fnv1a64:<16 hex digits>`.
    pub fn finish(&self) -> String {
        format!("{PREFIX}{:016x}", self.h)
    }
}

/// The checksum of rows in the given order.
pub fn checksum<'a>(rows: impl IntoIterator<Item = &'a TrajectoryRecord>) -> String {
    let mut d = RowDigest::default();
    for r in rows {
        d.add(r);
    }
    d.finish()
}
