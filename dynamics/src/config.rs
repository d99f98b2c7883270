//! Configuration-space (Lie group) operations over a whole model: neutral, integrate,
//! difference and their Jacobians, random configurations and normalisation.

use crate::error::{DynamicsError, Result};
use crate::joint::JointType;
use crate::model::{check_vector, Model};
use nalgebra::{DMatrix, DVector};
use rand::Rng;

/// Which argument a Jacobian is taken with respect to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arg {
    /// The first argument (`q` of integrate, `q0` of difference).
    Arg0,
    /// The second argument (`v` of integrate, `q1` of difference).
    Arg1,
}

impl Arg {
    fn index(self) -> usize {
        match self {
            Arg::Arg0 => 0,
            Arg::Arg1 => 1,
        }
    }
}

/// The neutral configuration.
pub fn neutral(model: &Model) -> DVector<f64> {
    let mut q = DVector::zeros(model.nq);
    for j in model.joints.iter().skip(1) {
        j.kind.neutral(&mut q.as_mut_slice()[j.idx_q..j.idx_q + j.nq()]);
    }
    q
}

/// `out = q (+) v` without checks or allocation.
pub fn integrate_into(model: &Model, q: &[f64], v: &[f64], out: &mut [f64]) {
    for j in model.joints.iter().skip(1) {
        let (iq, iv) = (j.idx_q, j.idx_v);
        j.kind.integrate(&q[iq..iq + j.nq()], &v[iv..iv + j.nv()], &mut out[iq..iq + j.nq()]);
    }
}

/// `q (+) v`.
pub fn integrate(model: &Model, q: &[f64], v: &[f64]) -> Result<DVector<f64>> {
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    let mut out = DVector::zeros(model.nq);
    integrate_into(model, q, v, out.as_mut_slice());
    Ok(out)
}

/// `out = q1 (-) q0` without checks or allocation.
pub fn difference_into(model: &Model, q0: &[f64], q1: &[f64], out: &mut [f64]) {
    for j in model.joints.iter().skip(1) {
        let (iq, iv) = (j.idx_q, j.idx_v);
        j.kind.difference(&q0[iq..iq + j.nq()], &q1[iq..iq + j.nq()], &mut out[iv..iv + j.nv()]);
    }
}

/// `q1 (-) q0`: the tangent vector `v` such that `integrate(q0, v) = q1`.
pub fn difference(model: &Model, q0: &[f64], q1: &[f64]) -> Result<DVector<f64>> {
    check_vector("q0", q0, model.nq)?;
    check_vector("q1", q1, model.nq)?;
    let mut out = DVector::zeros(model.nv);
    difference_into(model, q0, q1, out.as_mut_slice());
    Ok(out)
}

/// Jacobian of `integrate(q, v)` w.r.t. `q` or `v`, into a preallocated `nv x nv` matrix.
pub fn d_integrate_into(model: &Model, q: &[f64], v: &[f64], arg: Arg, out: &mut DMatrix<f64>) {
    out.as_mut_slice().fill(0.0);
    for j in model.joints.iter().skip(1) {
        let (iq, iv, nv) = (j.idx_q, j.idx_v, j.nv());
        j.kind.d_integrate(&q[iq..iq + j.nq()], &v[iv..iv + nv], arg.index(), out.view_mut((iv, iv), (nv, nv)));
    }
}

/// Jacobian of `integrate(q, v)` w.r.t. `q` (`Arg0`) or `v` (`Arg1`).
pub fn d_integrate(model: &Model, q: &[f64], v: &[f64], arg: Arg) -> Result<DMatrix<f64>> {
    check_vector("q", q, model.nq)?;
    check_vector("v", v, model.nv)?;
    let mut out = DMatrix::zeros(model.nv, model.nv);
    d_integrate_into(model, q, v, arg, &mut out);
    Ok(out)
}

