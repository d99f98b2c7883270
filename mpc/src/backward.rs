//! The Riccati step of the backward pass, exploiting the structure of Euler-integrated
//! multibody dynamics instead of Crocoddyl's dense products.
//!
//! With `a_x = da/dx` (nv x ndx), `a_u = da/du` (nv x nu) and the block-diagonal configuration
//! Jacobians `Jq = d(q (+) w)/dq`, `Jv = d(q (+) w)/dw` of the integrator, the discrete
//! Jacobians are
//!
//! ```text
//! Fx = E + B a_x,  Fu = B a_u,  E = [Jq  dt Jv; 0  I],  B = [dt^2 Jv; dt I]
//! ```
//!
//! so, for a symmetric `V`, with `W = V B`, `S = B^T V B`, `M = E^T V B`:
//!
//! ```text
//! Fx^T V Fx = E^T V E + X + X^T,   X = (M + a_x^T S / 2) a_x
//! Fx^T V Fu = (M + a_x^T S) a_u,   Fu^T V Fu = a_u^T S a_u
//! ```
//!
//! `E^T V E`, `W`, `S` and `M` cost O(ndx^2) (the blocks of `Jq`, `Jv` are identities or
//! scalars for 1-DoF joints), and the remaining products have an inner dimension nv instead of
//! ndx: about 2.5x fewer multiply-adds than `Fx^T V Fx`, `Fx^T V Fu`, `Fu^T V Fu`.

use crate::integrator::ActionData;
use crate::linalg::{copy_into, gemm, transpose_into};
use memmo_dynamics::Model;
use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector, Dyn};

/// A diagonal block of the configuration Jacobians (one per joint).
#[derive(Clone, Copy, Debug)]
struct Block {
    iv: usize,
    n: usize,
}

/// Buffers of the structured Riccati step (one per solver; the step is sequential).
#[derive(Debug)]
pub(crate) struct RiccatiWork {
    blocks: Vec<Block>,
    nv: usize,
    /// `V B` (ndx x nv).
    w: DMatrix<f64>,
    /// `B^T V B` (nv x nv).
    s: DMatrix<f64>,
    /// `E^T V B` (ndx x nv), then `M + a_x^T S / 2`.
    m: DMatrix<f64>,
    /// `V E` (ndx x ndx), then `X`.
    ve: DMatrix<f64>,
    /// `a_x^T` (ndx x nv).
    at: DMatrix<f64>,
    /// `M + a_x^T S = (B^T V Fx)^T` (ndx x nv).
    gt: DMatrix<f64>,
    /// `S a_u` (nv x nu).
    z: DMatrix<f64>,
    /// `a_u^T` (nu x nv).
    aut: DMatrix<f64>,
    /// `B^T Vx'` (nv).
    bvx: DVector<f64>,
    /// Diagonal scratch (nv).
    diag: Vec<f64>,
}

impl RiccatiWork {
    /// Buffers for a model (`numax`: the largest control dimension of the problem).
    pub(crate) fn new(model: &Model, numax: usize) -> Self {
        let nv = model.nv;
        let ndx = 2 * nv;
        let blocks = model.joints.iter().skip(1).map(|j| Block { iv: j.idx_v, n: j.nv() }).filter(|b| b.n > 0).collect();
        Self {
            blocks,
            nv,
            w: DMatrix::zeros(ndx, nv),
            s: DMatrix::zeros(nv, nv),
            m: DMatrix::zeros(ndx, nv),
            ve: DMatrix::zeros(ndx, ndx),
            at: DMatrix::zeros(ndx, nv),
            gt: DMatrix::zeros(ndx, nv),
            z: DMatrix::zeros(nv, numax),
            aut: DMatrix::zeros(numax, nv),
            bvx: DVector::zeros(nv),
            diag: vec![0.0; nv],
        }
    }

