//! Composite rigid-body algorithm (joint-space inertia matrix), the tree-sparse `U D U^T`
//! factorisation of it, and the inverse inertia matrix.

use crate::data::Data;
use crate::error::{DynamicsError, Result};
use crate::kinematics::check_data;
use crate::world;
use crate::model::{check_vector, Model};
use nalgebra::{DMatrix, DVector};

/// CRBA core without checks (world-frame composite inertias, as Pinocchio's WORLD
/// convention): fills both triangles of `data.m` on the tree's sparsity pattern (no armature;
/// the other entries are left untouched) and the joint Jacobians `data.j`.
pub(crate) fn crba_impl(model: &Model, data: &mut Data, q: &[f64]) {
    world::forward::<false, false>(model, data, q, &[], None, None, false);
    world::backward(model, data, world::Outputs { mass_matrix: true, tau: false, derivatives: false, second_pass: false });
}

/// `m += diag(armature)`.
#[inline]
pub(crate) fn add_armature(model: &Model, m: &mut DMatrix<f64>) {
    let nv = model.nv;
    let s = m.as_mut_slice();
    for (k, a) in model.armature.iter().enumerate() {
        s[k * nv + k] += a;
    }
}

/// Joint-space inertia matrix `M(q)` (armature included), full and symmetric, into `data.m`.
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DMatrix<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    crba_impl(model, data, q);
    add_armature(model, &mut data.m);
    Ok(&data.m)
}

/// End (exclusive) of the dofs of the subtree of dof `k`: the dofs `k+1..end` are its
/// descendants (dofs are numbered depth first, as in Pinocchio).
#[inline(always)]
pub(crate) fn subtree_end(model: &Model, k: usize) -> usize {
    let jk = model.joint_of_dof[k];
    model.joints[jk].idx_v + model.nv_subtree[jk]
}

/// Factorises `data.m = U D U^T` exploiting the tree sparsity (Featherstone's LTDL in
/// Pinocchio's upper form). Only the upper triangle of `data.m` is read; only the sparsity
/// pattern of `data.chol_u` is written (its diagonal stays 1).
pub fn cholesky_decompose(model: &Model, data: &mut Data) -> Result<()> {
    check_data(model, data)?;
    let Data { m, chol_u, chol_d, chol_dinv, tmp_nv, .. } = data;
    udut_factor(model, m.as_slice(), chol_u.as_mut_slice(), chol_d.as_mut_slice(), chol_dinv.as_mut_slice(), tmp_nv.as_mut_slice())
}

/// `M = U D U^T` on column-major slices (see [`cholesky_decompose`]).
pub(crate) fn udut_factor(model: &Model, m: &[f64], u: &mut [f64], d: &mut [f64], dinv: &mut [f64], tmp: &mut [f64]) -> Result<()> {
    let nv = model.nv;
    for k in (0..nv).rev() {
        let end = subtree_end(model, k);
        // U[k, c] D[c] for the descendants c of k
        let mut s = 0.0;
        for c in k + 1..end {
            let ukc = u[c * nv + k];
            let t = ukc * d[c];
            tmp[c] = t;
            s += ukc * t;
        }
        let dk = m[k * nv + k] - s;
        if !(dk > 0.0) || !dk.is_finite() {
            return Err(DynamicsError::Numerical(format!("mass matrix is not positive definite (pivot {k} = {dk})")));
        }
        d[k] = dk;
        let ik = 1.0 / dk;
        dinv[k] = ik;
        let mut row = model.parents_from_row[k];
        while let Some(r) = row {
            let mut s = 0.0;
            for c in k + 1..end {
                s += u[c * nv + r] * tmp[c];
            }
            u[k * nv + r] = (m[k * nv + r] - s) * ik;
            row = model.parents_from_row[r];
        }
    }
    Ok(())
}

/// `x <- U^-1 x`, `x <- D^-1 x`, `x <- U^-T x` on column-major slices: solves `M x = b` in place.
#[inline]
pub(crate) fn udut_solve(model: &Model, u: &[f64], dinv: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    for k in (0..nv).rev() {
        let end = subtree_end(model, k);
        let mut s = 0.0;
        for c in k + 1..end {
            s += u[c * nv + k] * x[c];
        }
        x[k] -= s;
    }
    for (xk, dk) in x.iter_mut().zip(dinv) {
        *xk *= dk;
    }
    for k in 0..nv {
        let col = &u[k * nv..k * nv + k];
        let mut row = model.parents_from_row[k];
        let mut s = 0.0;
        while let Some(r) = row {
            s += col[r] * x[r];
            row = model.parents_from_row[r];
        }
        x[k] -= s;
    }
}

