//! Composite rigid-body algorithm (joint-space inertia matrix), the tree-sparse `U D U^T`
//! factorisation of it, and the inverse inertia matrix.

use crate::data::{col_force, col_motion, set_col_force, Data};
use crate::error::{DynamicsError, Result};
use crate::jacobian::fill_joint_columns;
use crate::kinematics::{check_data, fk_placements};
use crate::model::{check_vector, Model};
use nalgebra::{DMatrix, DVector};

/// CRBA core without checks: fills the upper triangle of `data.m` and the joint Jacobians.
pub(crate) fn crba_impl(model: &Model, data: &mut Data, q: &[f64]) {
    fk_placements(model, data, q);
    for i in 1..model.njoints() {
        fill_joint_columns(model, data, i);
        data.o_ycrb[i] = data.o_mi[i].act_inertia(&model.inertias[i]);
    }
    for i in (1..model.njoints()).rev() {
        let j = &model.joints[i];
        let (iv, nv) = (j.idx_v, j.nv());
        let nsub = model.nv_subtree[i];
        for k in iv..iv + nv {
            let s = col_motion(&data.j, k);
            let ag = data.o_ycrb[i].mul_motion(&s);
            set_col_force(&mut data.dfda, k, &ag);
        }
        for r in iv..iv + nv {
            let s = col_motion(&data.j, r);
            for c in r..iv + nsub {
                data.m[(r, c)] = col_force(&data.dfda, c).dot(&s);
            }
        }
        let p = model.parents[i];
        if p > 0 {
            let yi = data.o_ycrb[i];
            data.o_ycrb[p] = data.o_ycrb[p].add(&yi);
        }
    }
}

/// Copies the upper triangle of `m` into its lower triangle.
pub(crate) fn symmetrize_upper(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for c in 0..n {
        for r in c + 1..n {
            m[(r, c)] = m[(c, r)];
        }
    }
}

/// Joint-space inertia matrix `M(q)` (armature included), full and symmetric, into `data.m`.
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DMatrix<f64>> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    data.m.as_mut_slice().fill(0.0);
    crba_impl(model, data, q);
    for k in 0..model.nv {
        data.m[(k, k)] += model.armature[k];
    }
    symmetrize_upper(&mut data.m);
    Ok(&data.m)
}

/// Factorises `data.m = U D U^T` exploiting the tree sparsity (Featherstone's LTDL in
/// Pinocchio's upper form). Only the upper triangle of `data.m` is read.
pub fn cholesky_decompose(model: &Model, data: &mut Data) -> Result<()> {
    check_data(model, data)?;
    let nv = model.nv;
    let u = &mut data.chol_u;
    let d = &mut data.chol_d;
    let dinv = &mut data.chol_dinv;
    let tmp = &mut data.tmp_nv;
    let m = &data.m;
    u.as_mut_slice().fill(0.0);
    for k in 0..nv {
        u[(k, k)] = 1.0;
    }
    for k in (0..nv).rev() {
        let jk = model.joint_of_dof[k];
        let local = k - model.joints[jk].idx_v;
        let nvt = model.nv_subtree[jk] - local - 1;
        let mut s = 0.0;
        for c in k + 1..k + 1 + nvt {
            tmp[c] = u[(k, c)] * d[c];
            s += u[(k, c)] * tmp[c];
        }
        d[k] = m[(k, k)] - s;
        if !(d[k] > 0.0) || !d[k].is_finite() {
            return Err(DynamicsError::Numerical(format!("mass matrix is not positive definite (pivot {k} = {})", d[k])));
        }
        dinv[k] = 1.0 / d[k];
        let mut row = model.parents_from_row[k];
        while let Some(r) = row {
            let mut s = 0.0;
            for c in k + 1..k + 1 + nvt {
                s += u[(r, c)] * tmp[c];
            }
            u[(r, k)] = (m[(r, k)] - s) * dinv[k];
            row = model.parents_from_row[r];
        }
    }
    Ok(())
}

/// Solves `M x = b` in place with the factorisation of [`cholesky_decompose`].
pub fn cholesky_solve_in_place(model: &Model, data: &Data, x: &mut [f64]) {
    let nv = model.nv;
    let u = &data.chol_u;
    // U^-1
    for k in (0..nv).rev() {
        let jk = model.joint_of_dof[k];
        let local = k - model.joints[jk].idx_v;
        let nvt = model.nv_subtree[jk] - local - 1;
        let mut s = 0.0;
        for c in k + 1..k + 1 + nvt {
            s += u[(k, c)] * x[c];
        }
        x[k] -= s;
    }
    for k in 0..nv {
        x[k] *= data.chol_dinv[k];
    }
    // U^-T
    for k in 0..nv {
        let mut row = model.parents_from_row[k];
        let mut s = 0.0;
        while let Some(r) = row {
            s += u[(r, k)] * x[r];
            row = model.parents_from_row[r];
        }
        x[k] -= s;
    }
}

/// `data.minv = M^-1` from the factorisation (full, symmetric).
pub(crate) fn minv_from_cholesky(model: &Model, data: &mut Data) {
    let nv = model.nv;
    // Uinv: inverse of the unit upper factor, column by column (kept sparse by the tree).
    let mut uinv = std::mem::take(&mut data.tmp_nvnv);
    uinv.as_mut_slice().fill(0.0);
    for c in 0..nv {
        uinv[(c, c)] = 1.0;
        // Solve U x = e_c for rows above c along the ancestor chain.
        let mut row = model.parents_from_row[c];
        while let Some(r) = row {
            // x_r = - sum_{k > r, k in subtree(r), k <= c} U[r, k] x_k
            let jr = model.joint_of_dof[r];
            let local = r - model.joints[jr].idx_v;
            let end = (r + model.nv_subtree[jr] - local).min(c + 1);
            let mut s = 0.0;
            for k in r + 1..end {
                s += data.chol_u[(r, k)] * uinv[(k, c)];
            }
            uinv[(r, c)] = -s;
            row = model.parents_from_row[r];
        }
    }
    // Minv = Uinv^T D^-1 Uinv
    let minv = &mut data.minv;
    for c in 0..nv {
        for r in 0..=c {
            let mut s = 0.0;
            let k0 = 0;
            for k in k0..=r {
                s += uinv[(k, r)] * data.chol_dinv[k] * uinv[(k, c)];
            }
            minv[(r, c)] = s;
            minv[(c, r)] = s;
        }
    }
    data.tmp_nvnv = uinv;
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
