//! Composite rigid-body algorithm (joint-space inertia matrix), the tree-sparse `U D U^T`
//! factorisation of it, and the inverse inertia matrix.

use crate::data::{cols6_mut, Data};
use crate::error::{DynamicsError, Result};
use crate::joint::{Axis, JointType};
use crate::kinematics::{check_data, joint_li};
use crate::linalg::dot;
use crate::model::{check_vector, Model};
use crate::spatial::{cross, m3col, m3v, Force, Inertia, Mat3, Motion, Vec3, SE3};
use nalgebra::{DMatrix, DVector};

/// The rotation of a joint's `li_mi`, sparse when the joint is a revolute joint about a
/// cartesian axis whose placement has no rotation (all of Talos's joints).
#[derive(Clone, Copy)]
pub(crate) enum LocalRot {
    /// About x by `(cos, sin)`.
    X(f64, f64),
    /// About y.
    Y(f64, f64),
    /// About z.
    Z(f64, f64),
    /// Any rotation (use the matrix).
    Dense,
}

impl LocalRot {
    /// Classifies joint `i` from its `li` (exact: with an identity placement rotation, `li`'s
    /// rotation is exactly the axis rotation built by `revolute_transform`).
    #[inline(always)]
    pub(crate) fn of(model: &Model, i: usize, li: &SE3) -> Self {
        let r = model.joint_placements[i].rotation.as_slice();
        let identity =
            (r[0] == 1.0) & (r[4] == 1.0) & (r[8] == 1.0) & (r[1] == 0.0) & (r[2] == 0.0) & (r[3] == 0.0) & (r[5] == 0.0) & (r[6] == 0.0) & (r[7] == 0.0);
        if !identity {
            return LocalRot::Dense;
        }
        let m = li.rotation.as_slice();
        match model.joints[i].kind {
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => match a {
                Axis::X => LocalRot::X(m[4], m[5]),
                Axis::Y => LocalRot::Y(m[0], m[6]),
                Axis::Z => LocalRot::Z(m[0], m[1]),
                Axis::Unaligned(_) => LocalRot::Dense,
            },
            _ => LocalRot::Dense,
        }
    }

    /// `R v`.
    #[inline(always)]
    pub(crate) fn apply(&self, r: &Mat3, v: &Vec3) -> Vec3 {
        match *self {
            LocalRot::X(c, s) => Vec3::new(v.x, c * v.y - s * v.z, s * v.y + c * v.z),
            LocalRot::Y(c, s) => Vec3::new(c * v.x + s * v.z, v.y, c * v.z - s * v.x),
            LocalRot::Z(c, s) => Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z),
            LocalRot::Dense => m3v(r, v),
        }
    }

    /// `li.act(f)` for a force.
    #[inline(always)]
    pub(crate) fn act_force(&self, li: &SE3, f: &Force) -> Force {
        let lin = self.apply(&li.rotation, &f.linear);
        Force { linear: lin, angular: self.apply(&li.rotation, &f.angular) + cross(&li.translation, &lin) }
    }

    /// `li.act(y)` for a rigid inertia.
    #[inline(always)]
    pub(crate) fn act_inertia(&self, li: &SE3, y: &Inertia) -> Inertia {
        if let LocalRot::Dense = self {
            return li.act_inertia(y);
        }
        let r = &li.rotation;
        // R I R^T = R (R I)^T for a symmetric I
        let i = &y.inertia;
        let a0 = self.apply(r, &m3col(i, 0));
        let a1 = self.apply(r, &m3col(i, 1));
        let a2 = self.apply(r, &m3col(i, 2));
        let b0 = self.apply(r, &Vec3::new(a0.x, a1.x, a2.x));
        let b1 = self.apply(r, &Vec3::new(a0.y, a1.y, a2.y));
        let b2 = self.apply(r, &Vec3::new(a0.z, a1.z, a2.z));
        // symmetrise exactly (keep the lower triangle's values)
        let inertia = Mat3::new(b0.x, b0.y, b0.z, b0.y, b1.y, b1.z, b0.z, b1.z, b2.z);
        Inertia { mass: y.mass, lever: self.apply(r, &y.lever) + li.translation, inertia }
    }
}

