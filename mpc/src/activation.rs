//! Activation functions `a(r)` with gradient `Ar` and diagonal Hessian `Arr`, as Crocoddyl's
//! activation models (same formulas, same Gauss-Newton choices).

use crate::error::{MpcError, Result};
use nalgebra::DVector;

/// An activation model.
#[derive(Clone, Debug, PartialEq)]
pub enum Activation {
    /// `0.5 |r|^2`.
    Quad,
    /// `0.5 r^T diag(w) r`.
    WeightedQuad(DVector<f64>),
    /// `0.5 |min(r - lb, 0)|^2 + 0.5 |max(r - ub, 0)|^2`.
    QuadraticBarrier {
        /// Lower bounds.
        lb: DVector<f64>,
        /// Upper bounds.
        ub: DVector<f64>,
    },
    /// The barrier above with per-entry weights.
    WeightedQuadraticBarrier {
        /// Lower bounds.
        lb: DVector<f64>,
        /// Upper bounds.
        ub: DVector<f64>,
        /// Weights.
        w: DVector<f64>,
    },
    /// `log(1 + |r|^2 / alpha)` (Crocoddyl `QuadFlatLog`; the thesis' `a_L`).
    QuadFlatLog {
        /// Width squared (thesis 0.2 m -> 0.04).
        alpha: f64,
    },
    /// `sum_i sqrt(r_i^2 + eps)` (Crocoddyl `Smooth1Norm`; the thesis' `a_1`).
    Smooth1Norm {
        /// Smoothing.
        eps: f64,
    },
    /// `sqrt(|r|^2 + eps)`.
    Smooth2Norm {
        /// Smoothing.
        eps: f64,
    },
    /// `0.5 (|r| - alpha)^2` when `|r| < alpha`, else 0 (Crocoddyl `2NormBarrier`, GN Hessian).
    NormBarrier {
        /// Threshold.
        alpha: f64,
    },
}

/// Results of an activation.
#[derive(Clone, Debug)]
pub struct ActivationData {
    /// Value.
    pub a_value: f64,
    /// Gradient.
    pub ar: DVector<f64>,
    /// Diagonal of the Hessian.
    pub arr: DVector<f64>,
    aux: DVector<f64>,
    a0: f64,
}

impl ActivationData {
    /// Buffers for a residual of size `nr`.
    pub fn new(nr: usize) -> Self {
        Self { a_value: 0.0, ar: DVector::zeros(nr), arr: DVector::zeros(nr), aux: DVector::zeros(nr), a0: 0.0 }
    }
}

impl Activation {
    /// True when the activation is never negative (weighted forms need non-negative weights;
    /// the parameters of the others are checked positive at construction).
    pub fn is_nonnegative(&self) -> bool {
        match self {
            Activation::WeightedQuad(w) | Activation::WeightedQuadraticBarrier { w, .. } => w.iter().all(|x| *x >= 0.0),
            Activation::Quad
            | Activation::QuadraticBarrier { .. }
            | Activation::QuadFlatLog { .. }
            | Activation::Smooth1Norm { .. }
            | Activation::Smooth2Norm { .. }
            | Activation::NormBarrier { .. } => true,
        }
    }

    /// Validates the parameters for a residual of size `nr`.
    pub fn check(&self, nr: usize) -> Result<()> {
        let size = |what: &str, v: &DVector<f64>| -> Result<()> {
            if v.len() != nr {
                return Err(MpcError::Dimension { what: what.into(), expected: nr, got: v.len() });
            }
            if v.iter().any(|x| x.is_nan()) {
                return Err(MpcError::NonFinite { what: what.into(), index: 0 });
            }
            Ok(())
        };
        let positive = |what: &str, x: f64| -> Result<()> {
            if x > 0.0 && x.is_finite() {
                Ok(())
            } else {
                Err(MpcError::InvalidArgument(format!("{what} must be positive and finite, got {x}")))
            }
        };
        match self {
            Activation::Quad => Ok(()),
            Activation::WeightedQuad(w) => size("activation weights", w),
            Activation::QuadraticBarrier { lb, ub } => {
                size("lower bounds", lb)?;
                size("upper bounds", ub)?;
                if lb.iter().zip(ub.iter()).any(|(a, b)| a > b) {
                    return Err(MpcError::InvalidArgument("a lower bound is above its upper bound".into()));
                }
                Ok(())
            }
            Activation::WeightedQuadraticBarrier { lb, ub, w } => {
                size("lower bounds", lb)?;
                size("upper bounds", ub)?;
                size("activation weights", w)
            }
            Activation::QuadFlatLog { alpha } => positive("alpha", *alpha),
            Activation::Smooth1Norm { eps } | Activation::Smooth2Norm { eps } => positive("eps", *eps),
            Activation::NormBarrier { alpha } => positive("alpha", *alpha),
        }
    }

