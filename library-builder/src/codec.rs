//! The binary frames workers send to the builder (one per finished task), also the format of
//! the run's journal: `b"MMR1" | u32 len | payload | u64 FNV-1a(payload)`, little endian.
//! A frame cut short by a kill is detected (length or checksum) and ignored.
//! A record's optimisation, when it has one, follows the fields of earlier versions (a byte 1,
//! then its fields), so that their frames still decode (without one).

use memmo_datasets::{Optimization, TrajectoryRecord};

const MAGIC: &[u8; 4] = b"MMR1";

/// Largest payload accepted (64 MiB; a wb22 record is ~100 kB): a garbled length field must
/// not make the builder buffer gigabytes waiting for a frame that never ends.
pub const MAX_PAYLOAD: usize = 64 << 20;

/// One finished task: the library row plus statistics that are not library columns.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskResult {
    /// The row.
    pub record: TrajectoryRecord,
    /// Whole task time in the worker (s).
    pub t_task: f64,
    /// Whether the task had its exact OMPL RNG slot (per-task determinism).
    pub rng_exact: bool,
    /// Largest base-row residual of the quasi-static torques (free flyer).
    pub base_residual: f64,
}

fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

struct W(Vec<u8>);
impl W {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn vec(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(*x);
        }
    }
    fn mat(&mut self, m: &[Vec<f64>]) {
        self.u32(m.len() as u32);
        self.u32(m.first().map_or(0, |r| r.len()) as u32);
        for r in m {
            for x in r {
                self.f64(*x);
            }
        }
    }
    fn opt_f64(&mut self, v: Option<f64>) {
        match v {
            Some(x) => {
                self.u8(1);
                self.f64(x);
            }
            None => self.u8(0),
        }
    }
}

struct R<'a>(&'a [u8], usize);
impl R<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let s = self.0.get(self.1..self.1 + n)?;
        self.1 += n;
        Some(s)
    }
    fn u8(&mut self) -> Option<u8> {
        self.take(1).map(|b| b[0])
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }
    fn f64(&mut self) -> Option<f64> {
        self.u64().map(f64::from_bits)
    }
    fn remaining(&self) -> usize {
        self.0.len().saturating_sub(self.1)
    }
    fn vec(&mut self) -> Option<Vec<f64>> {
        let n = self.u32()? as usize;
        // counts are checked against the bytes left before anything is allocated
        if n.checked_mul(8)? > self.remaining() {
            return None;
        }
        (0..n).map(|_| self.f64()).collect()
    }
    fn mat(&mut self) -> Option<Vec<Vec<f64>>> {
        let r = self.u32()? as usize;
        let c = self.u32()? as usize;
        // rows of width 0 cost no bytes: without this, 2^32 empty rows would be allocated
        if (c == 0 && r > 0) || r.checked_mul(c)?.checked_mul(8)? > self.remaining() {
            return None;
        }
        (0..r)
            .map(|_| (0..c).map(|_| self.f64()).collect())
            .collect()
    }
    fn opt_f64(&mut self) -> Option<Option<f64>> {
        match self.u8()? {
            0 => Some(None),
            _ => Some(Some(self.f64()?)),
        }
    }
}

/// Encodes a result as one frame.
pub fn encode(r: &TaskResult) -> Vec<u8> {
    let rec = &r.record;
    let mut w = W(Vec::with_capacity(
        64 + 8 * rec
            .xs
            .as_ref()
            .map_or(0, |m| m.len() * m.first().map_or(0, |x| x.len())),
    ));
    w.u64(rec.id);
    w.vec(&rec.theta);
    w.vec(&rec.x0);
    w.u32(rec.status.len() as u32);
    w.0.extend_from_slice(rec.status.as_bytes());
    match &rec.xs {
        Some(m) => {
            w.u8(1);
            w.mat(m);
        }
        None => w.u8(0),
    }
    match &rec.us {
        Some(m) => {
            w.u8(1);
            w.mat(m);
        }
        None => w.u8(0),
    }
    w.opt_f64(rec.cost);
    w.opt_f64(rec.planner_time_s);
    match rec.tree_nodes {
        Some(n) => {
            w.u8(1);
            w.u64(n);
        }
        None => w.u8(0),
    }
    w.opt_f64(rec.path_length);
    w.opt_f64(rec.min_clearance);
    w.f64(r.t_task);
    w.u8(r.rng_exact as u8);
    w.f64(r.base_residual);
    if let Some(o) = &rec.optimization {
        w.u8(1);
        w.u32(o.status.len() as u32);
        w.0.extend_from_slice(o.status.as_bytes());
        for m in [&o.xs, &o.us] {
            match m {
                Some(m) => {
                    w.u8(1);
                    w.mat(m);
                }
                None => w.u8(0),
            }
        }
        w.opt_f64(o.cost);
        match o.iterations {
            Some(n) => {
                w.u8(1);
                w.u64(n);
            }
            None => w.u8(0),
        }
        w.opt_f64(o.time_s);
        w.opt_f64(o.min_clearance);
    }
    let payload = w.0;
    let mut out = Vec::with_capacity(payload.len() + 16);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&fnv(&payload).to_le_bytes());
    out
}

