//! The multibody state `x = (q, v)` on the configuration Lie group (Crocoddyl's
//! `StateMultibody`): `ndx = 2 nv`, `diff(x0, x1) = (q1 (-) q0, v1 - v0)`.

use memmo_dynamics::config::{d_difference_into, d_integrate_into, difference_into, integrate_into, Arg};
use memmo_dynamics::{JointType, Model};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// State space of a multibody model.
#[derive(Clone, Debug)]
pub struct StateMultibody {
    model: Arc<Model>,
    /// Configuration dimension.
    pub nq: usize,
    /// Velocity dimension.
    pub nv: usize,
    /// State dimension `nq + nv`.
    pub nx: usize,
    /// Tangent dimension `2 nv`.
    pub ndx: usize,
    /// Every joint is a bounded revolute or prismatic joint: the configuration space is a
    /// vector space, so `(-)`/`(+)` are subtraction/addition and their Jacobians identities.
    vector_space: bool,
}

impl StateMultibody {
    /// The state space of `model`.
    pub fn new(model: Arc<Model>) -> Self {
        let (nq, nv) = (model.nq, model.nv);
        let vector_space = model.joints.iter().skip(1).all(|j| matches!(j.kind, JointType::Revolute(_) | JointType::Prismatic(_)));
        Self { model, nq, nv, nx: nq + nv, ndx: 2 * nv, vector_space }
    }

    /// True when `(-)`, `(+)` are plain subtraction and addition (every joint a bounded
    /// revolute or prismatic one), so the integrator Jacobians are identities.
    pub fn is_vector_space(&self) -> bool {
        self.vector_space
    }

    /// The underlying model.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// `(neutral, 0)`.
    pub fn zero(&self) -> DVector<f64> {
        let mut x = DVector::zeros(self.nx);
        x.rows_mut(0, self.nq).copy_from(&memmo_dynamics::neutral(&self.model));
        x
    }

    /// `out = x1 (-) x0`.
    pub fn diff(&self, x0: &[f64], x1: &[f64], out: &mut [f64]) {
        if self.vector_space {
            for ((o, a), b) in out[..self.nx].iter_mut().zip(&x0[..self.nx]).zip(&x1[..self.nx]) {
                *o = b - a;
            }
            return;
        }
        let (nq, nv) = (self.nq, self.nv);
        difference_into(&self.model, &x0[..nq], &x1[..nq], &mut out[..nv]);
        for k in 0..nv {
            out[nv + k] = x1[nq + k] - x0[nq + k];
        }
    }

    /// `out = x (+) dx`.
    pub fn integrate(&self, x: &[f64], dx: &[f64], out: &mut [f64]) {
        if self.vector_space {
            for ((o, a), b) in out[..self.nx].iter_mut().zip(&x[..self.nx]).zip(&dx[..self.nx]) {
                *o = a + b;
            }
            return;
        }
        let (nq, nv) = (self.nq, self.nv);
        integrate_into(&self.model, &x[..nq], &dx[..nv], &mut out[..nq]);
        for k in 0..nv {
            out[nq + k] = x[nq + k] + dx[nv + k];
        }
    }

    /// Jacobians of `diff(x0, x1)` w.r.t. `x0` (`first`) and/or `x1` (`second`), each ndx x ndx.
    /// `scratch` is an nv x nv workspace.
    pub fn jdiff(&self, x0: &[f64], x1: &[f64], first: Option<&mut DMatrix<f64>>, second: Option<&mut DMatrix<f64>>, scratch: &mut DMatrix<f64>) {
        let (nq, nv) = (self.nq, self.nv);
        if let Some(j) = first {
            j.as_mut_slice().fill(0.0);
            d_difference_into(&self.model, &x0[..nq], &x1[..nq], Arg::Arg0, scratch);
            j.view_mut((0, 0), (nv, nv)).copy_from(scratch);
            for k in 0..nv {
                j[(nv + k, nv + k)] = -1.0;
            }
        }
        if let Some(j) = second {
            j.as_mut_slice().fill(0.0);
            d_difference_into(&self.model, &x0[..nq], &x1[..nq], Arg::Arg1, scratch);
            j.view_mut((0, 0), (nv, nv)).copy_from(scratch);
            for k in 0..nv {
                j[(nv + k, nv + k)] = 1.0;
            }
        }
    }

    /// Writes only the per-joint diagonal blocks of `d diff(x0, x1) / d x1` into `j` (whose other
    /// entries must already be zero: the structure never changes, so callers zero it once).
    pub fn jdiff_second_blocks(&self, x0: &[f64], x1: &[f64], j: &mut DMatrix<f64>) {
        let (nq, nv) = (self.nq, self.nv);
        if self.vector_space {
            for k in 0..self.ndx {
                j[(k, k)] = 1.0;
            }
            return;
        }
        for jt in self.model.joints.iter().skip(1) {
            let (iq, iv, n) = (jt.idx_q, jt.idx_v, jt.nv());
            let nqj = jt.nq();
            jt.kind.d_difference(&x0[iq..iq + nqj], &x1[iq..iq + nqj], 1, j.view_mut((iv, iv), (n, n)));
        }
        let _ = nq;
        for k in 0..nv {
            j[(nv + k, nv + k)] = 1.0;
        }
    }

    /// The configuration blocks of the Jacobians of `integrate(x, dx)`: `jq = d/dq` and
    /// `jv = d/d(dq)` (nv x nv each; the velocity blocks are identities).
    pub fn jintegrate_blocks(&self, x: &[f64], dx: &[f64], jq: &mut DMatrix<f64>, jv: &mut DMatrix<f64>) {
        let (nq, nv) = (self.nq, self.nv);
        if self.vector_space {
            jq.fill_with_identity();
            jv.fill_with_identity();
            return;
        }
        d_integrate_into(&self.model, &x[..nq], &dx[..nv], Arg::Arg0, jq);
        d_integrate_into(&self.model, &x[..nq], &dx[..nv], Arg::Arg1, jv);
    }
}
