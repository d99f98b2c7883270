//! Contact-constrained forward dynamics (thesis (3.43)-(3.46)): the KKT system
//! `[[M, Jc^T], [Jc, 0]] [a; -lambda] = [tau - b; -a0]` for rigid 6D and 3D frame contacts
//! with Baumgarte stabilisation, and its analytical derivatives w.r.t. state and torque.
//! Conventions (LOCAL contact frames, signs, drift) are Crocoddyl's.

use crate::crba::{add_armature, cholesky_decompose, minv_from_cholesky, subtree_end, udut_backward, udut_forward};
use crate::data::{col_motion, Data};
use crate::derivatives::{joint_acceleration_derivatives, joint_to_frame_derivatives, FrameAccelerationDerivatives};
use crate::error::{DynamicsError, Result};
use crate::jacobian::jacobian_from_world;
use crate::kinematics::{check_data, check_frame, ReferenceFrame};
use crate::linalg::{dot, gemm, gemm_sparse_b, llt_in_place, llt_inverse, llt_solve_in_place};
use crate::model::{check_vector, FrameIndex, Model};
use crate::spatial::{jlog6, log6, skew, Force, Mat3, Motion, Vec3, SE3};
use crate::world;
use nalgebra::{DMatrix, DVector};

/// Kind of rigid contact.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactType {
    /// Full placement fixed: 6 constraints, wrench `[force; torque]` in the frame.
    Six,
    /// Point contact: 3 constraints, force in the frame.
    Three,
}

impl ContactType {
    /// Number of constraint rows.
    pub fn dim(&self) -> usize {
        match self {
            ContactType::Six => 6,
            ContactType::Three => 3,
        }
    }
}

/// A rigid contact on a frame, expressed in the frame (LOCAL).
#[derive(Clone, Debug, PartialEq)]
pub struct Contact {
    /// Name (for reporting).
    pub name: String,
    /// Contact frame.
    pub frame: FrameIndex,
    /// 6D or 3D.
    pub kind: ContactType,
    /// Reference placement (6D) or position (3D, translation only) of the frame.
    pub reference: SE3,
    /// Baumgarte gains `[Kp, Kd]` (default `[0, 50]` in the thesis).
    pub gains: [f64; 2],
}

impl Contact {
    /// A 6D contact.
    pub fn six_d(name: &str, frame: FrameIndex, reference: SE3, gains: [f64; 2]) -> Self {
        Self { name: name.into(), frame, kind: ContactType::Six, reference, gains }
    }
    /// A 3D contact at a reference position.
    pub fn three_d(name: &str, frame: FrameIndex, position: Vec3, gains: [f64; 2]) -> Self {
        Self { name: name.into(), frame, kind: ContactType::Three, reference: SE3::new(Mat3::identity(), position), gains }
    }
}

/// Preallocated workspace and results of the contact dynamics for a given contact set.
#[derive(Clone, Debug)]
pub struct ContactData {
    /// Total constraint dimension.
    pub nc: usize,
    /// Row offset of each contact.
    pub offsets: Vec<usize>,
    /// Stacked contact Jacobian (nc x nv).
    pub jc: DMatrix<f64>,
    /// Desired constraint acceleration (drift + Baumgarte), nc.
    pub a0: DVector<f64>,
    /// Contact wrenches/forces, nc.
    pub lambda: DVector<f64>,
    /// Joint accelerations.
    pub ddq: DVector<f64>,
    /// Frame placements of the contacts.
    pub o_mf: Vec<SE3>,
    /// LOCAL frame velocities of the contacts.
    pub v_frame: Vec<Motion>,
    /// Damping actually used in the solve (0 unless requested or needed).
    pub damping_used: f64,
    /// d ddq / dq.
    pub ddq_dq: DMatrix<f64>,
    /// d ddq / dv.
    pub ddq_dv: DMatrix<f64>,
    /// d ddq / dtau.
    pub ddq_dtau: DMatrix<f64>,
    /// d lambda / dq.
    pub dlambda_dq: DMatrix<f64>,
    /// d lambda / dv.
    pub dlambda_dv: DMatrix<f64>,
    /// d lambda / dtau.
    pub dlambda_dtau: DMatrix<f64>,
    /// d a0 / dx (nc x 2nv), the constraint-acceleration derivative at the solution.
    pub da0_dx: DMatrix<f64>,
    /// Forces applied on the joints by the contacts (for RNEA derivatives).
    pub fext: Vec<Force>,
    /// Dofs supporting each contact (the joints from the root to the contact's joint).
    chains: Vec<Vec<usize>>,
    /// Scratch, nv.
    z: DVector<f64>,
    /// `Y = U^-1 Jc^T` (nv x nc, supported on the chains) and `D^-1 Y`.
    y: DMatrix<f64>,
    yd: DMatrix<f64>,
    /// `M^-1 Jc^T` (nv x nc).
    minv_jt: DMatrix<f64>,
    /// `S = Jc M^-1 Jc^T` (+ damping), then `S^-1` in the derivatives.
    s: DMatrix<f64>,
    /// Cholesky factor of `S` (lower triangle).
    s_inv: DMatrix<f64>,
    /// `S^-1 Jc M^-1` (nc x nv).
    f_dtau: DMatrix<f64>,
    /// `Jc M^-1` (nc x nv).
    g: DMatrix<f64>,
    /// Contact of each constraint row.
    row_contact: Vec<usize>,
    /// `Jc^T` (nv x nc).
    jct: DMatrix<f64>,
    jac6: DMatrix<f64>,
    fd: FrameAccelerationDerivatives,
}

