//! Explicit (semi-implicit) Euler integration of a differential action model (Crocoddyl's
//! `IntegratedActionModelEuler`): `v' = v + a dt`, `q' = q (+) v' dt`, cost `dt * l`.

use crate::dam::{DamData, DifferentialActionModel};
use crate::error::{MpcError, Result};
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

/// A discrete-time action model.
#[derive(Debug)]
pub struct IntegratedActionModelEuler {
    /// The continuous-time model.
    pub dam: Arc<DifferentialActionModel>,
    /// Time step (0 for terminal models).
    pub dt: f64,
}

/// Buffers of a discrete action model.
#[derive(Clone, Debug)]
pub struct ActionData {
    /// Continuous-time buffers.
    pub dam: DamData,
    /// Next state.
    pub xnext: DVector<f64>,
    /// Cost of the step.
    pub cost: f64,
    /// d x' / d x (ndx x ndx).
    pub fx: DMatrix<f64>,
    /// d x' / d u (ndx x nu).
    pub fu: DMatrix<f64>,
    /// Cost gradient w.r.t. x.
    pub lx: DVector<f64>,
    /// Cost gradient w.r.t. u.
    pub lu: DVector<f64>,
    /// Cost Hessian xx.
    pub lxx: DMatrix<f64>,
    /// Cost Hessian xu.
    pub lxu: DMatrix<f64>,
    /// Cost Hessian uu.
    pub luu: DMatrix<f64>,
    dx: DVector<f64>,
    pub(crate) jq: DMatrix<f64>,
    pub(crate) jv: DMatrix<f64>,
    tmp: DMatrix<f64>,
    /// Whether `calc_diff` forms the dense `fx`, `fu` (true by default; a shooting problem
    /// whose backward pass uses the structured step clears it, as writing them costs a
    /// pass over `ndx^2` entries per knot that nothing reads).
    pub(crate) dense_jacobians: bool,
}

impl IntegratedActionModelEuler {
    /// Euler integration of `dam` with time step `dt` (>= 0).
    pub fn new(dam: Arc<DifferentialActionModel>, dt: f64) -> Result<Self> {
        if !(dt >= 0.0 && dt.is_finite()) {
            return Err(MpcError::InvalidArgument(format!("the time step must be finite and >= 0, got {dt}")));
        }
        Ok(Self { dam, dt })
    }

    /// Control dimension.
    pub fn nu(&self) -> usize {
        self.dam.nu()
    }

    /// State dimension.
    pub fn nx(&self) -> usize {
        self.dam.state.nx
    }

    /// Tangent dimension.
    pub fn ndx(&self) -> usize {
        self.dam.state.ndx
    }

    /// Buffers for this model.
    pub fn create_data(&self) -> ActionData {
        let s = &self.dam.state;
        let (nv, ndx, nu) = (s.nv, s.ndx, self.nu());
        ActionData {
            dam: self.dam.create_data(),
            xnext: DVector::zeros(s.nx),
            cost: 0.0,
            fx: DMatrix::zeros(ndx, ndx),
            fu: DMatrix::zeros(ndx, nu),
            lx: DVector::zeros(ndx),
            lu: DVector::zeros(nu),
            lxx: DMatrix::zeros(ndx, ndx),
            lxu: DMatrix::zeros(ndx, nu),
            luu: DMatrix::zeros(nu, nu),
            dx: DVector::zeros(ndx),
            // identities for good on a vector space (discretize then never rewrites them)
            jq: if s.is_vector_space() { DMatrix::identity(nv, nv) } else { DMatrix::zeros(nv, nv) },
            jv: if s.is_vector_space() { DMatrix::identity(nv, nv) } else { DMatrix::zeros(nv, nv) },
            tmp: DMatrix::zeros(nv, ndx.max(nu)),
            dense_jacobians: true,
        }
    }

    /// Next state and cost of a running step.
    pub fn calc(&self, d: &mut ActionData, x: &[f64], u: &[f64]) -> Result<()> {
        self.dam.calc(&mut d.dam, x, Some(u))?;
        self.step(d, x);
        Ok(())
    }

    /// [`Self::calc`] then [`Self::calc_diff`] at the same point (one dynamics pass, see
    /// [`DifferentialActionModel::calc_and_diff`]).
    pub fn calc_and_diff(&self, d: &mut ActionData, x: &[f64], u: &[f64]) -> Result<()> {
        self.dam.calc_and_diff(&mut d.dam, x, u)?;
        self.step(d, x);
        self.discretize_dispatch(d, x);
        Ok(())
    }

    /// The Euler step and the discrete cost from the continuous acceleration and cost.
    fn step(&self, d: &mut ActionData, x: &[f64]) {
        let s = &self.dam.state;
        let (nq, nv) = (s.nq, s.nv);
        let dt = self.dt;
        for k in 0..nv {
            let a = d.dam.xout[k];
            d.dx[k] = x[nq + k] * dt + a * dt * dt;
            d.dx[nv + k] = a * dt;
        }
        s.integrate(x, d.dx.as_slice(), d.xnext.as_mut_slice());
        d.cost = dt * d.dam.cost;
    }

