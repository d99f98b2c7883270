//! World-frame recursions shared by the CRBA, the "all terms" pass of the contact dynamics and
//! the RNEA / ABA derivatives (Carpentier & Mansard 2018, as Pinocchio implements them).
//!
//! The forward pass fills `data.li_mi`, `data.o_mi`, the LOCAL velocities `data.v`, the world motion subspaces `data.j`, the
//! world inertias `data.o_ycrb` (and `data.oinertias`) and, with velocities, `data.ov`,
//! `data.oa`, `data.oa_gf`, `data.oh`, `data.of` (and, for the derivatives, `data.doy` and the
//! kinematic derivative columns `data.dj`, `data.dvdq`, `data.dadq`, `data.dadv`). The backward
//! pass accumulates the composite inertias, variations and forces and writes the requested
//! outputs. Matrices are written only on the tree's sparsity pattern: callers zero them first.

use crate::data::{cols6, cols6_mut, Data};
use crate::joint::JointType;
use crate::kinematics::{joint_li, joint_motion};
use crate::model::Model;
use crate::spatial::{cross, m3col, Force, InertiaVariation, Motion, Vec3};

/// Sum of `J_k x_k` over the columns of joint `i` (a world-frame joint motion).
#[inline(always)]
fn joint_world_motion(kind: &JointType, jcols: &[[f64; 6]], o: &crate::spatial::SE3, iv: usize, x: &[f64]) -> Motion {
    match kind {
        JointType::FreeFlyer => o.act_motion(&Motion::from_slice(&x[iv..iv + 6])),
        _ => Motion::from_array(&jcols[iv]).scale(x[iv]),
    }
}

/// World-frame forward pass. `VEL`: velocities, accelerations (zero joint accelerations when
/// `a` is `None`), momenta and forces; `DER`: also the kinematic derivative columns and the
/// inertia variations. `gravity` folds `-g` into `oa_gf` (as the dynamics needs); `data.oa`
/// never contains gravity.
#[inline(always)]
pub(crate) fn forward<const VEL: bool, const DER: bool>(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    v: &[f64],
    a: Option<&[f64]>,
    fext: Option<&[Force]>,
    gravity: bool,
) {
    let g = model.gravity;
    if VEL {
        data.ov[0] = Motion::zero();
        data.oa[0] = Motion::zero();
        data.oa_gf[0] = if gravity { -g } else { Motion::zero() };
    }
    for i in 1..model.njoints() {
        let li = joint_li(model, i, q);
        let p = model.parents[i];
        let om = if p > 0 { data.o_mi[p].mul(&li) } else { li };
        data.li_mi[i] = li;
        data.o_mi[i] = om;
        let jt = &model.joints[i];
        let (iv, nvj) = (jt.idx_v, jt.nv());
        {
            let jc = cols6_mut(&mut data.j);
            match jt.kind {
                JointType::FreeFlyer => {
                    for k in 0..3 {
                        let c = m3col(&om.rotation, k);
                        jc[iv + k] = Motion::new(c, Vec3::zeros()).to_array();
                        jc[iv + 3 + k] = Motion::new(cross(&om.translation, &c), c).to_array();
                    }
                }
                _ => jc[iv] = jt.kind.world_axis(&om).to_array(),
            }
        }
        let y = om.act_inertia(&model.inertias[i]);
        data.o_ycrb[i] = y;
        if !VEL {
            continue;
        }
        data.oinertias[i] = y;
        let jc = cols6(&data.j);
        let vj = joint_world_motion(&jt.kind, jc, &om, iv, v);
        let (ovp, oagfp) = (data.ov[p], data.oa_gf[p]);
        let ov = ovp + vj;
        let mut oagf = oagfp + ovp.cross(&vj);
        if let Some(a) = a {
            oagf += joint_world_motion(&jt.kind, jc, &om, iv, a);
        }
        // LOCAL joint velocities too (callers read them after the dynamics, as with Pinocchio)
        let vjl = joint_motion(model, i, v);
        data.v[i] = if p > 0 { li.act_inv_motion(&data.v[p]) + vjl } else { vjl };
        data.ov[i] = ov;
        data.oa_gf[i] = oagf;
        data.oa[i] = if gravity { oagf + g } else { oagf };
        let oh = y.mul_motion(&ov);
        let mut of = y.mul_motion(&oagf) + ov.cross_force(&oh);
        if let Some(fe) = fext {
            of -= om.act_force(&fe[i]);
        }
        data.oh[i] = oh;
        data.of[i] = of;
        if DER {
            data.doy[i] = InertiaVariation::new(&y, &ov, &oh);
            let Data { j, dj, dvdq, dadq, dadv, .. } = data;
            let (jc, djc, dvc, daqc, davc) = (cols6(j), cols6_mut(dj), cols6_mut(dvdq), cols6_mut(dadq), cols6_mut(dadv));
            for k in iv..iv + nvj {
                let jk = Motion::from_array(&jc[k]);
                let djk = ov.cross(&jk);
                let dv = if p > 0 { ovp.cross(&jk) } else { Motion::zero() };
                if a.is_some() {
                    // with a = None, `forward_accelerations` computes dadq once the joint
                    // accelerations are known
                    let daq = if p > 0 { oagfp.cross(&jk) + ovp.cross(&dv) } else { oagfp.cross(&jk) };
                    daqc[k] = daq.to_array();
                }
                djc[k] = djk.to_array();
                dvc[k] = dv.to_array();
                davc[k] = (djk + dv).to_array();
            }
        }
    }
}