impl ContactData {
    /// Allocates the workspace for `contacts` on `model`.
    pub fn new(model: &Model, contacts: &[Contact]) -> Self {
        let nv = model.nv;
        let mut offsets = Vec::with_capacity(contacts.len());
        let mut nc = 0;
        for c in contacts {
            offsets.push(nc);
            nc += c.kind.dim();
        }
        ContactData {
            nc,
            offsets,
            jc: DMatrix::zeros(nc, nv),
            a0: DVector::zeros(nc),
            lambda: DVector::zeros(nc),
            ddq: DVector::zeros(nv),
            o_mf: vec![SE3::identity(); contacts.len()],
            v_frame: vec![Motion::zero(); contacts.len()],
            damping_used: 0.0,
            ddq_dq: DMatrix::zeros(nv, nv),
            ddq_dv: DMatrix::zeros(nv, nv),
            ddq_dtau: DMatrix::zeros(nv, nv),
            dlambda_dq: DMatrix::zeros(nc, nv),
            dlambda_dv: DMatrix::zeros(nc, nv),
            dlambda_dtau: DMatrix::zeros(nc, nv),
            da0_dx: DMatrix::zeros(nc, 2 * nv),
            fext: vec![Force::zero(); model.njoints()],
            chains: (0..contacts.len()).map(|_| Vec::with_capacity(nv)).collect(),
            z: DVector::zeros(nv),
            y: DMatrix::zeros(nv, nc),
            yd: DMatrix::zeros(nv, nc),
            minv_jt: DMatrix::zeros(nv, nc),
            s: DMatrix::zeros(nc, nc),
            s_inv: DMatrix::zeros(nc, nc),
            f_dtau: DMatrix::zeros(nc, nv),
            g: DMatrix::zeros(nc, nv),
            row_contact: contacts.iter().enumerate().flat_map(|(i, c)| std::iter::repeat_n(i, c.kind.dim())).collect(),
            jct: DMatrix::zeros(nv, nc),
            jac6: DMatrix::zeros(6, nv),
            fd: FrameAccelerationDerivatives::new(model),
        }
    }

    fn fits(&self, model: &Model, contacts: &[Contact]) -> bool {
        self.offsets.len() == contacts.len() && self.jc.ncols() == model.nv && self.nc == contacts.iter().map(|c| c.kind.dim()).sum::<usize>()
    }
}

fn check_contacts(model: &Model, contacts: &[Contact], cdata: &ContactData) -> Result<()> {
    for c in contacts {
        check_frame(model, c.frame)?;
        if !c.reference.is_finite() || !c.gains.iter().all(|g| g.is_finite()) {
            return Err(DynamicsError::InvalidArgument(format!("contact '{}' has a non-finite reference or gain", c.name)));
        }
    }
    if !cdata.fits(model, contacts) {
        return Err(DynamicsError::InvalidArgument("contact data was created for another contact set".into()));
    }
    Ok(())
}