    /// The Q function from the dense Jacobians `Fx`, `Fu` (Crocoddyl's products): for tiny
    /// state spaces (the fixed-base arm, ndx 12) a few 12 x 12 products cost less than the
    /// structured step's many O(ndx^2) passes. Same outputs as [`Self::q_function`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn q_function_dense(
        &mut self,
        d: &ActionData,
        vx: &DVector<f64>,
        vxx: &DMatrix<f64>,
        qx: &mut DVector<f64>,
        qxx: &mut DMatrix<f64>,
        qu: &mut DVector<f64>,
        qxu: &mut DMatrix<f64>,
        quu: &mut DMatrix<f64>,
    ) {
        let nu = qu.len();
        let (fx, fu) = (&d.fx, &d.fu);
        // Fx^T V in `ve`, then Qxx = Lxx + (Fx^T V) Fx, Qxu = Lxu + (Fx^T V) Fu
        gemm(1.0, fx, true, vxx, false, 0.0, &mut self.ve);
        copy_into(qxx, &d.lxx);
        gemm(1.0, &self.ve, false, fx, false, 1.0, qxx);
        copy_into(qx, &d.lx);
        qx.gemv_tr(1.0, fx, vx, 1.0);
        if nu > 0 {
            copy_into(qxu, &d.lxu);
            gemm(1.0, &self.ve, false, fu, false, 1.0, qxu);
            // Quu = Luu + Fu^T (V Fu), V Fu in the first nu columns of `gt` (nu <= nv)
            gemm(1.0, vxx, false, fu, false, 0.0, &mut self.gt.columns_mut(0, nu));
            copy_into(quu, &d.luu);
            gemm(1.0, fu, true, &self.gt.columns(0, nu), false, 1.0, quu);
            copy_into(qu, &d.lu);
            qu.gemv_tr(1.0, fu, vx, 1.0);
        }
    }

    /// The Q function of a running knot from the next value function `(vx, vxx)` (`vxx`
    /// symmetric): `qx`, `qxx` and, when `nu > 0`, `qu`, `qxu`, `quu` (not regularised).
    /// `qxx` is returned with the right symmetric part but is not symmetric: symmetrise it.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn q_function(
        &mut self,
        d: &ActionData,
        dt: f64,
        vx: &DVector<f64>,
        vxx: &DMatrix<f64>,
        qx: &mut DVector<f64>,
        qxx: &mut DMatrix<f64>,
        qu: &mut DVector<f64>,
        qxu: &mut DMatrix<f64>,
        quu: &mut DMatrix<f64>,
    ) {
        let nv = self.nv;
        let ndx = 2 * nv;
        let nu = qu.len();
        let (jq, jv) = (&d.jq, &d.jv);
        let (ax, au) = (&d.dam.fx, &d.dam.fu);
        let dt2 = dt * dt;
        let v = vxx.as_slice();
        let mut diag = std::mem::take(&mut self.diag);
        // W = V B = dt V[:, v] + dt^2 V[:, q] Jv
        let mut w = std::mem::take(&mut self.w);
        {
            let ws = w.as_mut_slice();
            ws.iter_mut().zip(&v[nv * ndx..]).for_each(|(x, y)| *x = dt * y);
            right_blocks(&self.blocks, jv, dt2, v, 0, ws, 0, ndx, true);
        }
        // S = B^T W = dt W[v, :] + dt^2 Jv^T W[q, :]
        let mut s = std::mem::take(&mut self.s);
        {
            let (ws, ss) = (w.as_slice(), s.as_mut_slice());
            for c in 0..nv {
                let wc = &ws[c * ndx..(c + 1) * ndx];
                ss[c * nv..(c + 1) * nv].iter_mut().zip(&wc[nv..]).for_each(|(x, y)| *x = dt * y);
            }
            left_blocks_t(&self.blocks, jv, dt2, ws, 0, ndx, ss, 0, nv, nv, true, &mut diag);
        }
        // M = E^T W: M[q, :] = Jq^T W[q, :], M[v, :] = W[v, :] + dt Jv^T W[q, :]
        let mut m = std::mem::take(&mut self.m);
        {
            let (ws, ms) = (w.as_slice(), m.as_mut_slice());
            for c in 0..nv {
                let wc = &ws[c * ndx..(c + 1) * ndx];
                ms[c * ndx + nv..(c + 1) * ndx].copy_from_slice(&wc[nv..]);
            }
            left_blocks_t(&self.blocks, jq, 1.0, ws, 0, ndx, ms, 0, ndx, nv, false, &mut diag);
            left_blocks_t(&self.blocks, jv, dt, ws, 0, ndx, ms, nv, ndx, nv, true, &mut diag);
        }
        // V E: [V[:, q] Jq, V[:, v] + dt V[:, q] Jv]; then Qxx = Lxx + E^T (V E)
        let mut ve = std::mem::take(&mut self.ve);
        {
            let vs = ve.as_mut_slice();
            vs[nv * ndx..].copy_from_slice(&v[nv * ndx..]);
            right_blocks(&self.blocks, jq, 1.0, v, 0, vs, 0, ndx, false);
            right_blocks(&self.blocks, jv, dt, v, 0, vs, nv, ndx, true);
        }
        copy_into(qxx, &d.lxx);
        {
            let (vs, qs) = (ve.as_slice(), qxx.as_mut_slice());
            for c in 0..ndx {
                let vc = &vs[c * ndx + nv..(c + 1) * ndx];
                qs[c * ndx + nv..(c + 1) * ndx].iter_mut().zip(vc).for_each(|(x, y)| *x += y);
            }
            left_blocks_t(&self.blocks, jq, 1.0, vs, 0, ndx, qs, 0, ndx, ndx, true, &mut diag);
            left_blocks_t(&self.blocks, jv, dt, vs, 0, ndx, qs, nv, ndx, ndx, true, &mut diag);
        }
        // a_x^T, then G^T = M + a_x^T S
        transpose_into(ax, &mut self.at);
        copy_into(&mut self.gt, &m);
        gemm(1.0, &self.at, false, &s, false, 1.0, &mut self.gt);
        // M + a_x^T S / 2 = (M + G^T) / 2, then X = (M + a_x^T S / 2) a_x: Qxx = Lxx + E^T V E
        // + X + X^T, whose symmetric part is that of Lxx + E^T V E + 2 X (the caller
        // symmetrises, which saves forming X^T).
        m.as_mut_slice().iter_mut().zip(self.gt.as_slice()).for_each(|(x, y)| *x = 0.5 * (*x + y));
        gemm(2.0, &m, false, ax, false, 1.0, qxx);
        // B^T vx and Qx = Lx + E^T vx + a_x^T B^T vx
        for k in 0..nv {
            self.bvx[k] = dt * vx[nv + k];
        }
        left_blocks_t(&self.blocks, jv, dt2, vx.as_slice(), 0, ndx, self.bvx.as_mut_slice(), 0, nv, 1, true, &mut diag);
        copy_into(qx, &d.lx);
        for k in 0..nv {
            qx[nv + k] += vx[nv + k];
        }
        left_blocks_t(&self.blocks, jq, 1.0, vx.as_slice(), 0, ndx, qx.as_mut_slice(), 0, ndx, 1, true, &mut diag);
        left_blocks_t(&self.blocks, jv, dt, vx.as_slice(), 0, ndx, qx.as_mut_slice(), nv, ndx, 1, true, &mut diag);
        qx.gemv(1.0, &self.at, &self.bvx, 1.0);
        if nu > 0 {
            // Qxu = Lxu + G^T a_u, Quu = Luu + a_u^T (S a_u), Qu = Lu + a_u^T B^T vx
            copy_into(qxu, &d.lxu);
            gemm(1.0, &self.gt, false, au, false, 1.0, qxu);
            let mut z = self.z.columns_mut(0, nu);
            gemm(1.0, &s, false, au, false, 0.0, &mut z);
            let mut aut = self.aut.rows_mut(0, nu);
            transpose_into(au, &mut aut);
            copy_into(quu, &d.luu);
            gemm(1.0, &aut, false, &self.z.columns(0, nu), false, 1.0, quu);
            copy_into(qu, &d.lu);
            qu.gemv(1.0, &self.aut.rows(0, nu), &self.bvx, 1.0);
        }
        self.diag = diag;
        self.w = w;
        self.s = s;
        self.m = m;
        self.ve = ve;
    }
}