fn decode_payload(p: &[u8]) -> Option<TaskResult> {
    let mut r = R(p, 0);
    let id = r.u64()?;
    let theta = r.vec()?;
    let x0 = r.vec()?;
    let n = r.u32()? as usize;
    let status = String::from_utf8(r.take(n)?.to_vec()).ok()?;
    let xs = if r.u8()? == 1 { Some(r.mat()?) } else { None };
    let us = if r.u8()? == 1 { Some(r.mat()?) } else { None };
    let cost = r.opt_f64()?;
    let planner_time_s = r.opt_f64()?;
    let tree_nodes = if r.u8()? == 1 { Some(r.u64()?) } else { None };
    let path_length = r.opt_f64()?;
    let min_clearance = r.opt_f64()?;
    let t_task = r.f64()?;
    let rng_exact = r.u8()? != 0;
    let base_residual = r.f64()?;
    let optimization = if r.remaining() > 0 {
        if r.u8()? != 1 {
            return None;
        }
        let n = r.u32()? as usize;
        let status = String::from_utf8(r.take(n)?.to_vec()).ok()?;
        let xs = if r.u8()? == 1 { Some(r.mat()?) } else { None };
        let us = if r.u8()? == 1 { Some(r.mat()?) } else { None };
        let cost = r.opt_f64()?;
        let iterations = if r.u8()? == 1 { Some(r.u64()?) } else { None };
        let time_s = r.opt_f64()?;
        let min_clearance = r.opt_f64()?;
        Some(Optimization {
            status,
            xs,
            us,
            cost,
            iterations,
            time_s,
            min_clearance,
        })
    } else {
        None
    };
    if r.remaining() != 0 {
        return None; // trailing bytes: not a frame this encoder wrote
    }
    Some(TaskResult {
        record: TrajectoryRecord {
            id,
            theta,
            x0,
            xs,
            us,
            cost,
            status,
            planner_time_s,
            tree_nodes,
            path_length,
            min_clearance,
            optimization,
        },
        t_task,
        rng_exact,
        base_residual,
    })
}

/// Outcome of reading one frame from a byte stream.
#[derive(Debug)]
pub enum Frame {
    /// A complete, valid frame and its length in bytes.
    Ok(Box<TaskResult>, usize),
    /// Not enough bytes yet (or a stream cut short).
    Incomplete,
    /// Garbage: bad magic, length or checksum.
    Corrupt,
}

/// Decodes the frame at the start of `buf`.
pub fn decode(buf: &[u8]) -> Frame {
    if buf.len() < 8 {
        return Frame::Incomplete;
    }
    if &buf[..4] != MAGIC {
        return Frame::Corrupt;
    }
    let n = u32::from_le_bytes([buf[4], buf[5], buf[6], buf[7]]) as usize;
    if n > MAX_PAYLOAD {
        return Frame::Corrupt;
    }
    if buf.len() < 8 + n + 8 {
        return Frame::Incomplete;
    }
    let payload = &buf[8..8 + n];
    let sum = u64::from_le_bytes(buf[8 + n..16 + n].try_into().unwrap_or([0; 8]));
    if sum != fnv(payload) {
        return Frame::Corrupt;
    }
    match decode_payload(payload) {
        Some(r) => Frame::Ok(Box::new(r), 16 + n),
        None => Frame::Corrupt,
    }
}

/// Every valid frame of a journal, stopping at the first incomplete or corrupt one; returns
/// the results and the number of bytes they span.
pub fn decode_all(buf: &[u8]) -> (Vec<TaskResult>, usize) {
    let mut out = Vec::new();
    let mut off = 0;
    while let Frame::Ok(r, n) = decode(&buf[off..]) {
        out.push(*r);
        off += n;
    }
    (out, off)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation() {
        let mut ok = TrajectoryRecord::ok(
            7,
            vec![0.6, 0.2, 0.0],
            vec![1.0; 4],
            vec![vec![0.5; 4]; 3],
            vec![vec![0.1; 2]; 2],
        );
        ok.planner_time_s = Some(0.01);
        ok.tree_nodes = Some(12);
        ok.min_clearance = Some(0.03);
        let a = TaskResult {
            record: ok,
            t_task: 0.02,
            rng_exact: true,
            base_residual: 0.0,
        };
        let b = TaskResult {
            record: TrajectoryRecord::failed(
                8,
                vec![0.6, 0.3, 0.0],
                vec![1.0; 4],
                "goal_in_collision",
            ),
            t_task: 0.001,
            rng_exact: false,
            base_residual: 0.0,
        };
        let mut c = a.clone();
        c.record.id = 9;
        c.record.optimization = Some(Optimization {
            status: "ok".into(),
            xs: Some(vec![vec![0.25; 4]; 3]),
            us: Some(vec![vec![0.5; 2]; 2]),
            cost: Some(1.5),
            iterations: Some(17),
            time_s: Some(0.01),
            min_clearance: Some(0.04),
        });
        let mut buf = encode(&a);
        buf.extend(encode(&b));
        buf.extend(encode(&c));
        let (v, n) = decode_all(&buf);
        assert_eq!(n, buf.len());
        assert_eq!(v, vec![a.clone(), b.clone(), c]);
        let (v, _) = decode_all(&buf[..buf.len() - 3]);
        assert_eq!(v, vec![a.clone(), b]);
        let mut bad = buf.clone();
        bad[20] ^= 0xff;
        assert!(matches!(decode(&bad), Frame::Corrupt));
    }
}
