//! Small dense linear algebra on preallocated buffers (no allocation).

use nalgebra::{DMatrix, DVector};

/// In-place Cholesky `A = L L^T` (lower triangle of `a` overwritten; the strict upper triangle
/// is left untouched). Returns false when `A` is not positive definite.
pub fn llt_in_place(a: &mut DMatrix<f64>) -> bool {
    let n = a.nrows();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        let inv = 1.0 / d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s * inv;
        }
    }
    true
}

/// Solves `L L^T x = b` in place, `l` from [`llt_in_place`].
pub fn llt_solve(l: &DMatrix<f64>, x: &mut [f64]) {
    let n = l.nrows();
    for i in 0..n {
        let mut s = x[i];
        for k in 0..i {
            s -= l[(i, k)] * x[k];
        }
        x[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= l[(k, i)] * x[k];
        }
        x[i] = s / l[(i, i)];
    }
}

/// Solves `L L^T X = B` in place for every column of `x`.
pub fn llt_solve_columns(l: &DMatrix<f64>, x: &mut DMatrix<f64>) {
    let n = l.nrows();
    for c in 0..x.ncols() {
        let col = &mut x.as_mut_slice()[c * n..(c + 1) * n];
        llt_solve(l, col);
    }
}

/// `y = a^T b` for vectors.
#[inline]
pub fn dot(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    a.dot(b)
}

/// Infinity norm.
#[inline]
pub fn inf_norm(a: &DVector<f64>) -> f64 {
    a.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}