/// Second forward pass after `forward::<true, true>(.., a = None, ..)`: adds the world
/// acceleration of the joint accelerations `data.ddq` to `data.oa` and `data.oa_gf`, writes the force
/// increments `data.wf[i] = oY_i acc_i` (not composite) and the columns `data.dadq`.
#[inline(always)]
pub(crate) fn forward_accelerations(model: &Model, data: &mut Data) {
    data.wm[0] = Motion::zero();
    let Data { j, o_mi, ov, oa, oa_gf, oinertias, wm, wf, dvdq, dadq, ddq, .. } = data;
    let a = ddq.as_slice();
    let (jc, dvc, daqc) = (cols6(j), cols6(dvdq), cols6_mut(dadq));
    for i in 1..model.njoints() {
        let p = model.parents[i];
        let jt = &model.joints[i];
        let (iv, nvj) = (jt.idx_v, jt.nv());
        let (oagfp, ovp) = (oa_gf[p], ov[p]);
        for k in iv..iv + nvj {
            let jk = Motion::from_array(&jc[k]);
            let daq = if p > 0 { oagfp.cross(&jk) + ovp.cross(&Motion::from_array(&dvc[k])) } else { oagfp.cross(&jk) };
            daqc[k] = daq.to_array();
        }
        let acc = wm[p] + joint_world_motion(&jt.kind, jc, &o_mi[i], iv, a);
        wm[i] = acc;
        oa_gf[i] += acc;
        oa[i] += acc;
        wf[i] = oinertias[i].mul_motion(&acc);
    }
}

/// What the backward pass writes.
#[derive(Clone, Copy)]
pub(crate) struct Outputs {
    /// Upper and lower triangles of `data.m` on the sparsity pattern (no armature).
    pub mass_matrix: bool,
    /// `data.tau[k] = J_k . of` (composite forces; needs the forward pass with velocities).
    pub tau: bool,
    /// `data.dtau_dq`, `data.dtau_dv` on the sparsity pattern (needs `forward::<true, true>`).
    pub derivatives: bool,
    /// `data.o_ycrb` is already composite (a previous backward pass accumulated it) and `data.of`
    /// holds composite forces to which the increments `data.wf` (accumulated here) are added.
    pub second_pass: bool,
}

