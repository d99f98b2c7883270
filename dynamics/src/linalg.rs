//! Small dense kernels on column-major slices, without allocation (nalgebra's GEMM goes
//! through `matrixmultiply`, which allocates its packing buffers on every call). The products
//! are blocked by four columns of `A` so that each output element is loaded and stored once per
//! four multiply-adds; the inner loops are plain slice loops that LLVM vectorises.
//!
//! faer 0.24 was measured against these kernels (issue 15 §4, `bench/linalg` and the end-to-end
//! A/B in `docs/benchmarks.md`): faster on the legged models' larger isolated shapes, but 4-13 %
//! slower end to end on every legged MPC iteration (walk14 1.13, reach22 1.06-1.08, avoid22
//! 1.06 with faer above size thresholds, 2026-12-21), and slower on every arm shape (1.2-1.65x):
//! so every kernel stays hand-written.

/// True when the CPU has AVX2 and FMA (checked at run time: the default x86-64 target is SSE2
/// only). The same kernel is taken on every thread, so results do not depend on the thread
/// count.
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

/// `c + x b`, fused when `FMA` (only instantiated with `FMA` inside AVX2+FMA code, where
/// `mul_add` is one instruction).
#[inline(always)]
fn madd<const FMA: bool>(c: f64, x: f64, b: f64) -> f64 {
    if FMA {
        x.mul_add(b, c)
    } else {
        c + x * b
    }
}

/// `c_j += alpha * sum_{t} a_{p_t} * b[p_t]` for the (up to four) columns `p_t` of `a` listed in
/// `ps` (`m` rows each), `b` the matching coefficients.
#[inline(always)]
fn axpy4<const FMA: bool>(m: usize, a: &[f64], ps: &[usize], coef: &[f64], cj: &mut [f64]) {
    let cj = &mut cj[..m];
    match ps.len() {
        4 => {
            let (a0, a1, a2, a3) = (&a[ps[0] * m..][..m], &a[ps[1] * m..][..m], &a[ps[2] * m..][..m], &a[ps[3] * m..][..m]);
            let (b0, b1, b2, b3) = (coef[0], coef[1], coef[2], coef[3]);
            for ((((c, x0), x1), x2), x3) in cj.iter_mut().zip(a0).zip(a1).zip(a2).zip(a3) {
                *c = if FMA {
                    madd::<FMA>(madd::<FMA>(madd::<FMA>(madd::<FMA>(*c, *x0, b0), *x1, b1), *x2, b2), *x3, b3)
                } else {
                    *c + (x0 * b0 + x1 * b1 + x2 * b2 + x3 * b3)
                };
            }
        }
        3 => {
            let (a0, a1, a2) = (&a[ps[0] * m..][..m], &a[ps[1] * m..][..m], &a[ps[2] * m..][..m]);
            let (b0, b1, b2) = (coef[0], coef[1], coef[2]);
            for (((c, x0), x1), x2) in cj.iter_mut().zip(a0).zip(a1).zip(a2) {
                *c = if FMA { madd::<FMA>(madd::<FMA>(madd::<FMA>(*c, *x0, b0), *x1, b1), *x2, b2) } else { *c + (x0 * b0 + x1 * b1 + x2 * b2) };
            }
        }
        2 => {
            let (a0, a1) = (&a[ps[0] * m..][..m], &a[ps[1] * m..][..m]);
            let (b0, b1) = (coef[0], coef[1]);
            for ((c, x0), x1) in cj.iter_mut().zip(a0).zip(a1) {
                *c = if FMA { madd::<FMA>(madd::<FMA>(*c, *x0, b0), *x1, b1) } else { *c + (x0 * b0 + x1 * b1) };
            }
        }
        1 => {
            let a0 = &a[ps[0] * m..][..m];
            let b0 = coef[0];
            for (c, x0) in cj.iter_mut().zip(a0) {
                *c = madd::<FMA>(*c, *x0, b0);
            }
        }
        _ => {}
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_impl<const FMA: bool>(m: usize, k: usize, n: usize, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    let a = &a[..m * k];
    let b = &b[..k * n];
    let mut ps = [0usize; 4];
    let mut coef = [0.0; 4];
    for (j, cj) in c[..m * n].chunks_exact_mut(m).enumerate() {
        if beta == 0.0 {
            cj.fill(0.0);
        }
        let bj = &b[j * k..(j + 1) * k];
        let mut p = 0;
        while p < k {
            let t = (k - p).min(4);
            for s in 0..t {
                ps[s] = p + s;
                coef[s] = alpha * bj[p + s];
            }
            axpy4::<FMA>(m, a, &ps[..t], &coef[..t], cj);
            p += t;
        }
    }
}

/// [`gemm_impl`] compiled for AVX2 + FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_fma(m: usize, k: usize, n: usize, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    gemm_impl::<true>(m, k, n, alpha, a, b, beta, c)
}

/// `C = beta C + alpha A B` with `A` `m x k`, `B` `k x n`, `C` `m x n`, all column-major and
/// contiguous (`beta` is 0 or 1). On the contact derivatives' products (12 x 12 . 12 x nv and
/// nv x 12 . 12 x nv, nv = 20, 28) faer 0.24's `matmul` took 0.37-0.57 of this kernel's time
/// (`bench/linalg`); the switch is left to a change measured end to end.
#[allow(clippy::too_many_arguments)]
pub fn gemm(m: usize, k: usize, n: usize, alpha: f64, a: &[f64], b: &[f64], beta: f64, c: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return unsafe { gemm_fma(m, k, n, alpha, a, b, beta, c) };
        }
    }
    gemm_impl::<false>(m, k, n, alpha, a, b, beta, c)
}