    /// Cost of a terminal knot (no dynamics).
    pub fn calc_terminal(&self, d: &mut ActionData, x: &[f64]) -> Result<()> {
        self.dam.calc(&mut d.dam, x, None)?;
        d.dx.as_mut_slice().fill(0.0);
        d.xnext.copy_from_slice(x);
        d.cost = d.dam.cost;
        Ok(())
    }

    /// Derivatives of a running step (after [`Self::calc`] at the same point).
    pub fn calc_diff(&self, d: &mut ActionData, x: &[f64], u: &[f64]) -> Result<()> {
        self.dam.calc_diff(&mut d.dam, x, Some(u))?;
        self.discretize_dispatch(d, x);
        Ok(())
    }

    fn discretize_dispatch(&self, d: &mut ActionData, x: &[f64]) {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::linalg::has_fma() {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                unsafe { self.discretize_avx(d, x) };
                return;
            }
        }
        self.discretize(d, x);
    }

    /// [`Self::discretize`] compiled for AVX2 + FMA.
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn discretize_avx(&self, d: &mut ActionData, x: &[f64]) {
        self.discretize(d, x)
    }

    /// The discrete derivatives (the integrator blocks, `Fx`, `Fu` when the data ask for them,
    /// `L*`) from the continuous ones in `d.dam`.
    #[inline(always)]
    fn discretize(&self, d: &mut ActionData, x: &[f64]) {
        let s = &self.dam.state;
        let dt = self.dt;
        if !s.is_vector_space() {
            s.jintegrate_blocks(x, d.dx.as_slice(), &mut d.jq, &mut d.jv);
        }
        if d.dense_jacobians {
            self.form_dense_jacobians(d);
        }
        scaled_copy(dt, &d.dam.lx, &mut d.lx);
        scaled_copy(dt, &d.dam.lu, &mut d.lu);
        scaled_copy(dt, &d.dam.lxx, &mut d.lxx);
        scaled_copy(dt, &d.dam.lxu, &mut d.lxu);
        scaled_copy(dt, &d.dam.luu, &mut d.luu);
    }

    /// Forms the dense `d.fx`, `d.fu` from the continuous derivatives and the integrator
    /// blocks `d.jq`, `d.jv` of the last [`Self::calc_diff`] (which forms them itself unless the
    /// data were created for the structured backward pass, see `ActionData::dense_jacobians`).
    #[inline]
    pub fn form_dense_jacobians(&self, d: &mut ActionData) {
        let s = &self.dam.state;
        let nv = s.nv;
        let dt = self.dt;
        let ndx = 2 * nv;
        let nu = self.nu();
        // d(dx_q)/dx = dt^2 A + [0, dt I];  q' = q (+) dx_q  =>  top rows = Jq [I 0] + Jv d(dx_q)/dx.
        // Jq and Jv are block diagonal per joint (identity blocks for 1-DoF joints), so they are
        // applied block by block.
        let model = s.model();
        // Fx columns: [dt^2 a_x; dt a_x] in one pass (column-major, contiguous columns), then
        // the integrator's structure on top.
        {
            let (ax, fx) = (d.dam.fx.as_slice(), d.fx.as_mut_slice());
            for c in 0..ndx {
                let (src, dst) = (&ax[c * nv..(c + 1) * nv], &mut fx[c * ndx..(c + 1) * ndx]);
                let (top, bot) = dst.split_at_mut(nv);
                for ((t, b), a) in top.iter_mut().zip(bot.iter_mut()).zip(src) {
                    *t = dt * dt * a;
                    *b = dt * a;
                }
            }
        }
        for k in 0..nv {
            d.fx[(k, nv + k)] += dt;
            d.fx[(nv + k, nv + k)] += 1.0;
        }
        let mut top = d.fx.rows_mut(0, nv);
        apply_joint_blocks(model, &d.jv, &mut top, &mut d.tmp);
        for j in model.joints.iter().skip(1) {
            let (iv, n) = (j.idx_v, j.nv());
            for r in iv..iv + n {
                for c in iv..iv + n {
                    top[(r, c)] += d.jq[(r, c)];
                }
            }
        }
        if nu > 0 {
            {
                let (au, fu) = (d.dam.fu.as_slice(), d.fu.as_mut_slice());
                for c in 0..nu {
                    let (src, dst) = (&au[c * nv..(c + 1) * nv], &mut fu[c * ndx..(c + 1) * ndx]);
                    let (top, bot) = dst.split_at_mut(nv);
                    for ((t, b), a) in top.iter_mut().zip(bot.iter_mut()).zip(src) {
                        *t = dt * dt * a;
                        *b = dt * a;
                    }
                }
            }
            let mut fu_top = d.fu.rows_mut(0, nv);
            apply_joint_blocks(model, &d.jv, &mut fu_top, &mut d.tmp);
        }
    }

    /// Derivatives of a terminal knot.
    pub fn calc_diff_terminal(&self, d: &mut ActionData, x: &[f64]) -> Result<()> {
        self.dam.calc_diff(&mut d.dam, x, None)?;
        d.fx.as_mut_slice().fill(0.0);
        for k in 0..d.fx.nrows() {
            d.fx[(k, k)] = 1.0;
        }
        d.lx.copy_from(&d.dam.lx);
        d.lxx.copy_from(&d.dam.lxx);
        Ok(())
    }

    /// The quasi-static control at `x` (velocity taken as zero), as Crocoddyl's `quasiStatic`
    /// for multibody models: the first `nu` entries of the least-norm `(u, lambda)` with
    /// `S^T u + Jc^T lambda = g(q)`, i.e. `(pinv([S^T | Jc^T]) g(q)).head(nu)`. Without contacts
    /// this is the gravity torque of the actuated joints. `maxiter` and `tol` are accepted for
    /// Crocoddyl's signature and, as there, unused by the closed form.
    pub fn quasi_static(&self, d: &mut ActionData, x: &[f64], maxiter: usize, tol: f64) -> Result<DVector<f64>> {
        let _ = (maxiter, tol);
        let s = &self.dam.state;
        let model = s.model();
        let (nq, nv, nu) = (model.nq, model.nv, self.nu());
        crate::error::check_vec("x", x, nq + nv)?;
        if x.iter().any(|v| !v.is_finite()) {
            return Err(MpcError::InvalidArgument("x has non-finite entries".into()));
        }
        let mut xs = x.to_vec();
        xs[nq..].fill(0.0);
        // The contact Jacobian of the active set at q (the dynamics at zero control computes it).
        let nc = match self.dam.contacts() {
            Some(_) => {
                self.dam.calc(&mut d.dam, &xs, Some(&vec![0.0; nu]))?;
                d.dam.contacts.as_ref().map_or(0, |c| c.data.nc)
            }
            None => 0,
        };
        let g = memmo_dynamics::compute_generalized_gravity(model, &mut d.dam.pin, &xs[..nq])?.clone();
        let mut a = DMatrix::zeros(nv, nu + nc);
        let off = self.dam.actuation.offset();
        for k in 0..nu {
            a[(off + k, k)] = 1.0;
        }
        if let Some(c) = d.dam.contacts.as_ref() {
            a.view_mut((0, nu), (nv, nc)).copy_from(&c.data.jc.rows(0, nc).transpose());
        }
        let svd = a.svd(true, true);
        let smax = svd.singular_values.max();
        // Eigen's default pseudo-inverse threshold (as Crocoddyl's pseudoInverse)
        let eps = f64::EPSILON * (nv.max(nu + nc) as f64) * smax;
        let sol = svd.solve(&g, eps).map_err(|e| MpcError::Diverged(format!("quasi-static solve: {e}")))?;
        Ok(sol.rows(0, nu).into_owned())
    }
}