/// CRBA core without checks: fills both triangles of `data.m` on the tree's sparsity pattern
/// (no armature; the other entries are left untouched) and `data.li_mi`.
///
/// Pinocchio's LOCAL convention: the composite inertias and the force sets `Y S` are carried
/// up the tree in the joint frames, so that the entries of `M` are components of the force
/// sets (`S` is a cartesian unit vector for Talos's joints and the identity for the free
/// flyer) and the joint-to-parent transforms use the sparse axis rotations. As Pinocchio's
/// `crba`, it does not update `data.o_mi`; `data.dfda` and `data.o_ycrb` (in the joint frames)
/// are used as scratch.
pub(crate) fn crba_impl(model: &Model, data: &mut Data, q: &[f64]) {
    let n = model.njoints();
    let nv = model.nv;
    let Data { li_mi, dfda, m, o_ycrb: yc, .. } = data;
    for i in 1..n {
        li_mi[i] = joint_li(model, i, q);
        yc[i] = model.inertias[i];
    }
    let fc = cols6_mut(dfda);
    let ms = m.as_mut_slice();
    for i in (1..n).rev() {
        let jt = &model.joints[i];
        let (iv, nvj) = (jt.idx_v, jt.nv());
        let end = iv + model.nv_subtree[i];
        let y = yc[i];
        // force set of the joint's own columns, Y S, in frame i; then the rows of joint i:
        // S_k^T F_c for the columns c >= k of its subtree (all expressed in frame i), mirrored
        for k in iv..iv + nvj {
            let s = match jt.kind {
                JointType::FreeFlyer => {
                    let mut e = [0.0; 6];
                    e[k - iv] = 1.0;
                    Motion::from_array(&e)
                }
                _ => jt.kind.axis_motion(),
            };
            fc[k] = y.mul_motion(&s).to_array();
        }
        let pick = match jt.kind {
            JointType::FreeFlyer => Some(0),
            JointType::Revolute(a) | JointType::RevoluteUnbounded(a) => axis_index(&a).map(|x| 3 + x),
            JointType::Prismatic(a) => axis_index(&a),
        };
        for k in iv..iv + nvj {
            let (left, right) = ms.split_at_mut((k + 1) * nv);
            let colk = &mut left[k * nv + k..k * nv + end];
            match pick {
                Some(e0) => {
                    let e = if matches!(jt.kind, JointType::FreeFlyer) { k - iv } else { e0 };
                    for (dst, fa) in colk.iter_mut().zip(&fc[k..end]) {
                        *dst = fa[e];
                    }
                }
                None => {
                    let s = jt.kind.axis_motion();
                    for (dst, fa) in colk.iter_mut().zip(&fc[k..end]) {
                        *dst = Force::from_array(fa).dot(&s);
                    }
                }
            }
            for (col, x) in right[..(end - k - 1) * nv].chunks_exact_mut(nv).zip(&colk[1..]) {
                col[k] = *x;
            }
        }
        let p = model.parents[i];
        if p > 0 {
            let li = &li_mi[i];
            let rot = LocalRot::of(model, i, li);
            for f in fc[iv..end].iter_mut() {
                *f = rot.act_force(li, &Force::from_array(f)).to_array();
            }
            let yp = rot.act_inertia(li, &y);
            yc[p].add_assign(&yp);
        }
    }
}

