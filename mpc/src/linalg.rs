//! Small dense linear algebra on preallocated buffers (no allocation).

use nalgebra::{DMatrix, DVector, Dim, Matrix, RawStorage, RawStorageMut};

/// Below this many multiply-adds, [`gemm`] uses plain loops instead of matrixmultiply.
const SMALL_GEMM: usize = 4096;

trait RawSlice {
    fn as_slice_raw(&self) -> &[f64];
}

trait RawSliceMut {
    fn as_mut_slice_raw(&mut self) -> &mut [f64];
}

impl<R: Dim, C: Dim, S: RawStorageMut<f64, R, C>> RawSliceMut for Matrix<f64, R, C, S> {
    fn as_mut_slice_raw(&mut self) -> &mut [f64] {
        let (nr, nc) = self.shape();
        if nr == 0 || nc == 0 {
            return &mut [];
        }
        let (rs, cs) = self.strides();
        let len = (nr - 1) * rs + (nc - 1) * cs + 1;
        // SAFETY: as for `as_slice_raw`; the matrix is uniquely borrowed.
        unsafe { std::slice::from_raw_parts_mut(self.as_mut_ptr(), len) }
    }
}

impl<R: Dim, C: Dim, S: RawStorage<f64, R, C>> RawSlice for Matrix<f64, R, C, S> {
    /// The storage as a flat slice covering every element the strides can reach.
    fn as_slice_raw(&self) -> &[f64] {
        let (nr, nc) = self.shape();
        if nr == 0 || nc == 0 {
            return &[];
        }
        let (rs, cs) = self.strides();
        let len = (nr - 1) * rs + (nc - 1) * cs + 1;
        // SAFETY: the last reachable element is at (nr-1)*rs + (nc-1)*cs from the start of the
        // storage, which belongs to this matrix (or view of a larger one).
        unsafe { std::slice::from_raw_parts(self.as_ptr(), len) }
    }
}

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
    if m * n * k <= SMALL_GEMM && csr == 1 {
        // Packing overhead dominates for tiny products (the arm's 12 x 12 blocks): loops over
        // contiguous columns, which the compiler vectorises.
        let (pa, pb) = (a.as_slice_raw(), b.as_slice_raw());
        let pc = c.as_mut_slice_raw();
        if rsa == 1 && rsb == 1 {
            // C[:, j] = beta C[:, j] + alpha sum_l A[:, l] B[l, j]
            for j in 0..n {
                let cj = &mut pc[j * csc..j * csc + m];
                if beta == 0.0 {
                    cj.fill(0.0);
                } else if beta != 1.0 {
                    cj.iter_mut().for_each(|x| *x *= beta);
                }
                for l in 0..k {
                    let blj = alpha * pb[l + j * csb];
                    let al = &pa[l * csa..l * csa + m];
                    for (x, y) in cj.iter_mut().zip(al) {
                        *x += blj * y;
                    }
                }
            }
            return;
        }
        if csa == 1 && rsb == 1 {
            // A^T B: C[i, j] = dot(A[:, i], B[:, j]) with contiguous columns
            for j in 0..n {
                let bj = &pb[j * csb..j * csb + k];
                for i in 0..m {
                    let ai = &pa[i * rsa..i * rsa + k];
                    let acc: f64 = ai.iter().zip(bj).map(|(x, y)| x * y).sum();
                    let cij = &mut pc[i + j * csc];
                    *cij = if beta == 0.0 { alpha * acc } else { beta * *cij + alpha * acc };
                }
            }
            return;
        }
    }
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