/// `dst[:, c0 + b] (+)= scale * src[:, c0 + b] J_b` for every block `b` (columns of
/// column-major matrices with `ld` rows; `dst` and `src` are different buffers). 1-DoF blocks
/// scale whole columns; larger blocks (the free flyer's 6 x 6) are small products.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn right_blocks(blocks: &[Block], j: &DMatrix<f64>, scale: f64, src: &[f64], sc0: usize, dst: &mut [f64], dc0: usize, ld: usize, accumulate: bool) {
    for b in blocks {
        if b.n == 1 {
            let s = scale * j[(b.iv, b.iv)];
            let sc = &src[(sc0 + b.iv) * ld..(sc0 + b.iv + 1) * ld];
            let dcol = &mut dst[(dc0 + b.iv) * ld..(dc0 + b.iv + 1) * ld];
            if accumulate {
                dcol.iter_mut().zip(sc).for_each(|(d, x)| *d += s * x);
            } else {
                dcol.iter_mut().zip(sc).for_each(|(d, x)| *d = s * x);
            }
        } else {
            let sv = DMatrixView::from_slice(&src[(sc0 + b.iv) * ld..(sc0 + b.iv + b.n) * ld], ld, b.n);
            let mut dv = DMatrixViewMut::from_slice(&mut dst[(dc0 + b.iv) * ld..(dc0 + b.iv + b.n) * ld], ld, b.n);
            gemm(scale, &sv, false, &j.view((b.iv, b.iv), (b.n, b.n)), false, if accumulate { 1.0 } else { 0.0 }, &mut dv);
        }
    }
}