/// Backward pass: accumulates `data.o_ycrb` (and `data.of`, `data.doy` when used) into composite
/// quantities and writes the requested outputs.
#[inline(always)]
pub(crate) fn backward(model: &Model, data: &mut Data, out: Outputs) {
    let nv = model.nv;
    let Data { j, dadq, dadv, dvdq, dfda, dfdq, dfdv, dyj, m, dtau_dq, dtau_dv, tau, o_ycrb: oyc, doy, of, wf, .. } = data;
    let jc = cols6(j);
    let (daqc, davc, dvc) = (cols6(dadq), cols6(dadv), cols6(dvdq));
    let (fac, fqc, fvc) = (cols6_mut(dfda), cols6_mut(dfdq), cols6_mut(dfdv));
    let (ms, dqs, dvs, taus) = (m.as_mut_slice(), dtau_dq.as_mut_slice(), dtau_dv.as_mut_slice(), tau.as_mut_slice());
    for i in (1..model.njoints()).rev() {
        let jt = &model.joints[i];
        let (iv, nvj) = (jt.idx_v, jt.nv());
        let end = iv + model.nv_subtree[i];
        let y = oyc[i];
        let fi = if out.second_pass { of[i] + wf[i] } else { of[i] };
        let dy = doy[i];
        for k in iv..iv + nvj {
            let jk = Motion::from_array(&jc[k]);
            if out.tau {
                taus[k] = fi.dot(&jk);
            }
            fac[k] = y.mul_motion(&jk).to_array();
            if out.derivatives {
                let dfdv = y.mul_motion(&Motion::from_array(&davc[k])) + dy.mul_motion(&jk);
                let dfdq = y.mul_motion(&Motion::from_array(&daqc[k])) + dy.mul_motion(&Motion::from_array(&dvc[k]));
                fvc[k] = dfdv.to_array();
                fqc[k] = dfdq.to_array();
                dyj[k] = dy.tr_mul_angular(&jk);
            }
        }
        if out.mass_matrix {
            for k in iv..iv + nvj {
                let jk = Motion::from_array(&jc[k]);
                // column k, rows k..end (contiguous), then mirrored into row k
                let (left, right) = ms.split_at_mut((k + 1) * nv);
                let colk = &mut left[k * nv + k..k * nv + end];
                for (dst, fa) in colk.iter_mut().zip(&fac[k..end]) {
                    *dst = Force::from_array(fa).dot(&jk);
                }
                for (col, x) in right[..(end - k - 1) * nv].chunks_exact_mut(nv).zip(&colk[1..]) {
                    col[k] = *x;
                }
            }
        }
        if out.derivatives {
            for k in iv..iv + nvj {
                let jk = Motion::from_array(&jc[k]);
                // row k, columns iv..end
                let cols = dqs[iv * nv..end * nv].chunks_exact_mut(nv).zip(dvs[iv * nv..end * nv].chunks_exact_mut(nv));
                for ((cq, cv), (fq, fv)) in cols.zip(fqc[iv..end].iter().zip(&fvc[iv..end])) {
                    cq[k] = Force::from_array(fq).dot(&jk);
                    cv[k] = Force::from_array(fv).dot(&jk);
                }
            }
            for k in iv..iv + nvj {
                let jk = Motion::from_array(&jc[k]);
                let (daq, dav, dv) = (Motion::from_array(&daqc[k]), Motion::from_array(&davc[k]), Motion::from_array(&dvc[k]));
                let r0 = iv + nvj;
                let (colq, colv) = (&mut dqs[k * nv + r0..k * nv + end], &mut dvs[k * nv + r0..k * nv + end]);
                for ((cq, cv), (fa, dyr)) in colq.iter_mut().zip(colv.iter_mut()).zip(fac[r0..end].iter().zip(&dyj[r0..end])) {
                    let fa = Force::from_array(fa);
                    *cq = fa.dot(&daq) + dyr.dot(&dv.angular);
                    *cv = fa.dot(&dav) + dyr.dot(&jk.angular);
                }
            }
            for k in iv..iv + nvj {
                let jk = Motion::from_array(&jc[k]);
                let f = Force::from_array(&fqc[k]) + jk.cross_force(&fi);
                fqc[k] = f.to_array();
            }
        }
        let p = model.parents[i];
        if p > 0 {
            if out.second_pass {
                let w = wf[i];
                wf[p] += w;
            } else {
                oyc[p].add_assign(&y);
                if out.tau || out.derivatives {
                    of[p] += fi;
                }
            }
            if out.derivatives {
                doy[p].add_assign(&dy);
            }
        }
    }
}