/// `dst = a src` for matrices of the same shape (one pass over the contiguous storage).
#[inline(always)]
fn scaled_copy<R: nalgebra::Dim, C: nalgebra::Dim>(a: f64, src: &nalgebra::OMatrix<f64, R, C>, dst: &mut nalgebra::OMatrix<f64, R, C>)
where
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<R, C>,
{
    for (d, x) in dst.as_mut_slice().iter_mut().zip(src.as_slice()) {
        *d = a * x;
    }
}

/// `m = J m` for a block-diagonal `J` (one block per joint): scalar rows for 1-DoF joints, a
/// small product for multi-DoF blocks. `tmp` is scratch with at least `m.ncols()` columns.
#[inline(always)]
fn apply_joint_blocks(model: &memmo_dynamics::Model, j: &DMatrix<f64>, m: &mut nalgebra::DMatrixViewMut<'_, f64>, tmp: &mut DMatrix<f64>) {
    let ncols = m.ncols();
    for jt in model.joints.iter().skip(1) {
        let (iv, n) = (jt.idx_v, jt.nv());
        if n == 1 {
            let s = j[(iv, iv)];
            if s != 1.0 {
                for c in 0..ncols {
                    m[(iv, c)] *= s;
                }
            }
        } else {
            // the free flyer's 6 x 6 block: one small product into scratch, then copied back
            let mut t = tmp.view_mut((0, 0), (n, ncols));
            crate::linalg::gemm(1.0, &j.view((iv, iv), (n, n)), false, &m.rows(iv, n), false, 0.0, &mut t);
            m.rows_mut(iv, n).copy_from(&t);
        }
    }
}
