//! The mutable workspace of the algorithms (Pinocchio's `Data`): every buffer is allocated once
//! by [`Data::new`], so the algorithms themselves do not allocate.

use crate::model::Model;
use crate::spatial::{ArticulatedInertia, Force, Inertia, InertiaVariation, Mat6, Motion, Vec3, SE3};
use nalgebra::{DMatrix, DVector};

/// Workspace and results of the algorithms for one [`Model`].
#[derive(Clone, Debug)]
pub struct Data {
    /// Joint placements relative to their parent joint.
    pub li_mi: Vec<SE3>,
    /// Joint placements in the world.
    pub o_mi: Vec<SE3>,
    /// Frame placements in the world (after `update_frame_placements`).
    pub o_mf: Vec<SE3>,
    /// Joint spatial velocities, in the joint frames.
    pub v: Vec<Motion>,
    /// Joint spatial accelerations, in the joint frames.
    pub a: Vec<Motion>,
    /// Joint accelerations minus gravity, in the joint frames.
    pub a_gf: Vec<Motion>,
    /// Joint forces (RNEA), in the joint frames.
    pub f: Vec<Force>,
    /// Spatial velocities in the world frame.
    pub ov: Vec<Motion>,
    /// Spatial accelerations in the world frame.
    pub oa: Vec<Motion>,
    /// Spatial accelerations minus gravity in the world frame.
    pub oa_gf: Vec<Motion>,
    /// Forces in the world frame.
    pub of: Vec<Force>,
    /// Momenta in the world frame.
    pub oh: Vec<Force>,
    /// Composite rigid-body inertias in the world frame (after CRBA / derivatives).
    pub o_ycrb: Vec<Inertia>,
    /// Time variation of the composite inertias (RNEA derivatives).
    pub do_ycrb: Vec<Mat6>,
    /// Articulated-body inertias, local frames (ABA).
    pub y_aba: Vec<ArticulatedInertia>,
    /// Articulated-body inertias, world frame (ABA derivatives).
    pub o_yaba: Vec<Mat6>,
    /// Articulated bias forces (ABA).
    pub p_a: Vec<Force>,
    /// Velocity-product accelerations (ABA).
    pub c: Vec<Motion>,
    /// Per-joint `D^-1` of ABA (top-left `nv_i x nv_i` block used).
    pub dinv: Vec<Mat6>,
    /// Joint torques (RNEA output).
    pub tau: DVector<f64>,
    /// Nonlinear effects `b(q, v)`.
    pub nle: DVector<f64>,
    /// Generalised gravity `g(q)`.
    pub g: DVector<f64>,
    /// Joint accelerations (ABA / forward dynamics output).
    pub ddq: DVector<f64>,
    /// ABA intermediate torques.
    pub u: DVector<f64>,
    /// Joint-space inertia matrix (full, symmetric).
    ///
    /// `m`, `dtau_dq`, `dtau_dv` and `chol_u` are structurally zero outside the sparsity pattern
    /// of the kinematic tree (pairs of dofs that are not ancestor and descendant of each other):
    /// the algorithms write only the pattern and rely on the rest staying zero, as Pinocchio
    /// does, so do not write there.
    pub m: DMatrix<f64>,
    /// Inverse of the joint-space inertia matrix (full, symmetric).
    pub minv: DMatrix<f64>,
    /// Joint Jacobians in the world frame (6 x nv).
    pub j: DMatrix<f64>,
    /// Time derivative of `j`.
    pub dj: DMatrix<f64>,
    /// Kinematic derivatives (world frame, 6 x nv): velocity w.r.t. q.
    pub dvdq: DMatrix<f64>,
    /// Acceleration w.r.t. q.
    pub dadq: DMatrix<f64>,
    /// Acceleration w.r.t. v.
    pub dadv: DMatrix<f64>,
    /// Force w.r.t. q.
    pub dfdq: DMatrix<f64>,
    /// Force w.r.t. v.
    pub dfdv: DMatrix<f64>,
    /// Force w.r.t. a.
    pub dfda: DMatrix<f64>,
    /// Composite force sets (6 x nv) per joint (ABA derivatives); index 0 doubles as scratch.
    pub fcrb: Vec<DMatrix<f64>>,
    /// ABA `U` columns (6 x nv).
    pub u_cols: DMatrix<f64>,
    /// ABA `U D^-1` columns (6 x nv).
    pub udinv: DMatrix<f64>,
    /// ABA `S D^-1` columns (6 x nv).
    pub sdinv: DMatrix<f64>,
    /// Partial derivative of the torques w.r.t. q.
    pub dtau_dq: DMatrix<f64>,
    /// Partial derivative of the torques w.r.t. v.
    pub dtau_dv: DMatrix<f64>,
    /// Partial derivative of the accelerations w.r.t. q.
    pub ddq_dq: DMatrix<f64>,
    /// Partial derivative of the accelerations w.r.t. v.
    pub ddq_dv: DMatrix<f64>,
    /// Subtree centres of mass (`com[0]` is the whole robot, world frame).
    pub com: Vec<Vec3>,
    /// Subtree centre-of-mass velocities.
    pub vcom: Vec<Vec3>,
    /// Subtree centre-of-mass accelerations.
    pub acom: Vec<Vec3>,
    /// Subtree masses.
    pub mass: Vec<f64>,
    /// Centre-of-mass Jacobian (3 x nv).
    pub jcom: DMatrix<f64>,
    /// Sparse `U D U^T` factorisation of `m`: unit upper factor.
    pub chol_u: DMatrix<f64>,
    /// Its diagonal `D`.
    pub chol_d: DVector<f64>,
    /// `1 / D`.
    pub chol_dinv: DVector<f64>,
    /// Scratch vector of size nv.
    pub tmp_nv: DVector<f64>,
    /// Scratch matrix nv x nv.
    pub tmp_nvnv: DMatrix<f64>,
    /// World-frame inertias of the joints' own bodies.
    pub oinertias: Vec<Inertia>,
    /// Their variations `doYcrb` (composite after a backward pass).
    pub doy: Vec<InertiaVariation>,
    /// Angular parts of `J_k^T doYcrb` per dof (RNEA derivatives).
    pub dyj: Vec<Vec3>,
    /// Scratch matrix nv x 2nv (ABA derivatives).
    pub tmp_nv2nv: DMatrix<f64>,
    /// Transpose of `chol_u`.
    pub chol_ut: DMatrix<f64>,
    /// Inverse of `chol_u` (unit upper, same sparsity).
    pub chol_uinv: DMatrix<f64>,
    /// The tree's sparsity pattern (by columns) of `m`, `dtau_dq`, `dtau_dv`.
    pub(crate) pattern: crate::linalg::TreePattern,
    /// Scratch placements, one per joint.
    pub wse3: Vec<SE3>,
    /// Scratch motions, one per joint (world accelerations of the joint accelerations).
    pub wm: Vec<Motion>,
    /// Scratch forces, one per joint.
    pub wf: Vec<Force>,
}

