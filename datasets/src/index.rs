//! The K-D tree over task keys ([`TaskIndex`]), built with kiddo 6.
//!
//! Distances are Euclidean (not squared) in the scaled space: `d(a, b)^2 = sum_i (s_i a_i -
//! s_i b_i)^2`. kiddo needs the dimension as a const generic; the index keeps one immutable
//! kiddo tree for K in {1, 2, 3, 4, 6, 8} and pads a key of dimension 5 or 7 with zeros to
//! the next of these (padding adds 0 to every distance, so results are unchanged). Keys of
//! dimension above 8 use an exact linear scan, which is as fast as a tree there for the
//! library sizes of the thesis (about 1000 tasks).
//!
//! Ties: among points at exactly the same distance, which one `nearest` returns is
//! unspecified (but deterministic for a given index); `k_nearest` returns its `k` results
//! sorted by distance, then id.

use std::collections::HashSet;
use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::error::{DatasetError, Result};

/// Largest magnitude of a scaled coordinate (squared distances must not overflow).
pub const MAX_COORDINATE: f64 = 1e150;

enum Tree {
    K1(ImmutableKdTree<f64, 1>),
    K2(ImmutableKdTree<f64, 2>),
    K3(ImmutableKdTree<f64, 3>),
    K4(ImmutableKdTree<f64, 4>),
    K6(ImmutableKdTree<f64, 6>),
    K8(ImmutableKdTree<f64, 8>),
    /// Scaled points, row-major `len x dim` (dimension > 8).
    Linear(Vec<f64>),
    Empty,
}

/// A nearest-neighbour index over the task keys of a library.
pub struct TaskIndex {
    dim: usize,
    scaling: Vec<f64>,
    ids: Vec<u64>,
    tree: Tree,
}

impl std::fmt::Debug for TaskIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskIndex").field("dim", &self.dim).field("len", &self.ids.len()).field("scaling", &self.scaling).finish()
    }
}

fn padded<const K: usize>(points: &[f64], dim: usize) -> Vec<[f64; K]> {
    points
        .chunks_exact(dim)
        .map(|p| {
            let mut a = [0.0; K];
            a[..dim].copy_from_slice(p);
            a
        })
        .collect()
}

fn build_tree<const K: usize>(points: &[f64], dim: usize) -> Result<ImmutableKdTree<f64, K>> {
    ImmutableKdTree::<f64, K>::new_from_slice(&padded::<K>(points, dim))
        .map_err(|e| DatasetError::InvalidArgument(format!("K-D tree construction failed: {e}")))
}

fn query_array<const K: usize>(q: &[f64]) -> [f64; K] {
    let mut a = [0.0; K];
    a[..q.len()].copy_from_slice(q);
    a
}

fn one<const K: usize>(t: &ImmutableKdTree<f64, K>, q: &[f64]) -> (usize, f64) {
    let q = query_array::<K>(q);
    let r = t.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute();
    (r.item as usize, r.distance)
}

fn many<const K: usize>(t: &ImmutableKdTree<f64, K>, q: &[f64], k: NonZeroUsize) -> Vec<(usize, f64)> {
    let q = query_array::<K>(q);
    t.query(&q).nearest_n::<SquaredEuclidean<f64>>(k).execute().into_iter().map(|r| (r.item as usize, r.distance)).collect()
}

fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl TaskIndex {
    /// Builds the index over `thetas` (one key per entry of `ids`), each of dimension
    /// `scaling.len()` (1 or more), with per-dimension `scaling` (finite, > 0; use 1 for
    /// plain Euclidean distances). An empty set of keys gives an empty index whose queries
    /// return [`DatasetError::EmptyIndex`].
    pub fn build(thetas: &[Vec<f64>], ids: &[u64], scaling: &[f64]) -> Result<TaskIndex> {
        let dim = scaling.len();
        if dim == 0 {
            return Err(DatasetError::InvalidArgument("scaling must have one entry per key dimension (>= 1)".into()));
        }
        if let Some(i) = scaling.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(DatasetError::InvalidArgument(format!("scaling[{i}] = {} must be finite and > 0", scaling[i])));
        }
        if thetas.len() != ids.len() {
            return Err(DatasetError::InvalidArgument(format!("{} keys but {} ids", thetas.len(), ids.len())));
        }
        if thetas.len() > u32::MAX as usize {
            return Err(DatasetError::InvalidArgument("more than 2^32 keys".into()));
        }
        let mut seen = HashSet::with_capacity(ids.len());
        let mut points = Vec::with_capacity(thetas.len() * dim);
        for (theta, &id) in thetas.iter().zip(ids) {
            if !seen.insert(id) {
                return Err(DatasetError::DuplicateId { id, where_: Some("index".into()) });
            }
            if theta.len() != dim {
                return Err(DatasetError::DimensionMismatch { expected: dim, found: theta.len() });
            }
            for (x, s) in theta.iter().zip(scaling) {
                let v = x * s;
                if !(v.is_finite() && v.abs() <= MAX_COORDINATE) {
                    return Err(DatasetError::NonFinite { what: format!("scaled theta of task {id} ({v}; limit {MAX_COORDINATE:e})") });
                }
                points.push(v);
            }
        }
        let tree = if ids.is_empty() {
            Tree::Empty
        } else {
            match dim {
                1 => Tree::K1(build_tree::<1>(&points, dim)?),
                2 => Tree::K2(build_tree::<2>(&points, dim)?),
                3 => Tree::K3(build_tree::<3>(&points, dim)?),
                4 => Tree::K4(build_tree::<4>(&points, dim)?),
                5 | 6 => Tree::K6(build_tree::<6>(&points, dim)?),
                7 | 8 => Tree::K8(build_tree::<8>(&points, dim)?),
                _ => Tree::Linear(points),
            }
        };
        Ok(TaskIndex { dim, scaling: scaling.to_vec(), ids: ids.to_vec(), tree })
    }

    /// Key dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of keys.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the index has no keys.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The per-dimension scaling.
    pub fn scaling(&self) -> &[f64] {
        &self.scaling
    }

    /// The task ids, in build order.
    pub fn ids(&self) -> &[u64] {
        &self.ids
    }

    /// Checks a query and, for dimensions up to 8, scales it into `buf`; returns how many
    /// entries of `buf` are used (0 above dimension 8, where the linear scan scales itself).
    fn scaled(&self, query: &[f64], buf: &mut [f64; 8]) -> Result<usize> {
        if query.len() != self.dim {
            return Err(DatasetError::DimensionMismatch { expected: self.dim, found: query.len() });
        }
        if let Some(i) = query.iter().position(|x| !x.is_finite()) {
            return Err(DatasetError::NonFinite { what: format!("query[{i}] = {}", query[i]) });
        }
        if self.is_empty() {
            return Err(DatasetError::EmptyIndex);
        }
        if self.dim <= 8 {
            for ((b, x), s) in buf.iter_mut().zip(query).zip(&self.scaling) {
                *b = x * s;
            }
            if let Some(v) = buf[..self.dim].iter().find(|v| !(v.is_finite() && v.abs() <= MAX_COORDINATE)) {
                return Err(DatasetError::NonFinite { what: format!("scaled query ({v}; limit {MAX_COORDINATE:e})") });
            }
        }
        Ok(if self.dim <= 8 { self.dim } else { 0 })
    }

    fn scaled_vec(&self, query: &[f64]) -> Result<Vec<f64>> {
        let v: Vec<f64> = query.iter().zip(&self.scaling).map(|(x, s)| x * s).collect();
        if let Some(v) = v.iter().find(|v| !(v.is_finite() && v.abs() <= MAX_COORDINATE)) {
            return Err(DatasetError::NonFinite { what: format!("scaled query ({v}; limit {MAX_COORDINATE:e})") });
        }
        Ok(v)
    }

    /// The nearest key: `(task id, distance)`, the distance Euclidean in the scaled space.
    pub fn nearest(&self, query: &[f64]) -> Result<(u64, f64)> {
        let mut buf = [0.0; 8];
        let n = self.scaled(query, &mut buf)?;
        let q = &buf[..n];
        let (i, d2) = match &self.tree {
            Tree::K1(t) => one(t, q),
            Tree::K2(t) => one(t, q),
            Tree::K3(t) => one(t, q),
            Tree::K4(t) => one(t, q),
            Tree::K6(t) => one(t, q),
            Tree::K8(t) => one(t, q),
            Tree::Linear(points) => {
                let q = self.scaled_vec(query)?;
                let mut best = (0, f64::INFINITY);
                for (i, p) in points.chunks_exact(self.dim).enumerate() {
                    let d = squared_distance(p, &q);
                    if d < best.1 {
                        best = (i, d);
                    }
                }
                best
            }
            Tree::Empty => return Err(DatasetError::EmptyIndex),
        };
        let id = *self.ids.get(i).ok_or(DatasetError::EmptyIndex)?;
        Ok((id, d2.sqrt()))
    }

    /// The `min(k, len)` nearest keys, sorted by distance (then id): `(task id, distance)`.
    pub fn k_nearest(&self, query: &[f64], k: usize) -> Result<Vec<(u64, f64)>> {
        let k = NonZeroUsize::new(k).ok_or(DatasetError::ZeroK)?;
        let mut buf = [0.0; 8];
        let n = self.scaled(query, &mut buf)?;
        let q = &buf[..n];
        let found = match &self.tree {
            Tree::K1(t) => many(t, q, k),
            Tree::K2(t) => many(t, q, k),
            Tree::K3(t) => many(t, q, k),
            Tree::K4(t) => many(t, q, k),
            Tree::K6(t) => many(t, q, k),
            Tree::K8(t) => many(t, q, k),
            Tree::Linear(points) => {
                let q = self.scaled_vec(query)?;
                let mut all: Vec<(usize, f64)> = points.chunks_exact(self.dim).map(|p| squared_distance(p, &q)).enumerate().collect();
                all.sort_by(|a, b| a.1.total_cmp(&b.1).then(self.ids[a.0].cmp(&self.ids[b.0])));
                all.truncate(k.get());
                all
            }
            Tree::Empty => return Err(DatasetError::EmptyIndex),
        };
        let mut out = Vec::with_capacity(found.len());
        for (i, d2) in found {
            out.push((*self.ids.get(i).ok_or(DatasetError::EmptyIndex)?, d2.sqrt()));
        }
        out.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        Ok(out)
    }
}