/// Kinematics at zero acceleration, mass matrix and nonlinear effects in one world-frame pass
/// (Pinocchio's `computeAllTerms` restricted to what the contact dynamics needs): `data.m`
/// (armature included, both triangles), `data.nle`, `data.j`, `data.ov` and the drift
/// accelerations `data.oa` (zero joint accelerations, gravity excluded).
#[inline(always)]
fn compute_all_terms_body(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) {
    world::forward::<true, false>(model, data, q, v, None, None, true);
    world::backward(model, data, world::Outputs { mass_matrix: true, tau: true, derivatives: false, second_pass: false });
    add_armature(model, &mut data.m);
    data.nle.copy_from(&data.tau);
}

/// Contact dynamics: solves for `cdata.ddq` and `cdata.lambda` given joint torques `tau`
/// (length nv; zeros on unactuated rows). `damping` regularises `Jc M^-1 Jc^T`; when it is 0 and
/// the contact Jacobian is rank deficient, a small damping is used instead (`cdata.damping_used`).
#[allow(clippy::too_many_arguments)]
pub fn contact_dynamics(
    model: &Model,
    data: &mut Data,
    contacts: &[Contact],
    cdata: &mut ContactData,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    damping: f64,
) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_vector("tau", tau, model.nv)?;
    check_contacts(model, contacts, cdata)?;
    if !(damping >= 0.0) || !damping.is_finite() {
        return Err(DynamicsError::InvalidArgument(format!("damping must be finite and >= 0, got {damping}")));
    }
    fma_dispatch!(contact_dynamics_body(model: &Model, data: &mut Data, contacts: &[Contact], cdata: &mut ContactData, q: &[f64], v: &[f64], tau: &[f64], damping: f64) -> Result<()>)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn contact_dynamics_body(
    model: &Model,
    data: &mut Data,
    contacts: &[Contact],
    cdata: &mut ContactData,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    damping: f64,
) -> Result<()> {
    compute_all_terms_body(model, data, q, v);
    contact_kinematics(model, data, contacts, cdata);
    solve_kkt(model, data, contacts, cdata, tau, damping)
}

/// Jacobians, drifts and Baumgarte terms of every contact (after `compute_all_terms_impl`).
#[inline(always)]
fn contact_kinematics(model: &Model, data: &Data, contacts: &[Contact], cdata: &mut ContactData) {
    let nv = model.nv;
    for (ci, c) in contacts.iter().enumerate() {
        let f = &model.frames[c.frame];
        let o_mf = if f.parent_joint > 0 { data.o_mi[f.parent_joint].mul(&f.placement) } else { f.placement };
        cdata.o_mf[ci] = o_mf;
        jacobian_from_world(model, data, f.parent_joint, &f.placement, ReferenceFrame::Local, &mut cdata.jac6);
        let (vf, af) = if f.parent_joint > 0 {
            (o_mf.act_inv_motion(&data.ov[f.parent_joint]), o_mf.act_inv_motion(&data.oa[f.parent_joint]))
        } else {
            (Motion::zero(), Motion::zero())
        };
        cdata.v_frame[ci] = vf;
        let off = cdata.offsets[ci];
        let [kp, kd] = c.gains;
        match c.kind {
            ContactType::Six => {
                for r in 0..6 {
                    for k in 0..nv {
                        cdata.jc[(off + r, k)] = cdata.jac6[(r, k)];
                    }
                }
                let mut a0 = af;
                if kp != 0.0 {
                    a0 += log6(&c.reference.inv_mul(&o_mf)).scale(kp);
                }
                if kd != 0.0 {
                    a0 += vf.scale(kd);
                }
                let a0v = a0.to_vector();
                for r in 0..6 {
                    cdata.a0[off + r] = a0v[r];
                }
            }
            ContactType::Three => {
                for r in 0..3 {
                    for k in 0..nv {
                        cdata.jc[(off + r, k)] = cdata.jac6[(r, k)];
                    }
                }
                let mut a0 = af.linear + vf.angular.cross(&vf.linear);
                if kp != 0.0 {
                    a0 += o_mf.rotation.tr_mul(&(o_mf.translation - c.reference.translation)) * kp;
                }
                if kd != 0.0 {
                    a0 += vf.linear * kd;
                }
                for r in 0..3 {
                    cdata.a0[off + r] = a0[r];
                }
            }
        }
    }
}