/// Jacobian of `difference(q0, q1)` w.r.t. `q0` or `q1`, into a preallocated `nv x nv` matrix.
pub fn d_difference_into(model: &Model, q0: &[f64], q1: &[f64], arg: Arg, out: &mut DMatrix<f64>) {
    out.as_mut_slice().fill(0.0);
    for j in model.joints.iter().skip(1) {
        let (iq, iv, nv, nq) = (j.idx_q, j.idx_v, j.nv(), j.nq());
        j.kind.d_difference(&q0[iq..iq + nq], &q1[iq..iq + nq], arg.index(), out.view_mut((iv, iv), (nv, nv)));
    }
}

/// Jacobian of `difference(q0, q1)` w.r.t. `q0` (`Arg0`) or `q1` (`Arg1`).
pub fn d_difference(model: &Model, q0: &[f64], q1: &[f64], arg: Arg) -> Result<DMatrix<f64>> {
    check_vector("q0", q0, model.nq)?;
    check_vector("q1", q1, model.nq)?;
    let mut out = DMatrix::zeros(model.nv, model.nv);
    d_difference_into(model, q0, q1, arg, &mut out);
    Ok(out)
}

/// A configuration drawn uniformly within the position limits (uniform rotation for free
/// flyers, uniform angle for unbounded joints).
pub fn random_configuration<R: Rng + ?Sized>(model: &Model, rng: &mut R) -> Result<DVector<f64>> {
    let mut q = DVector::zeros(model.nq);
    for (i, j) in model.joints.iter().enumerate().skip(1) {
        let iq = j.idx_q;
        let lo = &model.lower_position_limit;
        let hi = &model.upper_position_limit;
        let uniform = |rng: &mut R, k: usize| -> Result<f64> {
            let (a, b) = (lo[k], hi[k]);
            if !(a.is_finite() && b.is_finite()) || b - a > 1e300 || a > b {
                return Err(DynamicsError::InvalidArgument(format!(
                    "random_configuration needs finite position limits; joint '{}' has [{a}, {b}]",
                    model.names[i]
                )));
            }
            Ok(a + (b - a) * rng.random::<f64>())
        };
        match j.kind {
            JointType::FreeFlyer => {
                for k in 0..3 {
                    q[iq + k] = uniform(rng, iq + k)?;
                }
                // Uniform unit quaternion (Shoemake).
                let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
                let (s1, s2) = ((1.0 - u1).sqrt(), u1.sqrt());
                let tau = std::f64::consts::TAU;
                q[iq + 3] = s1 * (tau * u2).sin();
                q[iq + 4] = s1 * (tau * u2).cos();
                q[iq + 5] = s2 * (tau * u3).sin();
                q[iq + 6] = s2 * (tau * u3).cos();
            }
            JointType::RevoluteUnbounded(_) => {
                let a = std::f64::consts::PI * (2.0 * rng.random::<f64>() - 1.0);
                q[iq] = a.cos();
                q[iq + 1] = a.sin();
            }
            _ => q[iq] = uniform(rng, iq)?,
        }
    }
    Ok(q)
}

/// Normalises quaternions and unit complexes in place.
pub fn normalize(model: &Model, q: &mut [f64]) -> Result<()> {
    check_vector("q", q, model.nq)?;
    for j in model.joints.iter().skip(1) {
        j.kind.normalize(&mut q[j.idx_q..j.idx_q + j.nq()]);
    }
    Ok(())
}

/// True when every quaternion / unit complex has unit norm within `tol`.
pub fn is_normalized(model: &Model, q: &[f64], tol: f64) -> bool {
    model.joints.iter().skip(1).all(|j| {
        let s = &q[j.idx_q..j.idx_q + j.nq()];
        match j.kind {
            JointType::FreeFlyer => ((s[3] * s[3] + s[4] * s[4] + s[5] * s[5] + s[6] * s[6]).sqrt() - 1.0).abs() <= tol,
            JointType::RevoluteUnbounded(_) => ((s[0] * s[0] + s[1] * s[1]).sqrt() - 1.0).abs() <= tol,
            _ => true,
        }
    })
}