/// Solves `M x = b` in place with the factorisation of [`cholesky_decompose`].
pub fn cholesky_solve_in_place(model: &Model, data: &Data, x: &mut [f64]) {
    udut_solve(model, data.chol_u.as_slice(), data.chol_dinv.as_slice(), x);
}

/// `data.minv = M^-1` from the factorisation (full, symmetric), as `U^-T D^-1 U^-1`.
pub(crate) fn minv_from_cholesky(model: &Model, data: &mut Data) {
    let Data { chol_u, chol_dinv, chol_uinv, minv, tmp_nv, .. } = data;
    minv_from_factor(model, chol_u.as_slice(), chol_dinv.as_slice(), chol_uinv.as_mut_slice(), minv.as_mut_slice(), tmp_nv.as_mut_slice());
}

pub(crate) fn minv_from_factor(model: &Model, u: &[f64], dinv: &[f64], uinv: &mut [f64], minv: &mut [f64], w: &mut [f64]) {
    let nv = model.nv;
    // U^-1, unit upper with the sparsity of U (its diagonal and the entries outside the pattern
    // stay as `Data::new` left them: 1 and 0). Column c: for the ancestors r of c, nearest first,
    // Uinv[r, c] = -sum_{r < k <= c} U[r, k] Uinv[k, c] (only ancestors k of c contribute).
    for c in 0..nv {
        let mut row = model.parents_from_row[c];
        while let Some(r) = row {
            let end = subtree_end(model, r).min(c + 1);
            let mut s = 0.0;
            for k in r + 1..end {
                s += u[k * nv + r] * uinv[c * nv + k];
            }
            uinv[c * nv + r] = -s;
            row = model.parents_from_row[r];
        }
    }
    // Minv[r, c] = sum_{k <= r} Uinv[k, r] D^-1[k] Uinv[k, c]  (r <= c), mirrored.
    for c in 0..nv {
        let uc = &uinv[c * nv..c * nv + c + 1];
        for k in 0..=c {
            w[k] = uc[k] * dinv[k];
        }
        for r in 0..=c {
            let ur = &uinv[r * nv..r * nv + r + 1];
            let s: f64 = ur.iter().zip(&w[..=r]).map(|(a, b)| a * b).sum();
            minv[c * nv + r] = s;
            minv[r * nv + c] = s;
        }
    }
}

/// `xq = -M^-1 bq`, `xv = -M^-1 bv` for `nv x nv` matrices `bq`, `bv` with the sparsity
/// pattern of the tree (column `j`: the ancestors of dof `j` and the dofs of its joint's
/// subtree from `j` on), as column axpys with the columns of `M^-1`.
pub(crate) fn neg_minv_times_pattern(model: &Model, minv: &[f64], bq: &[f64], bv: &[f64], xq: &mut [f64], xv: &mut [f64]) {
    let nv = model.nv;
    for j in 0..nv {
        let (oq, ov) = (&mut xq[j * nv..(j + 1) * nv], &mut xv[j * nv..(j + 1) * nv]);
        oq.fill(0.0);
        ov.fill(0.0);
        let (cq, cv) = (&bq[j * nv..(j + 1) * nv], &bv[j * nv..(j + 1) * nv]);
        let mut axpy = |r: usize| {
            let (sq, sv) = (-cq[r], -cv[r]);
            let mr = &minv[r * nv..(r + 1) * nv];
            for ((a, b), m) in oq.iter_mut().zip(ov.iter_mut()).zip(mr) {
                *a += sq * m;
                *b += sv * m;
            }
        };
        let mut row = model.parents_from_row[j];
        while let Some(r) = row {
            axpy(r);
            row = model.parents_from_row[r];
        }
        let jt = &model.joints[model.joint_of_dof[j]];
        for r in j..jt.idx_v + model.nv_subtree[model.joint_of_dof[j]] {
            axpy(r);
        }
    }
}

/// Inverse of the joint-space inertia matrix, into `data.minv` (full, symmetric).
pub fn compute_minverse<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DMatrix<f64>> {
    crba(model, data, q)?;
    cholesky_decompose(model, data)?;
    minv_from_cholesky(model, data);
    Ok(&data.minv)
}

/// Solves `M(q) x = b` given a factorised `data.m`.
pub fn solve_mass_matrix(model: &Model, data: &Data, b: &DVector<f64>) -> Result<DVector<f64>> {
    check_vector("b", b.as_slice(), model.nv)?;
    let mut x = b.clone();
    cholesky_solve_in_place(model, data, x.as_mut_slice());
    Ok(x)
}
