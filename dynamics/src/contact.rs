//! Contact-constrained forward dynamics (thesis (3.43)-(3.46)): the KKT system
//! `[[M, Jc^T], [Jc, 0]] [a; -lambda] = [tau - b; -a0]` for rigid 6D and 3D frame contacts
//! with Baumgarte stabilisation, and its analytical derivatives w.r.t. state and torque.
//! Conventions (LOCAL contact frames, signs, drift) are Crocoddyl's.

use crate::crba::{add_armature, cholesky_decompose, cholesky_solve_in_place, minv_from_cholesky};
use crate::data::{col_motion, Data};
use crate::world;
use crate::derivatives::{joint_acceleration_derivatives, joint_to_frame_derivatives, rnea_derivatives_impl, FrameAccelerationDerivatives};
use crate::error::{DynamicsError, Result};
use crate::jacobian::jacobian_from_world;
use crate::kinematics::{check_data, check_frame, ReferenceFrame};
use crate::model::{check_vector, FrameIndex, Model};
use crate::spatial::{jlog6, log6, skew, Force, Mat3, Motion, Vec3, SE3};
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
    tau_res: DVector<f64>,
    minv_jt: DMatrix<f64>,
    s: DMatrix<f64>,
    s_inv: DMatrix<f64>,
    f_dtau: DMatrix<f64>,
    jminv: DMatrix<f64>,
    a_dtau: DMatrix<f64>,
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
            tau_res: DVector::zeros(nv),
            minv_jt: DMatrix::zeros(nv, nc),
            s: DMatrix::zeros(nc, nc),
            s_inv: DMatrix::zeros(nc, nc),
            f_dtau: DMatrix::zeros(nc, nv),
            jminv: DMatrix::zeros(nc, nv),
            a_dtau: DMatrix::zeros(nv, nv),
            jac6: DMatrix::zeros(6, nv),
            fd: FrameAccelerationDerivatives::new(model),
        }
    }

    fn fits(&self, model: &Model, contacts: &[Contact]) -> bool {
        self.offsets.len() == contacts.len()
            && self.jc.ncols() == model.nv
            && self.nc == contacts.iter().map(|c| c.kind.dim()).sum::<usize>()
    }
}

/// In-place Cholesky `A = L L^T` of a small dense SPD matrix (lower triangle of `a` overwritten).
fn llt_in_place(a: &mut DMatrix<f64>, min_pivot: f64) -> bool {
    let n = a.nrows();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > min_pivot) || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    true
}