/// Index of a cartesian axis.
#[inline(always)]
fn axis_index(a: &Axis) -> Option<usize> {
    match a {
        Axis::X => Some(0),
        Axis::Y => Some(1),
        Axis::Z => Some(2),
        Axis::Unaligned(_) => None,
    }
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
/// pattern of `data.chol_u` (and of its transpose `data.chol_ut`) is written.
#[inline(always)]
pub fn cholesky_decompose(model: &Model, data: &mut Data) -> Result<()> {
    check_data(model, data)?;
    let Data { m, chol_u, chol_ut, chol_d, chol_dinv, tmp_nv, .. } = data;
    udut_factor(model, m.as_slice(), chol_u.as_mut_slice(), chol_ut.as_mut_slice(), chol_d.as_mut_slice(), chol_dinv.as_mut_slice(), tmp_nv.as_mut_slice())
}

/// `M = U D U^T` on column-major slices (see [`cholesky_decompose`]); `ut` receives `U^T`
/// (rows of `U` as contiguous columns).
#[inline(always)]
pub(crate) fn udut_factor(model: &Model, m: &[f64], u: &mut [f64], ut: &mut [f64], d: &mut [f64], dinv: &mut [f64], tmp: &mut [f64]) -> Result<()> {
    let nv = model.nv;
    for k in (0..nv).rev() {
        let end = subtree_end(model, k);
        // U[k, c] D[c] for the descendants c of k (row k of U is column k of U^T)
        let rowk = &ut[k * nv + k + 1..k * nv + end];
        for ((t, x), dc) in tmp[k + 1..end].iter_mut().zip(rowk).zip(&d[k + 1..end]) {
            *t = x * dc;
        }
        let dk = m[k * nv + k] - dot(rowk, &tmp[k + 1..end]);
        if !(dk > 0.0) || !dk.is_finite() {
            return Err(DynamicsError::Numerical(format!("mass matrix is not positive definite (pivot {k} = {dk})")));
        }
        d[k] = dk;
        let ik = 1.0 / dk;
        dinv[k] = ik;
        let mut row = model.parents_from_row[k];
        while let Some(r) = row {
            let x = (m[k * nv + r] - dot(&ut[r * nv + k + 1..r * nv + end], &tmp[k + 1..end])) * ik;
            u[k * nv + r] = x;
            ut[r * nv + k] = x;
            row = model.parents_from_row[r];
        }
    }
    Ok(())
}

/// `x <- U^-1 x` (first half of a solve with `M = U D U^T`; `ut` = `U^T`).
#[inline]
pub(crate) fn udut_forward(model: &Model, ut: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    for k in (0..nv).rev() {
        let end = subtree_end(model, k);
        let s = dot(&ut[k * nv + k + 1..k * nv + end], &x[k + 1..end]);
        x[k] -= s;
    }
}

/// `x <- U^-T D^-1 x` (second half of a solve with `M = U D U^T`).
#[inline]
pub(crate) fn udut_backward(model: &Model, u: &[f64], dinv: &[f64], x: &mut [f64]) {
    for (xk, dk) in x.iter_mut().zip(dinv) {
        *xk *= dk;
    }
    ut_solve(model, u, x);
}

/// `x <- U^-T x` (column k of `U` is zero above the diagonal except on the ancestors of k).
#[inline]
pub(crate) fn ut_solve(model: &Model, u: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    for k in 1..nv {
        let s = dot(&u[k * nv..k * nv + k], &x[..k]);
        x[k] -= s;
    }
}

/// Solves `M x = b` in place on column-major slices of the factorisation.
#[inline]
pub(crate) fn udut_solve(model: &Model, u: &[f64], ut: &[f64], dinv: &[f64], x: &mut [f64]) {
    udut_forward(model, ut, x);
    udut_backward(model, u, dinv, x);
}

/// Solves `M x = b` in place with the factorisation of [`cholesky_decompose`].
pub fn cholesky_solve_in_place(model: &Model, data: &Data, x: &mut [f64]) {
    udut_solve(model, data.chol_u.as_slice(), data.chol_ut.as_slice(), data.chol_dinv.as_slice(), x);
}

/// `data.minv = M^-1` from the factorisation (full, symmetric), as `U^-T D^-1 U^-1`.
#[inline(always)]
pub(crate) fn minv_from_cholesky(model: &Model, data: &mut Data) {
    let Data { chol_ut, chol_dinv, chol_uinv, minv, tmp_nv, .. } = data;
    minv_from_factor(model, chol_ut.as_slice(), chol_dinv.as_slice(), chol_uinv.as_mut_slice(), minv.as_mut_slice(), tmp_nv.as_mut_slice());
}

#[inline(always)]
pub(crate) fn minv_from_factor(model: &Model, ut: &[f64], dinv: &[f64], uinv: &mut [f64], minv: &mut [f64], w: &mut [f64]) {
    let nv = model.nv;
    // U^-1, unit upper with the sparsity of U (its diagonal and the entries outside the pattern
    // stay as `Data::new` left them: 1 and 0). Column c, ancestors r of c nearest first:
    // Uinv[r, c] = -sum_{r < k <= c} U[r, k] Uinv[k, c].
    for c in 1..nv {
        let mut row = model.parents_from_row[c];
        while let Some(r) = row {
            let s = dot(&ut[r * nv + r + 1..r * nv + c + 1], &uinv[c * nv + r + 1..c * nv + c + 1]);
            uinv[c * nv + r] = -s;
            row = model.parents_from_row[r];
        }
    }
    // Minv[r, c] = sum_{k <= r} Uinv[k, r] D^-1[k] Uinv[k, c]  (r <= c), mirrored.
    for c in 0..nv {
        let uc = &uinv[c * nv..c * nv + c + 1];
        for ((wk, x), dk) in w[..=c].iter_mut().zip(uc).zip(dinv) {
            *wk = x * dk;
        }
        for r in 0..=c {
            let s = dot(&uinv[r * nv..r * nv + r + 1], &w[..=r]);
            minv[c * nv + r] = s;
            minv[r * nv + c] = s;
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