/// [`gemm_sparse_b_impl`] for a compile-time row count: each column of `C` stays in registers
/// over its nonzero rows of `B` (the fixed-base arms' nv = 6-8, where a runtime-length loop
/// spends more on its remainder than on the product). The same fused sequence per element as
/// the four-column path, so the same results.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_sparse_b_fixed<'r, const M: usize, F: Fn(usize) -> &'r [usize]>(
    k: usize,
    n: usize,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    rows: F,
) {
    let a = &a[..M * k];
    let b = &b[..k * n];
    for (j, cj) in c[..M * n].chunks_exact_mut(M).enumerate() {
        let mut acc = [0.0; M];
        if beta != 0.0 {
            acc.copy_from_slice(cj);
        }
        let bj = &b[j * k..(j + 1) * k];
        for &r in rows(j) {
            let s = alpha * bj[r];
            for (x, y) in acc.iter_mut().zip(&a[r * M..(r + 1) * M]) {
                *x = madd::<true>(*x, *y, s);
            }
        }
        cj.copy_from_slice(&acc);
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_sparse_b_impl<'r, const FMA: bool, F: Fn(usize) -> &'r [usize]>(
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    rows: F,
) {
    if FMA {
        match m {
            6 => return gemm_sparse_b_fixed::<6, F>(k, n, alpha, a, b, beta, c, rows),
            7 => return gemm_sparse_b_fixed::<7, F>(k, n, alpha, a, b, beta, c, rows),
            8 => return gemm_sparse_b_fixed::<8, F>(k, n, alpha, a, b, beta, c, rows),
            _ => {}
        }
    }
    let a = &a[..m * k];
    let b = &b[..k * n];
    let mut coef = [0.0; 4];
    for (j, cj) in c[..m * n].chunks_exact_mut(m).enumerate() {
        if beta == 0.0 {
            cj.fill(0.0);
        }
        let bj = &b[j * k..(j + 1) * k];
        for chunk in rows(j).chunks(4) {
            for (s, &r) in chunk.iter().enumerate() {
                coef[s] = alpha * bj[r];
            }
            axpy4::<FMA>(m, a, chunk, &coef[..chunk.len()], cj);
        }
    }
}

/// [`gemm_sparse_b_impl`] compiled for AVX2 + FMA.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_sparse_b_fma<'r, F: Fn(usize) -> &'r [usize]>(
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    rows: F,
) {
    gemm_sparse_b_impl::<true, F>(m, k, n, alpha, a, b, beta, c, rows)
}

/// `C = beta C + alpha A B` where only the rows `rows(j)` of column `j` of `B` are nonzero.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_sparse_b<'r, F: Fn(usize) -> &'r [usize]>(
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    a: &[f64],
    b: &[f64],
    beta: f64,
    c: &mut [f64],
    rows: F,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return unsafe { gemm_sparse_b_fma(m, k, n, alpha, a, b, beta, c, rows) };
        }
    }
    gemm_sparse_b_impl::<false, F>(m, k, n, alpha, a, b, beta, c, rows)
}