/// `dst[d0 + b, :] (+)= scale * J_b^T src[s0 + b, :]` for every block (rows of column-major
/// matrices with `ncols` columns and leading dimensions `lds`, `ldd`). The 1-DoF blocks form a
/// diagonal, applied to whole columns at once; `diag` is nv-long scratch.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn left_blocks_t(
    blocks: &[Block],
    j: &DMatrix<f64>,
    scale: f64,
    src: &[f64],
    s0: usize,
    lds: usize,
    dst: &mut [f64],
    d0: usize,
    ldd: usize,
    ncols: usize,
    accumulate: bool,
    diag: &mut [f64],
) {
    let nv = diag.len();
    let mut multi = false;
    for b in blocks {
        if b.n == 1 {
            diag[b.iv] = scale * j[(b.iv, b.iv)];
        } else {
            multi = true;
            diag[b.iv..b.iv + b.n].fill(0.0);
        }
    }
    for c in 0..ncols {
        let sc = &src[c * lds + s0..c * lds + s0 + nv];
        let dc = &mut dst[c * ldd + d0..c * ldd + d0 + nv];
        if accumulate {
            dc.iter_mut().zip(sc).zip(diag.iter()).for_each(|((d, x), s)| *d += s * x);
        } else {
            dc.iter_mut().zip(sc).zip(diag.iter()).for_each(|((d, x), s)| *d = s * x);
        }
    }
    if multi {
        // the multi-DoF blocks: dst[d0 + b, :] += scale J_b^T src[s0 + b, :] as small products
        // on strided row views
        for b in blocks.iter().filter(|b| b.n > 1) {
            let n = b.n;
            let (so, dof) = (s0 + b.iv, d0 + b.iv);
            let slen = (ncols - 1) * lds + n;
            let dlen = (ncols - 1) * ldd + n;
            let sv = DMatrixView::from_slice_with_strides_generic(&src[so..so + slen], Dyn(n), Dyn(ncols), Dyn(1), Dyn(lds));
            let mut dv = DMatrixViewMut::from_slice_with_strides_generic(&mut dst[dof..dof + dlen], Dyn(n), Dyn(ncols), Dyn(1), Dyn(ldd));
            gemm(scale, &j.view((b.iv, b.iv), (n, n)), true, &sv, false, 1.0, &mut dv);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ocp;

    /// The structured and the dense Q functions equal `L + F^T V F` on a free-flyer model with
    /// contacts (6x6 configuration-Jacobian blocks) and on the fixed-base arm.
    #[test]
    fn structured_q_function_matches_dense_products() -> crate::Result<()> {
        for o in [ocp::reach(&ocp::ReachParams::default())?.ocp, ocp::avoid(&ocp::AvoidParams::default())?.ocp] {
            let mut problem = o.problem;
            let mut xs = o.xs.clone();
            // a state away from the warm start so that the integrator Jacobians are not trivial
            for (k, x) in xs.iter_mut().enumerate() {
                let nq = problem.nx() - problem.ndx() / 2;
                for i in nq..x.len() {
                    x[i] = 0.1 * ((i * 7 + k) as f64).sin();
                }
            }
            problem.calc(&xs, &o.us)?;
            problem.calc_diff(&xs, &o.us)?;
            let ndx = problem.ndx();
            let model = problem.terminal_model().dam.state.model().clone();
            let nu = problem.running_models()[0].nu();
            let mut work = RiccatiWork::new(&model, nu);
            let a = DMatrix::from_fn(ndx, ndx, |r, c| ((r * 31 + c * 17) as f64 * 0.37).sin());
            let vxx = &a * a.transpose() + DMatrix::identity(ndx, ndx);
            let vx = DVector::from_fn(ndx, |r, _| (r as f64 * 0.7).cos());
            let k = 3;
            // the problem's data skip the dense Fx, Fu of large models: form them for the check
            let m = problem.running_models()[k].clone();
            m.form_dense_jacobians(&mut problem.running_datas[k]);
            let d = &problem.running_datas[k];
            let dt = problem.running_models()[k].dt;
            let (mut qx, mut qxx, mut qu, mut qxu, mut quu) =
                (DVector::zeros(ndx), DMatrix::zeros(ndx, ndx), DVector::zeros(nu), DMatrix::zeros(ndx, nu), DMatrix::zeros(nu, nu));
            work.q_function(d, dt, &vx, &vxx, &mut qx, &mut qxx, &mut qu, &mut qxu, &mut quu);
            let (fx, fu) = (&d.fx, &d.fu);
            let close = |a: &DMatrix<f64>, b: &DMatrix<f64>, what: &str| {
                let err = (a - b).amax() / (1.0 + b.amax());
                assert!(err < 1e-12, "{what}: relative error {err}");
            };
            let qxx_sym = (&qxx + qxx.transpose()) * 0.5;
            close(&qxx_sym, &(&d.lxx + fx.transpose() * &vxx * fx), "Qxx");
            close(&qxu, &(&d.lxu + fx.transpose() * &vxx * fu), "Qxu");
            close(&quu, &(&d.luu + fu.transpose() * &vxx * fu), "Quu");
            close(&DMatrix::from_column_slice(ndx, 1, qx.as_slice()), &DMatrix::from_column_slice(ndx, 1, (&d.lx + fx.transpose() * &vx).as_slice()), "Qx");
            close(&DMatrix::from_column_slice(nu, 1, qu.as_slice()), &DMatrix::from_column_slice(nu, 1, (&d.lu + fu.transpose() * &vx).as_slice()), "Qu");
            let (mut qx2, mut qxx2, mut qu2, mut qxu2, mut quu2) =
                (DVector::zeros(ndx), DMatrix::zeros(ndx, ndx), DVector::zeros(nu), DMatrix::zeros(ndx, nu), DMatrix::zeros(nu, nu));
            work.q_function_dense(d, &vx, &vxx, &mut qx2, &mut qxx2, &mut qu2, &mut qxu2, &mut quu2);
            close(&qxx2, &qxx_sym, "dense Qxx");
            close(&qxu2, &qxu, "dense Qxu");
            close(&quu2, &quu, "dense Quu");
            close(&DMatrix::from_column_slice(ndx, 1, qx2.as_slice()), &DMatrix::from_column_slice(ndx, 1, qx.as_slice()), "dense Qx");
            close(&DMatrix::from_column_slice(nu, 1, qu2.as_slice()), &DMatrix::from_column_slice(nu, 1, qu.as_slice()), "dense Qu");
        }
        Ok(())
    }
}
