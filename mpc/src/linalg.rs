//! Small dense linear algebra on preallocated buffers (no allocation).
//!
//! faer 0.24 was measured against these kernels (issue 15 §4, `bench/linalg` and the end-to-end
//! A/B in `docs/benchmarks.md`): faster on the legged models' larger isolated shapes, but 4-13 %
//! slower end to end on every legged MPC iteration (walk14 1.13, reach22 1.06-1.08, avoid22
//! 1.06 with faer above size thresholds, 2026-12-21), and slower on every arm shape (1.2-1.65x):
//! so every kernel stays hand-written.

use nalgebra::{DMatrix, DVector, Dim, Matrix, RawStorage, RawStorageMut};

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

/// Above this many multiply-adds, [`gemm`] hands over to matrixmultiply (packing pays off only
/// for products larger than the OCP's, which all fit in L1/L2).
const LARGE_GEMM: usize = 1 << 20;

/// Largest `m * k` of a transposed left operand that [`gemm`] copies to the stack (so that the
/// register-blocked kernel, which needs unit-stride columns of `op(A)`, can run on it).
const STACK_TRANSPOSE: usize = 4096;

/// True when the CPU has AVX2 and FMA (checked at run time: the default x86-64 target is SSE2
/// only, and the kernels are twice as fast with 4-wide fused multiply-adds). The same path is
/// taken on every thread, so results do not depend on the thread count.
#[inline]
pub(crate) fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One `MR x NR` block of `C = beta C + alpha A B`: `A` has unit row stride and column stride
/// `csa`, `B` strides `(rsb, csb)`, `C` unit row stride and column stride `csc`. The block of C
/// stays in registers over the whole inner dimension.
///
/// # Safety
/// Every `a[i + l csa]` (i < MR, l < k), `b[l rsb + j csb]` (l < k, j < NR) and `c[i + j csc]`
/// must be in bounds, and `c` must not alias `a` or `b`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_block<const MR: usize, const NR: usize, const FMA: bool>(
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    let mut acc = [[0.0f64; MR]; NR];
    for l in 0..k {
        let ap = a.add(l * csa);
        let mut av = [0.0f64; MR];
        for (i, x) in av.iter_mut().enumerate() {
            *x = *ap.add(i);
        }
        let bp = b.add(l * rsb);
        for (j, accj) in acc.iter_mut().enumerate() {
            let bv = *bp.add(j * csb);
            for i in 0..MR {
                accj[i] = if FMA { bv.mul_add(av[i], accj[i]) } else { accj[i] + bv * av[i] };
            }
        }
    }
    for (j, accj) in acc.iter().enumerate() {
        let cp = c.add(j * csc);
        for (i, x) in accj.iter().enumerate() {
            let p = cp.add(i);
            *p = if beta == 0.0 {
                alpha * x
            } else if beta == 1.0 {
                *p + alpha * x
            } else {
                beta * *p + alpha * x
            };
        }
    }
}

/// [`gemm_block`] for `MR = 4 * MV` rows with explicit AVX2 FMA: the `MV x NR` accumulators
/// live in ymm registers over the whole inner dimension.
///
/// # Safety
/// As [`gemm_block`]; the CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_block_avx<const MV: usize, const NR: usize>(
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    use std::arch::x86_64::*;
    let mut acc = [[_mm256_setzero_pd(); MV]; NR];
    for l in 0..k {
        let ap = a.add(l * csa);
        let mut av = [_mm256_setzero_pd(); MV];
        for (v, x) in av.iter_mut().enumerate() {
            *x = _mm256_loadu_pd(ap.add(4 * v));
        }
        let bp = b.add(l * rsb);
        for (j, accj) in acc.iter_mut().enumerate() {
            let bv = _mm256_broadcast_sd(&*bp.add(j * csb));
            for v in 0..MV {
                accj[v] = _mm256_fmadd_pd(bv, av[v], accj[v]);
            }
        }
    }
    let al = _mm256_set1_pd(alpha);
    let be = _mm256_set1_pd(beta);
    for (j, accj) in acc.iter().enumerate() {
        let cp = c.add(j * csc);
        for (v, x) in accj.iter().enumerate() {
            let p = cp.add(4 * v);
            let r = if beta == 0.0 {
                _mm256_mul_pd(al, *x)
            } else if beta == 1.0 {
                _mm256_fmadd_pd(al, *x, _mm256_loadu_pd(p))
            } else {
                _mm256_fmadd_pd(al, *x, _mm256_mul_pd(be, _mm256_loadu_pd(p)))
            };
            _mm256_storeu_pd(p, r);
        }
    }
}