/// `a . b` with four partial sums (a sequential sum is latency-bound and cannot be
/// vectorised without reassociation).
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut s = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        s[0] += x[0] * y[0];
        s[1] += x[1] * y[1];
        s[2] += x[2] * y[2];
        s[3] += x[3] * y[3];
    }
    let mut t = (s[0] + s[2]) + (s[1] + s[3]);
    for (x, y) in ra.iter().zip(rb) {
        t += x * y;
    }
    t
}

/// The tree's sparsity pattern of an `nv x nv` matrix such as `M` or `dtau/dq`, by columns:
/// column `j` has the ancestors of dof `j` and the dofs `j..end` of its subtree.
#[derive(Clone, Debug, Default)]
pub struct TreePattern {
    offsets: Vec<usize>,
    rows: Vec<usize>,
}

impl TreePattern {
    /// The pattern of `model`.
    pub fn new(model: &crate::model::Model) -> Self {
        let mut offsets = Vec::with_capacity(model.nv + 1);
        let mut rows = Vec::new();
        offsets.push(0);
        for j in 0..model.nv {
            let mut row = model.parents_from_row[j];
            while let Some(r) = row {
                rows.push(r);
                row = model.parents_from_row[r];
            }
            rows.extend(j..crate::crba::subtree_end(model, j));
            offsets.push(rows.len());
        }
        Self { offsets, rows }
    }

    /// Rows of column `j`.
    #[inline(always)]
    pub fn column(&self, j: usize) -> &[usize] {
        &self.rows[self.offsets[j]..self.offsets[j + 1]]
    }
}

/// In-place Cholesky `A = L L^T` of a small dense SPD `n x n` matrix (column-major): the strict
/// lower triangle of `a` receives `L` and its diagonal `1 / L_ii` (so that the solves multiply);
/// the strict upper triangle is not touched. False when a pivot is `<= min_pivot` or not finite.
/// This is memmo's one Cholesky convention (`memmo_mpc::linalg` wraps it).
///
/// faer 0.24's `cholesky_in_place` is faster from order 12 (`bench/linalg`: 0.54-0.87 of this
/// loop at 12-22, 1.65 times slower at 6); switching is left to a change measured end to end.
#[inline(always)]
pub fn llt_in_place(n: usize, a: &mut [f64], min_pivot: f64) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[k * n + j] * a[k * n + j];
        }
        if !(d > min_pivot) || !d.is_finite() {
            return false;
        }
        let inv = 1.0 / d.sqrt();
        a[j * n + j] = inv;
        for i in j + 1..n {
            let mut s = a[j * n + i];
            for k in 0..j {
                s -= a[k * n + i] * a[k * n + j];
            }
            a[j * n + i] = s * inv;
        }
    }
    true
}

/// Solves `L L^T x = b` in place with the factor of [`llt_in_place`].
#[inline(always)]
pub fn llt_solve_in_place(n: usize, l: &[f64], x: &mut [f64]) {
    let x = &mut x[..n];
    for i in 0..n {
        let mut s = x[i];
        for k in 0..i {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s * l[i * n + i];
    }
    for i in (0..n).rev() {
        let s = x[i] - dot(&l[i * n + i + 1..i * n + n], &x[i + 1..]);
        x[i] = s * l[i * n + i];
    }
}

/// `inv = (L L^T)^-1` (full) from the factor of [`llt_in_place`].
pub fn llt_inverse(n: usize, l: &[f64], inv: &mut [f64]) {
    for (c, col) in inv[..n * n].chunks_exact_mut(n).enumerate() {
        col.fill(0.0);
        col[c] = 1.0;
        llt_solve_in_place(n, l, col);
    }
}
