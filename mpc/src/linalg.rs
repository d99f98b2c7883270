//! Small dense linear algebra on preallocated buffers (no allocation).

use nalgebra::{DMatrix, DVector, Dim, Matrix, RawStorage, RawStorageMut};

/// `C = alpha op(A) op(B) + beta C` through matrixmultiply's FMA kernels, where `op` transposes
/// when the flag is set (transposition is a stride swap: no copy). nalgebra's own `gemm_tr` is a
/// dot-product loop, several times slower at the OCP's sizes.
#[allow(clippy::too_many_arguments)]
pub fn gemm<R1: Dim, C1: Dim, S1: RawStorage<f64, R1, C1>, R2: Dim, C2: Dim, S2: RawStorage<f64, R2, C2>, R3: Dim, C3: Dim, S3: RawStorageMut<f64, R3, C3>>(
    alpha: f64,
    a: &Matrix<f64, R1, C1, S1>,
    trans_a: bool,
    b: &Matrix<f64, R2, C2, S2>,
    trans_b: bool,
    beta: f64,
    c: &mut Matrix<f64, R3, C3, S3>,
) {
    let (ar, ac) = a.shape();
    let (br, bc) = b.shape();
    let (m, k) = if trans_a { (ac, ar) } else { (ar, ac) };
    let (k2, n) = if trans_b { (bc, br) } else { (br, bc) };
    assert!(k == k2 && c.shape() == (m, n), "gemm: inconsistent shapes (internal invariant)");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for x in c.iter_mut() {
            *x = if beta == 0.0 { 0.0 } else { beta * *x };
        }
        return;
    }
    let (asr, asc) = a.strides();
    let (bsr, bsc) = b.strides();
    let (csr, csc) = c.strides();
    let (rsa, csa) = if trans_a { (asc, asr) } else { (asr, asc) };
    let (rsb, csb) = if trans_b { (bsc, bsr) } else { (bsr, bsc) };
    // SAFETY: the shapes were checked above and the strides come from the matrices themselves,
    // so every index the kernel forms stays inside `a`, `b` and `c`; `c` is uniquely borrowed.
    unsafe {
        matrixmultiply::dgemm(
            m,
            k,
            n,
            alpha,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            csr as isize,
            csc as isize,
        );
    }
}

/// Inverse of an SPD matrix from its Cholesky factor `l` (lower), into `out` (full).
pub fn llt_inverse(l: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    let n = l.nrows();
    out.fill(0.0);
    for c in 0..n {
        out[(c, c)] = 1.0;
    }
    llt_solve_columns(l, out);
    // symmetrise the rounding
    for c in 0..n {
        for r in c + 1..n {
            let s = 0.5 * (out[(r, c)] + out[(c, r)]);
            out[(r, c)] = s;
            out[(c, r)] = s;
        }
    }
}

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