/// KKT solve with the tree-sparse factorisation `M = U D U^T`: with `Y = U^-1 Jc^T` (each
/// column supported on its contact's chain), `S = Jc M^-1 Jc^T = Y^T D^-1 Y`,
/// `lambda = S^-1 (-a0 - Jc M^-1 (tau - b))` and `ddq = M^-1 (tau - b + Jc^T lambda)`.
#[inline(always)]
fn solve_kkt(model: &Model, data: &mut Data, contacts: &[Contact], cdata: &mut ContactData, tau: &[f64], damping: f64) -> Result<()> {
    let nv = model.nv;
    let nc = cdata.nc;
    cholesky_decompose(model, data)?;
    let (u, ut, dinv) = (data.chol_u.as_slice(), data.chol_ut.as_slice(), data.chol_dinv.as_slice());
    // Y = U^-1 Jc^T, column by column, on the contact chains only.
    for (ci, c) in contacts.iter().enumerate() {
        let chain = &mut cdata.chains[ci];
        chain.clear();
        let joint = model.frames[c.frame].parent_joint;
        if joint > 0 {
            for &i in &model.supports[joint][1..] {
                let jt = &model.joints[i];
                chain.extend(jt.idx_v..jt.idx_v + jt.nv());
            }
        }
        let off = cdata.offsets[ci];
        for r in off..off + c.kind.dim() {
            let jc = cdata.jc.as_slice();
            let ycol = &mut cdata.y.as_mut_slice()[r * nv..(r + 1) * nv];
            for (k, yk) in ycol.iter_mut().enumerate() {
                *yk = jc[k * nc + r];
            }
            cdata.jct.as_mut_slice()[r * nv..(r + 1) * nv].copy_from_slice(ycol);
            // rows off the chain stay zero
            for &k in chain.iter().rev() {
                let end = subtree_end(model, k);
                let s = dot(&ut[k * nv + k + 1..k * nv + end], &ycol[k + 1..end]);
                ycol[k] -= s;
            }
            let ydcol = &mut cdata.yd.as_mut_slice()[r * nv..(r + 1) * nv];
            for ((d, y), di) in ydcol.iter_mut().zip(ycol.iter()).zip(dinv) {
                *d = y * di;
            }
        }
    }
    // S = Y^T D^-1 Y
    {
        let (y, yd, ss) = (cdata.y.as_slice(), cdata.yd.as_slice(), cdata.s.as_mut_slice());
        for a in 0..nc {
            let ya = &y[a * nv..(a + 1) * nv];
            for b in a..nc {
                let x = dot(ya, &yd[b * nv..(b + 1) * nv]);
                ss[b * nc + a] = x;
                ss[a * nc + b] = x;
            }
        }
    }
    let scale = (0..nc).map(|k| cdata.s[(k, k)].abs()).fold(0.0_f64, f64::max).max(1e-300);
    let mut used = damping;
    let mut ok = false;
    for _ in 0..3 {
        cdata.s_inv.copy_from(&cdata.s);
        for k in 0..nc {
            cdata.s_inv[(k, k)] += used;
        }
        if llt_in_place(nc, cdata.s_inv.as_mut_slice(), 1e-12 * scale) {
            ok = true;
            break;
        }
        used = if used == 0.0 { 1e-10 * scale } else { used * 1e3 };
    }
    if !ok {
        return Err(DynamicsError::Numerical("the contact KKT system could not be factorised (Jc M^-1 Jc^T singular)".into()));
    }
    cdata.damping_used = used;
    // z = U^-1 (tau - b);  lambda = S^-1 (-a0 - (D^-1 Y)^T z)
    for ((z, t), b) in cdata.z.iter_mut().zip(tau).zip(data.nle.iter()) {
        *z = t - b;
    }
    udut_forward(model, ut, cdata.z.as_mut_slice());
    {
        let (yd, z) = (cdata.yd.as_slice(), cdata.z.as_slice());
        for r in 0..nc {
            let w = dot(&yd[r * nv..(r + 1) * nv], z);
            cdata.lambda[r] = -cdata.a0[r] - w;
        }
    }
    llt_solve_in_place(nc, cdata.s_inv.as_slice(), cdata.lambda.as_mut_slice());
    // ddq = U^-T D^-1 (z + Y lambda)
    cdata.ddq.copy_from(&cdata.z);
    {
        let (y, l, x) = (cdata.y.as_slice(), cdata.lambda.as_slice(), cdata.ddq.as_mut_slice());
        for (r, lr) in l.iter().enumerate() {
            for (xk, yk) in x.iter_mut().zip(&y[r * nv..(r + 1) * nv]) {
                *xk += lr * yk;
            }
        }
    }
    udut_backward(model, u, dinv, cdata.ddq.as_mut_slice());
    data.ddq.copy_from(&cdata.ddq);
    Ok(())
}