    /// Evaluates `a(r)` into `d.a_value`.
    pub fn calc(&self, d: &mut ActivationData, r: &DVector<f64>) {
        d.a_value = match self {
            Activation::Quad => 0.5 * r.norm_squared(),
            Activation::WeightedQuad(w) => 0.5 * r.iter().zip(w.iter()).map(|(x, w)| w * x * x).sum::<f64>(),
            Activation::QuadraticBarrier { lb, ub } => {
                let mut s = 0.0;
                for i in 0..r.len() {
                    let lo = (r[i] - lb[i]).min(0.0);
                    let hi = (r[i] - ub[i]).max(0.0);
                    d.aux[i] = lo + hi;
                    s += lo * lo + hi * hi;
                }
                0.5 * s
            }
            Activation::WeightedQuadraticBarrier { lb, ub, w } => {
                let mut s = 0.0;
                for i in 0..r.len() {
                    let lo = (r[i] - lb[i]).min(0.0) * w[i];
                    let hi = (r[i] - ub[i]).max(0.0) * w[i];
                    d.aux[i] = lo + hi;
                    s += lo * lo + hi * hi;
                }
                0.5 * s
            }
            Activation::QuadFlatLog { alpha } => {
                d.a0 = r.norm_squared() / alpha;
                (1.0 + d.a0).ln()
            }
            Activation::Smooth1Norm { eps } => {
                let mut s = 0.0;
                for i in 0..r.len() {
                    d.aux[i] = (r[i] * r[i] + eps).sqrt();
                    s += d.aux[i];
                }
                s
            }
            Activation::Smooth2Norm { eps } => (r.norm_squared() + eps).sqrt(),
            Activation::NormBarrier { alpha } => {
                d.a0 = r.norm();
                if d.a0 < *alpha {
                    0.5 * (d.a0 - alpha) * (d.a0 - alpha)
                } else {
                    0.0
                }
            }
        };
    }

    /// Gradient and diagonal Hessian (after [`Activation::calc`] at the same `r`).
    pub fn calc_diff(&self, d: &mut ActivationData, r: &DVector<f64>) {
        let n = r.len();
        match self {
            Activation::Quad => {
                d.ar.copy_from(r);
                d.arr.as_mut_slice().fill(1.0);
            }
            Activation::WeightedQuad(w) => {
                for i in 0..n {
                    d.ar[i] = w[i] * r[i];
                    d.arr[i] = w[i];
                }
            }
            Activation::QuadraticBarrier { lb, ub } => {
                for i in 0..n {
                    d.ar[i] = d.aux[i];
                    d.arr[i] = if r[i] - lb[i] <= 0.0 || r[i] - ub[i] >= 0.0 { 1.0 } else { 0.0 };
                }
            }
            Activation::WeightedQuadraticBarrier { lb, ub, w } => {
                for i in 0..n {
                    d.ar[i] = d.aux[i] * w[i];
                    d.arr[i] = if r[i] - lb[i] <= 0.0 || r[i] - ub[i] >= 0.0 { w[i] } else { 0.0 };
                }
            }
            Activation::QuadFlatLog { alpha } => {
                let a1 = 2.0 / (alpha + alpha * d.a0);
                for i in 0..n {
                    d.ar[i] = a1 * r[i];
                    d.arr[i] = a1 - a1 * a1 * r[i] * r[i];
                }
            }
            Activation::Smooth1Norm { .. } => {
                for i in 0..n {
                    d.ar[i] = r[i] / d.aux[i];
                    d.arr[i] = 1.0 / (d.aux[i] * d.aux[i] * d.aux[i]);
                }
            }
            Activation::Smooth2Norm { .. } => {
                for i in 0..n {
                    d.ar[i] = r[i] / d.a_value;
                }
                d.arr.as_mut_slice().fill(1.0 / d.a_value.powi(3));
            }
            Activation::NormBarrier { alpha } => {
                if d.a0 < *alpha {
                    for i in 0..n {
                        d.ar[i] = (d.a0 - alpha) / d.a0 * r[i];
                        d.arr[i] = r[i] * r[i] / (d.a0 * d.a0);
                    }
                } else {
                    d.ar.as_mut_slice().fill(0.0);
                    d.arr.as_mut_slice().fill(0.0);
                }
            }
        }
    }

    /// Exact Hessian of the activation at `r` (full matrix; used by target sensitivities).
    pub fn hessian(&self, d: &ActivationData, r: &DVector<f64>) -> nalgebra::DMatrix<f64> {
        let n = r.len();
        match self {
            Activation::QuadFlatLog { alpha } => {
                let a1 = 2.0 / (alpha + alpha * d.a0);
                let mut h = r * r.transpose() * (-a1 * a1);
                for i in 0..n {
                    h[(i, i)] += a1;
                }
                h
            }
            Activation::Smooth2Norm { .. } => {
                let a = d.a_value;
                let mut h = r * r.transpose() * (-1.0 / a.powi(3));
                for i in 0..n {
                    h[(i, i)] += 1.0 / a;
                }
                h
            }
            _ => nalgebra::DMatrix::from_diagonal(&d.arr),
        }
    }
}