/// [`gemm_panel`] with the AVX2 blocks for 8 and 4 rows.
///
/// # Safety
/// As [`gemm_panel`]; the CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_panel_avx<const NR: usize>(
    m: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    let mut i = 0;
    while i + 8 <= m {
        gemm_block_avx::<2, NR>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
        i += 8;
    }
    if m - i >= 4 {
        gemm_block_avx::<1, NR>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
        i += 4;
    }
    if m - i >= 2 {
        gemm_block::<2, NR, true>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
        i += 2;
    }
    if m - i == 1 {
        gemm_block::<1, NR, true>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
    }
}

/// `NR` columns of C, row blocks of 8, 4, 2 and 1.
///
/// # Safety
/// As [`gemm_block`] for the whole `m x NR` panel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_panel<const NR: usize, const FMA: bool>(
    m: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    let mut i = 0;
    while i + 8 <= m {
        gemm_block::<8, NR, FMA>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
        i += 8;
    }
    if m - i >= 4 {
        gemm_block::<4, NR, FMA>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
        i += 4;
    }
    if m - i >= 2 {
        gemm_block::<2, NR, FMA>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
        i += 2;
    }
    if m - i == 1 {
        gemm_block::<1, NR, FMA>(k, alpha, a.add(i), csa, b, rsb, csb, beta, c.add(i), csc);
    }
}

/// The whole product, in panels of 4, 2 and 1 columns.
///
/// # Safety
/// As [`gemm_block`] for the whole `m x n` product.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_small<const FMA: bool>(
    m: usize,
    n: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    let mut j = 0;
    while j + 4 <= n {
        gemm_panel::<4, FMA>(m, k, alpha, a, csa, b.add(j * csb), rsb, csb, beta, c.add(j * csc), csc);
        j += 4;
    }
    if n - j >= 2 {
        gemm_panel::<2, FMA>(m, k, alpha, a, csa, b.add(j * csb), rsb, csb, beta, c.add(j * csc), csc);
        j += 2;
    }
    if n - j == 1 {
        gemm_panel::<1, FMA>(m, k, alpha, a, csa, b.add(j * csb), rsb, csb, beta, c.add(j * csc), csc);
    }
}

/// [`gemm_small`] compiled for AVX2 + FMA.
///
/// # Safety
/// As [`gemm_small`]; the CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_small_fma(
    m: usize,
    n: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    let mut j = 0;
    while j + 4 <= n {
        gemm_panel_avx::<4>(m, k, alpha, a, csa, b.add(j * csb), rsb, csb, beta, c.add(j * csc), csc);
        j += 4;
    }
    if n - j >= 2 {
        gemm_panel_avx::<2>(m, k, alpha, a, csa, b.add(j * csb), rsb, csb, beta, c.add(j * csc), csc);
        j += 2;
    }
    if n - j == 1 {
        gemm_panel_avx::<1>(m, k, alpha, a, csa, b.add(j * csb), rsb, csb, beta, c.add(j * csc), csc);
    }
}

/// Dispatches [`gemm_small`] on the CPU features.
///
/// # Safety
/// As [`gemm_small`].
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_small_dispatch(
    m: usize,
    n: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    csa: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    beta: f64,
    c: *mut f64,
    csc: usize,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            return gemm_small_fma(m, n, k, alpha, a, csa, b, rsb, csb, beta, c, csc);
        }
    }
    gemm_small::<false>(m, n, k, alpha, a, csa, b, rsb, csb, beta, c, csc)
}