/// Derivatives of the contact dynamics at the last [`contact_dynamics`] solution (same
/// arguments): fills `cdata.ddq_dq/dv/dtau`, `cdata.dlambda_dq/dv/dtau` and `cdata.da0_dx`.
#[allow(clippy::too_many_arguments)]
pub fn contact_dynamics_derivatives(model: &Model, data: &mut Data, contacts: &[Contact], cdata: &mut ContactData, q: &[f64], v: &[f64]) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_contacts(model, contacts, cdata)?;
    fma_dispatch!(derivatives_body(model: &Model, data: &mut Data, contacts: &[Contact], cdata: &mut ContactData, q: &[f64], v: &[f64]) -> Result<()>)
}

/// The body of [`contact_dynamics_derivatives`] after the argument checks.
#[inline(always)]
fn derivatives_body(model: &Model, data: &mut Data, contacts: &[Contact], cdata: &mut ContactData, q: &[f64], v: &[f64]) -> Result<()> {
    let nv = model.nv;
    let nc = cdata.nc;
    // Contact forces as external forces on the joints.
    for f in cdata.fext.iter_mut() {
        *f = Force::zero();
    }
    for (ci, c) in contacts.iter().enumerate() {
        let fr = &model.frames[c.frame];
        let off = cdata.offsets[ci];
        let l = &cdata.lambda;
        let f = match c.kind {
            ContactType::Six => Force::new(Vec3::new(l[off], l[off + 1], l[off + 2]), Vec3::new(l[off + 3], l[off + 4], l[off + 5])),
            ContactType::Three => Force::new(Vec3::new(l[off], l[off + 1], l[off + 2]), Vec3::zeros()),
        };
        cdata.fext[fr.parent_joint] += fr.placement.act_force(&f);
    }
    // RNEA derivatives at (q, v, ddq) with the contact forces: velocity-level pass, composites,
    // then the accelerations (data.ddq = cdata.ddq) and the derivative pass.
    data.ddq.copy_from(&cdata.ddq);
    world::forward::<true, true>(model, data, q, v, None, Some(&cdata.fext), true);
    world::backward(model, data, world::Outputs { mass_matrix: false, tau: true, derivatives: false, second_pass: false });
    world::forward_accelerations(model, data);
    world::backward(model, data, world::Outputs { mass_matrix: false, tau: true, derivatives: true, second_pass: true });
    // d a0 / dx for each contact.
    for (ci, c) in contacts.iter().enumerate() {
        let fr = &model.frames[c.frame];
        joint_acceleration_derivatives(model, data, fr.parent_joint, ReferenceFrame::Local, &mut cdata.fd);
        joint_to_frame_derivatives(model, data, fr.parent_joint, &fr.placement, ReferenceFrame::Local, &mut cdata.fd);
        let off = cdata.offsets[ci];
        let [kp, kd] = c.gains;
        let fd = &cdata.fd;
        match c.kind {
            ContactType::Six => {
                for r in 0..6 {
                    for k in 0..nv {
                        cdata.da0_dx[(off + r, k)] = fd.a_dq[(r, k)];
                        cdata.da0_dx[(off + r, nv + k)] = fd.a_dv[(r, k)];
                    }
                }
                if kp != 0.0 {
                    let jl = jlog6(&c.reference.inv_mul(&cdata.o_mf[ci]));
                    for k in 0..nv {
                        let col = jl * fd.a_da.column(k);
                        for r in 0..6 {
                            cdata.da0_dx[(off + r, k)] += kp * col[r];
                        }
                    }
                }
                if kd != 0.0 {
                    for r in 0..6 {
                        for k in 0..nv {
                            cdata.da0_dx[(off + r, k)] += kd * fd.v_dq[(r, k)];
                            cdata.da0_dx[(off + r, nv + k)] += kd * fd.a_da[(r, k)];
                        }
                    }
                }
            }
            ContactType::Three => {
                let vf = cdata.v_frame[ci];
                let vv = skew(&vf.linear);
                let vw = skew(&vf.angular);
                let dp_local = cdata.o_mf[ci].rotation.tr_mul(&(cdata.o_mf[ci].translation - c.reference.translation));
                let dps = skew(&dp_local);
                for k in 0..nv {
                    let vdq = col_motion(&fd.v_dq, k);
                    let jk = col_motion(&fd.a_da, k);
                    let mut dq = col_motion(&fd.a_dq, k).linear + vw * vdq.linear - vv * vdq.angular;
                    let mut dv = col_motion(&fd.a_dv, k).linear + vw * jk.linear - vv * jk.angular;
                    if kp != 0.0 {
                        dq += (dps * jk.angular + jk.linear) * kp;
                    }
                    if kd != 0.0 {
                        dq += vdq.linear * kd;
                        dv += jk.linear * kd;
                    }
                    for r in 0..3 {
                        cdata.da0_dx[(off + r, k)] = dq[r];
                        cdata.da0_dx[(off + r, nv + k)] = dv[r];
                    }
                }
            }
        }
    }
    // Blocks of the KKT inverse, with G = Jc M^-1 and F = S^-1 G:
    //   ddq_dtau = M^-1 - G^T F,  dlambda_dtau = -F,
    //   dlambda_dx = F dtau_dx - S^-1 da0_dx,  ddq_dx = -M^-1 dtau_dx + G^T dlambda_dx
    // (the last form needs no dense product with the KKT blocks), dtau_dx tree-sparse.
    minv_from_cholesky(model, data);
    // G^T = M^-1 Jc^T (the columns of Jc^T live on the contact chains)
    {
        let (chains, rc) = (&cdata.chains, &cdata.row_contact);
        gemm_sparse_b(nv, nv, nc, 1.0, data.minv.as_slice(), cdata.jct.as_slice(), 0.0, cdata.minv_jt.as_mut_slice(), |r| &chains[rc[r]]);
    }
    // S^-1 (explicit: it multiplies 2 nv + nv right-hand sides), G = (G^T)^T, F = S^-1 G
    llt_inverse(nc, cdata.s_inv.as_slice(), cdata.s.as_mut_slice());
    cdata.g.tr_copy_from(&cdata.minv_jt);
    gemm(nc, nc, nv, 1.0, cdata.s.as_slice(), cdata.g.as_slice(), 0.0, cdata.f_dtau.as_mut_slice());
    // ddq_dtau = M^-1 - G^T F ; dlambda_dtau = -F
    cdata.ddq_dtau.copy_from(&data.minv);
    gemm(nv, nc, nv, -1.0, cdata.minv_jt.as_slice(), cdata.f_dtau.as_slice(), 1.0, cdata.ddq_dtau.as_mut_slice());
    for (o, x) in cdata.dlambda_dtau.as_mut_slice().iter_mut().zip(cdata.f_dtau.as_slice()) {
        *o = -x;
    }
    // dlambda_dx = F dtau_dx - S^-1 da0_dx ;  ddq_dx = -M^-1 dtau_dx + G^T dlambda_dx
    let pattern = &data.pattern;
    let da0 = cdata.da0_dx.as_slice();
    for (which, dtau) in [(0usize, &data.dtau_dq), (1, &data.dtau_dv)] {
        let (dl, dd) = if which == 0 { (&mut cdata.dlambda_dq, &mut cdata.ddq_dq) } else { (&mut cdata.dlambda_dv, &mut cdata.ddq_dv) };
        let da0x = &da0[which * nv * nc..(which + 1) * nv * nc];
        gemm(nc, nc, nv, -1.0, cdata.s.as_slice(), da0x, 0.0, dl.as_mut_slice());
        gemm_sparse_b(nc, nv, nv, 1.0, cdata.f_dtau.as_slice(), dtau.as_slice(), 1.0, dl.as_mut_slice(), |j| pattern.column(j));
        gemm_sparse_b(nv, nv, nv, -1.0, data.minv.as_slice(), dtau.as_slice(), 0.0, dd.as_mut_slice(), |j| pattern.column(j));
        gemm(nv, nc, nv, 1.0, cdata.minv_jt.as_slice(), dl.as_slice(), 1.0, dd.as_mut_slice());
    }
    Ok(())
}