impl Data {
    /// Allocates every buffer for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.njoints();
        let nv = model.nv;
        let z6 = || DMatrix::zeros(6, nv);
        Data {
            li_mi: vec![SE3::identity(); n],
            o_mi: vec![SE3::identity(); n],
            o_mf: vec![SE3::identity(); model.nframes()],
            v: vec![Motion::zero(); n],
            a: vec![Motion::zero(); n],
            a_gf: vec![Motion::zero(); n],
            f: vec![Force::zero(); n],
            ov: vec![Motion::zero(); n],
            oa: vec![Motion::zero(); n],
            oa_gf: vec![Motion::zero(); n],
            of: vec![Force::zero(); n],
            oh: vec![Force::zero(); n],
            o_ycrb: vec![Inertia::zero(); n],
            do_ycrb: vec![Mat6::zeros(); n],
            y_aba: vec![ArticulatedInertia::default(); n],
            o_yaba: vec![Mat6::zeros(); n],
            p_a: vec![Force::zero(); n],
            c: vec![Motion::zero(); n],
            dinv: vec![Mat6::zeros(); n],
            tau: DVector::zeros(nv),
            nle: DVector::zeros(nv),
            g: DVector::zeros(nv),
            ddq: DVector::zeros(nv),
            u: DVector::zeros(nv),
            m: DMatrix::zeros(nv, nv),
            minv: DMatrix::zeros(nv, nv),
            j: z6(),
            dj: z6(),
            dvdq: z6(),
            dadq: z6(),
            dadv: z6(),
            dfdq: z6(),
            dfdv: z6(),
            dfda: z6(),
            fcrb: (0..n).map(|_| z6()).collect(),
            u_cols: z6(),
            udinv: z6(),
            sdinv: z6(),
            dtau_dq: DMatrix::zeros(nv, nv),
            dtau_dv: DMatrix::zeros(nv, nv),
            ddq_dq: DMatrix::zeros(nv, nv),
            ddq_dv: DMatrix::zeros(nv, nv),
            com: vec![Vec3::zeros(); n],
            vcom: vec![Vec3::zeros(); n],
            acom: vec![Vec3::zeros(); n],
            mass: vec![0.0; n],
            jcom: DMatrix::zeros(3, nv),
            chol_u: DMatrix::identity(nv, nv),
            chol_d: DVector::zeros(nv),
            chol_dinv: DVector::zeros(nv),
            tmp_nv: DVector::zeros(nv),
            tmp_nvnv: DMatrix::zeros(nv, nv),
            oinertias: vec![Inertia::zero(); n],
            doy: vec![InertiaVariation::default(); n],
            dyj: vec![Vec3::zeros(); nv],
            tmp_nv2nv: DMatrix::zeros(nv, 2 * nv),
            chol_ut: DMatrix::identity(nv, nv),
            chol_uinv: DMatrix::identity(nv, nv),
            pattern: crate::linalg::TreePattern::new(model),
            wse3: vec![SE3::identity(); n],
            wm: vec![Motion::zero(); n],
            wf: vec![Force::zero(); n],
        }
    }

    /// True when this workspace was created for a model of these dimensions.
    pub fn fits(&self, model: &Model) -> bool {
        self.li_mi.len() == model.njoints() && self.tau.len() == model.nv && self.o_mf.len() == model.nframes()
    }
}

/// Reads column `c` of a 6-row matrix as a motion.
#[inline]
pub(crate) fn col_motion(m: &DMatrix<f64>, c: usize) -> Motion {
    Motion::from_slice(&m.as_slice()[6 * c..6 * c + 6])
}

/// Writes a motion into column `c` of a 6-row matrix.
#[inline]
pub(crate) fn set_col_motion(m: &mut DMatrix<f64>, c: usize, x: &Motion) {
    x.write(&mut m.as_mut_slice()[6 * c..6 * c + 6]);
}

/// The columns of a 6-row matrix as `[f64; 6]` arrays.
#[inline(always)]
pub(crate) fn cols6(m: &DMatrix<f64>) -> &[[f64; 6]] {
    m.as_slice().as_chunks::<6>().0
}

/// The columns of a 6-row matrix as mutable `[f64; 6]` arrays.
#[inline(always)]
pub(crate) fn cols6_mut(m: &mut DMatrix<f64>) -> &mut [[f64; 6]] {
    m.as_mut_slice().as_chunks_mut::<6>().0
}