/// `C = alpha op(A) op(B) + beta C`, where `op` transposes when the flag is set (transposition
/// is a stride swap). The OCP's products (at most 56 x 56) run in a register-blocked kernel
/// with 4-wide FMAs when the CPU has them; `op(A)` with non-unit row stride is first copied
/// transposed to the stack. Larger products go through matrixmultiply. `beta == 0` does not read
/// `C`. faer 0.24's `matmul` is faster from ~20 x 20 x 20 (16 transposed): `bench/linalg`
/// measured it at 0.43-0.96 of this kernel on the legs14 and wb22 backward-pass shapes and 1.2-1.5
/// times slower on the arm's; the switch is left to a change measured end to end.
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
    if csr == 1 && m * n * k <= LARGE_GEMM {
        let pa = a.as_slice_raw();
        let pb = b.as_slice_raw();
        let pc = c.as_mut_slice_raw();
        if rsa == 1 {
            // SAFETY: the shapes were checked, the strides are the matrices' own (so every index
            // the kernel forms is reachable from the start of each storage) and `c` is uniquely
            // borrowed, hence does not alias `a` or `b`.
            unsafe { gemm_small_dispatch(m, n, k, alpha, pa.as_ptr(), csa, pb.as_ptr(), rsb, csb, beta, pc.as_mut_ptr(), csc) };
            return;
        }
        if csa == 1 && m * k <= STACK_TRANSPOSE {
            // op(A) is row-major: copy it column-major (m x k) first.
            // Uninitialised: zeroing the whole buffer would cost more than the product; only the
            // m * k entries written here are read.
            let mut buf = std::mem::MaybeUninit::<[f64; STACK_TRANSPOSE]>::uninit();
            let bp = buf.as_mut_ptr() as *mut f64;
            for l in 0..k {
                for i in 0..m {
                    // SAFETY: i + l m < m k <= STACK_TRANSPOSE.
                    unsafe { bp.add(i + l * m).write(pa[i * rsa + l]) };
                }
            }
            // SAFETY: as above; the first m * k entries of `buf` (all initialised) hold the
            // m x k operand with column stride m.
            unsafe { gemm_small_dispatch(m, n, k, alpha, bp, m, pb.as_ptr(), rsb, csb, beta, pc.as_mut_ptr(), csc) };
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

/// `X <- X L^-T` (`forward`) or `X <- X L^-1` (backward), for the `rows x n` column-major
/// block `x` (leading dimension `rows`) and the lower-triangular `n x n` factor `l` of
/// [`llt_in_place`] (column-major, leading dimension `ldl`, `1 / L_jj` on its diagonal): column
/// axpys over the contiguous columns of `x`.
///
/// # Safety
/// `x` must hold `rows * n` entries and `l` `(n - 1) * ldl + n`.
#[inline(always)]
unsafe fn trsm_right<const FMA: bool>(l: *const f64, ldl: usize, x: *mut f64, rows: usize, n: usize, forward: bool) {
    let col = |j: usize| x.add(j * rows);
    let axpy = |dst: *mut f64, src: *const f64, a: f64| {
        for r in 0..rows {
            let d = dst.add(r);
            *d = if FMA { (-a).mul_add(*src.add(r), *d) } else { *d - a * *src.add(r) };
        }
    };
    if forward {
        // X[:, j] = (X[:, j] - sum_{i<j} L[j, i] X[:, i]) / L[j, j]
        for j in 0..n {
            for i in 0..j {
                axpy(col(j), col(i), *l.add(j + i * ldl));
            }
            let inv = *l.add(j + j * ldl);
            for r in 0..rows {
                *col(j).add(r) *= inv;
            }
        }
    } else {
        // X[:, j] = (X[:, j] - sum_{i>j} L[i, j] X[:, i]) / L[j, j]
        for j in (0..n).rev() {
            for i in j + 1..n {
                axpy(col(j), col(i), *l.add(i + j * ldl));
            }
            let inv = *l.add(j + j * ldl);
            for r in 0..rows {
                *col(j).add(r) *= inv;
            }
        }
    }
}

/// [`trsm_right`] compiled for AVX2 + FMA.
///
/// # Safety
/// As [`trsm_right`]; the CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn trsm_right_fma(l: *const f64, ldl: usize, x: *mut f64, rows: usize, n: usize, forward: bool) {
    trsm_right::<true>(l, ldl, x, rows, n, forward)
}

/// Right triangular solves with a Cholesky factor `l` (lower, `n x n`, from [`llt_in_place`])
/// on the first `n` columns of `x`: `X <- X L^-T` when `transposed`, else `X <- X L^-1`.
#[inline(always)]
pub fn solve_right_lower(l: &DMatrix<f64>, x: &mut DMatrix<f64>, transposed: bool) {
    let n = l.nrows();
    let rows = x.nrows();
    assert!(l.ncols() == n && x.ncols() >= n, "solve_right_lower: inconsistent shapes (internal invariant)");
    if n == 0 || rows == 0 {
        return;
    }
    let (lp, xp) = (l.as_slice().as_ptr(), x.as_mut_slice().as_mut_ptr());
    // SAFETY: `l` is n x n with leading dimension n and `x` holds at least rows * n entries.
    unsafe {
        #[cfg(target_arch = "x86_64")]
        {
            if has_fma() {
                return trsm_right_fma(lp, n, xp, rows, n, transposed);
            }
        }
        trsm_right::<false>(lp, n, xp, rows, n, transposed)
    }
}

/// Symmetrises `q` and `v` (both `n x n`, column-major) in one pass over their strict lower
/// triangles, `s = (a_rc + a_cr) / 2`, and adds `shift` to the diagonal of `v`. Returns whether
/// every entry of `v` is finite.
#[inline(always)]
pub fn symmetrize_pair(q: &mut DMatrix<f64>, v: &mut DMatrix<f64>, shift: f64) -> bool {
    let n = v.nrows();
    assert!(v.shape() == (n, n) && q.shape() == (n, n), "symmetrize_pair: inconsistent shapes (internal invariant)");
    let (qs, vs) = (q.as_mut_slice(), v.as_mut_slice());
    let mut finite = true;
    for c in 0..n {
        for r in c + 1..n {
            let (a, b) = (r + c * n, c + r * n);
            // SAFETY: r, c < n, so both indices are below n * n = len.
            unsafe {
                let s = 0.5 * (*qs.get_unchecked(a) + *qs.get_unchecked(b));
                *qs.get_unchecked_mut(a) = s;
                *qs.get_unchecked_mut(b) = s;
                let s = 0.5 * (*vs.get_unchecked(a) + *vs.get_unchecked(b));
                *vs.get_unchecked_mut(a) = s;
                *vs.get_unchecked_mut(b) = s;
                finite &= s.is_finite();
            }
        }
        let d = &mut vs[c + c * n];
        *d += shift;
        finite &= d.is_finite();
    }
    finite
}

/// `dst = src^T` (`dst` must be `src.ncols() x src.nrows()`).
#[inline(always)]
pub fn transpose_into<R: Dim, C: Dim, S: RawStorage<f64, R, C>, R2: Dim, C2: Dim, S2: RawStorageMut<f64, R2, C2>>(
    src: &Matrix<f64, R, C, S>,
    dst: &mut Matrix<f64, R2, C2, S2>,
) {
    let (r, c) = src.shape();
    assert!(dst.shape() == (c, r), "transpose_into: inconsistent shapes (internal invariant)");
    for j in 0..c {
        for i in 0..r {
            // SAFETY: (i, j) is inside src and (j, i) inside dst, checked above.
            unsafe { *dst.get_unchecked_mut((j, i)) = *src.get_unchecked((i, j)) };
        }
    }
}

/// Inverse of an SPD matrix from its Cholesky factor `l` ([`llt_in_place`]), into `out` (full,
/// symmetrised).
pub fn llt_inverse(l: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    let n = l.nrows();
    memmo_dynamics::linalg::llt_inverse(n, l.as_slice(), out.as_mut_slice());
    // symmetrise the rounding
    for c in 0..n {
        for r in c + 1..n {
            let s = 0.5 * (out[(r, c)] + out[(c, r)]);
            out[(r, c)] = s;
            out[(c, r)] = s;
        }
    }
}

/// In-place Cholesky `A = L L^T` in memmo's one convention
/// ([`memmo_dynamics::linalg::llt_in_place`]): the strict lower triangle receives `L`, the
/// diagonal `1 / L_ii`; the strict upper triangle is left untouched. Returns false when `A` is
/// not positive definite.
#[inline(always)]
pub fn llt_in_place(a: &mut DMatrix<f64>) -> bool {
    let n = a.nrows();
    memmo_dynamics::linalg::llt_in_place(n, a.as_mut_slice(), 0.0)
}

/// Solves `L L^T x = b` in place, `l` from [`llt_in_place`].
#[inline(always)]
pub fn llt_solve(l: &DMatrix<f64>, x: &mut [f64]) {
    memmo_dynamics::linalg::llt_solve_in_place(l.nrows(), l.as_slice(), x)
}

/// Solves `L L^T X = B` in place for every column of `x`.
pub fn llt_solve_columns(l: &DMatrix<f64>, x: &mut DMatrix<f64>) {
    let n = l.nrows();
    for c in 0..x.ncols() {
        let col = &mut x.as_mut_slice()[c * n..(c + 1) * n];
        llt_solve(l, col);
    }
}

/// `dst = src` for matrices of the same shape, as one slice copy (nalgebra's `copy_from` walks
/// element by element).
#[inline(always)]
pub fn copy_into<R: Dim, C: Dim>(dst: &mut nalgebra::OMatrix<f64, R, C>, src: &nalgebra::OMatrix<f64, R, C>)
where
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<R, C>,
{
    dst.as_mut_slice().copy_from_slice(src.as_slice());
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kernel path (row/column remainders, transposes, views, beta 0/1/other, the stack
    /// transpose and matrixmultiply) against nalgebra's product.
    #[test]
    fn gemm_matches_nalgebra() {
        let f = |r: usize, c: usize, s: f64| DMatrix::from_fn(r, c, |i, j| ((i * 13 + j * 7) as f64 * s).sin());
        for &(m, k, n) in &[(1, 1, 1), (3, 2, 5), (12, 6, 12), (7, 9, 3), (56, 28, 56), (22, 28, 22), (40, 20, 14), (9, 70, 11), (130, 90, 100)] {
            for &(ta, tb) in &[(false, false), (true, false), (false, true), (true, true)] {
                for &beta in &[0.0, 1.0, -0.5] {
                    let a = if ta { f(k, m, 0.31) } else { f(m, k, 0.31) };
                    let b = if tb { f(n, k, 0.17) } else { f(k, n, 0.17) };
                    let c0 = f(m, n, 0.05);
                    let oa = if ta { a.transpose() } else { a.clone() };
                    let ob = if tb { b.transpose() } else { b.clone() };
                    let expect = &oa * &ob * 1.5 + &c0 * beta;
                    let mut c = c0.clone();
                    gemm(1.5, &a, ta, &b, tb, beta, &mut c);
                    let err = (&c - &expect).amax();
                    assert!(err < 1e-11 * k as f64, "m {m} k {k} n {n} ta {ta} tb {tb} beta {beta}: {err}");
                    // into a view of a larger matrix
                    let mut big = DMatrix::from_element(m + 3, n + 2, 7.0);
                    big.view_mut((1, 2), (m, n)).copy_from(&c0);
                    gemm(1.5, &a, ta, &b, tb, beta, &mut big.view_mut((1, 2), (m, n)));
                    let err = (big.view((1, 2), (m, n)) - &expect).amax();
                    assert!(err < 1e-11 * k as f64 && big[(0, 0)] == 7.0 && big[(m + 2, n + 1)] == 7.0, "view: {err}");
                }
            }
        }
    }
}