fn llt_solve_in_place(l: &DMatrix<f64>, x: &mut [f64]) {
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
pub(crate) fn compute_all_terms_impl(model: &Model, data: &mut Data, q: &[f64], v: &[f64]) {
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
    compute_all_terms_impl(model, data, q, v);
    contact_kinematics(model, data, contacts, cdata);
    solve_kkt(model, data, cdata, tau, damping)
}

/// Jacobians, drifts and Baumgarte terms of every contact (after `compute_all_terms_impl`).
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

fn solve_kkt(model: &Model, data: &mut Data, cdata: &mut ContactData, tau: &[f64], damping: f64) -> Result<()> {
    let nv = model.nv;
    let nc = cdata.nc;
    cholesky_decompose(model, data)?;
    for k in 0..nv {
        cdata.tau_res[k] = tau[k] - data.nle[k];
    }
    cholesky_solve_in_place(model, data, cdata.tau_res.as_mut_slice());
    // Minv Jc^T, column by column.
    for r in 0..nc {
        for k in 0..nv {
            cdata.minv_jt[(k, r)] = cdata.jc[(r, k)];
        }
        let col = &mut cdata.minv_jt.as_mut_slice()[r * nv..(r + 1) * nv];
        cholesky_solve_in_place(model, data, col);
    }
    cdata.s.gemm(1.0, &cdata.jc, &cdata.minv_jt, 0.0);
    let scale = (0..nc).map(|k| cdata.s[(k, k)].abs()).fold(0.0_f64, f64::max).max(1e-300);
    let mut used = damping;
    let mut ok = false;
    for _ in 0..3 {
        cdata.s_inv.copy_from(&cdata.s);
        for k in 0..nc {
            cdata.s_inv[(k, k)] += used;
        }
        if llt_in_place(&mut cdata.s_inv, 1e-12 * scale) {
            ok = true;
            break;
        }
        used = if used == 0.0 { 1e-10 * scale } else { used * 1e3 };
    }
    if !ok {
        return Err(DynamicsError::Numerical("the contact KKT system could not be factorised (Jc M^-1 Jc^T singular)".into()));
    }
    cdata.damping_used = used;
    // lambda = (J Minv J^T)^-1 (-J ddq_free - a0)
    for r in 0..nc {
        let mut s = -cdata.a0[r];
        for k in 0..nv {
            s -= cdata.jc[(r, k)] * cdata.tau_res[k];
        }
        cdata.lambda[r] = s;
    }
    llt_solve_in_place(&cdata.s_inv, cdata.lambda.as_mut_slice());
    // ddq = ddq_free + Minv Jc^T lambda
    cdata.ddq.copy_from(&cdata.tau_res);
    cdata.ddq.gemv(1.0, &cdata.minv_jt, &cdata.lambda, 1.0);
    data.ddq.copy_from(&cdata.ddq);
    Ok(())
}

/// Derivatives of the contact dynamics at the last [`contact_dynamics`] solution (same
/// arguments): fills `cdata.ddq_dq/dv/dtau`, `cdata.dlambda_dq/dv/dtau` and `cdata.da0_dx`.
#[allow(clippy::too_many_arguments)]
pub fn contact_dynamics_derivatives(
    model: &Model,
    data: &mut Data,
    contacts: &[Contact],
    cdata: &mut ContactData,
    q: &[f64],
    v: &[f64],
) -> Result<()> {
    check_data(model, data)?;
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    check_contacts(model, contacts, cdata)?;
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
    let ddq = cdata.ddq.clone_owned();
    let fext = std::mem::take(&mut cdata.fext);
    rnea_derivatives_impl(model, data, q, v, ddq.as_slice(), Some(&fext));
    cdata.fext = fext;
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
    // Blocks of the KKT inverse. S^-1 from the factor (small, nc x nc).
    cdata.s.fill_with_identity();
    for c in 0..nc {
        let col = &mut cdata.s.as_mut_slice()[c * nc..(c + 1) * nc];
        llt_solve_in_place(&cdata.s_inv, col);
    }
    // f_dtau = S^-1 Jc Minv   (nc x nv)
    cdata.jminv.tr_copy_from(&cdata.minv_jt);
    cdata.f_dtau.gemm(1.0, &cdata.s, &cdata.jminv, 0.0);
    // a_dtau = Minv - (Minv Jc^T) f_dtau
    minv_from_cholesky(model, data);
    cdata.a_dtau.copy_from(&data.minv);
    cdata.a_dtau.gemm(-1.0, &cdata.minv_jt, &cdata.f_dtau, 1.0);
    // a_da = f_dtau^T ; f_da = -S^-1
    let da0_dq = cdata.da0_dx.columns(0, nv);
    let da0_dv = cdata.da0_dx.columns(nv, nv);
    cdata.ddq_dq.gemm(-1.0, &cdata.a_dtau, &data.dtau_dq, 0.0);
    cdata.ddq_dq.gemm_tr(-1.0, &cdata.f_dtau, &da0_dq, 1.0);
    cdata.ddq_dv.gemm(-1.0, &cdata.a_dtau, &data.dtau_dv, 0.0);
    cdata.ddq_dv.gemm_tr(-1.0, &cdata.f_dtau, &da0_dv, 1.0);
    cdata.ddq_dtau.copy_from(&cdata.a_dtau);
    cdata.dlambda_dq.gemm(1.0, &cdata.f_dtau, &data.dtau_dq, 0.0);
    cdata.dlambda_dq.gemm(-1.0, &cdata.s, &da0_dq, 1.0);
    cdata.dlambda_dv.gemm(1.0, &cdata.f_dtau, &data.dtau_dv, 0.0);
    cdata.dlambda_dv.gemm(-1.0, &cdata.s, &da0_dv, 1.0);
    cdata.dlambda_dtau.copy_from(&cdata.f_dtau);
    cdata.dlambda_dtau.neg_mut();
    Ok(())
}
