//! Contact residuals: force/wrench, wrench cone (thesis (5.3)) and centre of pressure (5.5).
//! They read the contact forces and their derivatives computed by the contact dynamics.

use super::{Dependencies, Knot, Reference, ResidualData, ResidualModel};
use crate::error::{check_vec, MpcError, Result};
use memmo_dynamics::spatial::Mat3;
use memmo_dynamics::{ContactType, FrameIndex};
use nalgebra::{DMatrix, DVector};

/// Writes `r = A f` and its derivatives `A df/dx`, `A df/du` for the contact on `frame`; zero when
/// the contact is not active at this knot.
fn linear_in_force(frame: FrameIndex, a: &DMatrix<f64>, fref: Option<&[f64]>, d: &mut ResidualData, k: &Knot<'_>, diff: bool) {
    let Some(view) = k.contacts else {
        d.r.as_mut_slice().fill(0.0);
        d.rx.as_mut_slice().fill(0.0);
        d.ru.as_mut_slice().fill(0.0);
        return;
    };
    let Some((off, dim, _)) = view.find(frame) else {
        d.r.as_mut_slice().fill(0.0);
        if diff {
            d.rx.as_mut_slice().fill(0.0);
            d.ru.as_mut_slice().fill(0.0);
        }
        return;
    };
    let cd = &view.active.data;
    let nr = a.nrows();
    let cols = a.ncols().min(dim);
    if !diff {
        for i in 0..nr {
            let mut s = 0.0;
            for j in 0..cols {
                let f = cd.lambda[off + j] - fref.map_or(0.0, |r| r[j]);
                s += a[(i, j)] * f;
            }
            d.r[i] = s;
        }
        return;
    }
    let nv = k.model.nv;
    let o = view.actuation.offset();
    let nu = d.ru.ncols();
    // Rx = A [dlambda/dq, dlambda/dv] and Ru = A dlambda/dtau S^T on the contact's rows
    let a = a.columns(0, cols);
    crate::linalg::gemm(1.0, &a, false, &cd.dlambda_dq.view((off, 0), (cols, nv)), false, 0.0, &mut d.rx.columns_mut(0, nv));
    crate::linalg::gemm(1.0, &a, false, &cd.dlambda_dv.view((off, 0), (cols, nv)), false, 0.0, &mut d.rx.columns_mut(nv, nv));
    if nu > 0 {
        crate::linalg::gemm(1.0, &a, false, &cd.dlambda_dtau.view((off, o), (cols, nu)), false, 0.0, &mut d.ru);
    }
    let _ = nr;
}

/// `r = f - f_ref`, the wrench (6D) or force (3D) of a contact (Crocoddyl
/// `ResidualModelContactForce`).
#[derive(Debug)]
pub struct ResidualContactForce {
    frame: FrameIndex,
    dim: usize,
    fref: Reference,
    eye: DMatrix<f64>,
}

impl ResidualContactForce {
    /// For the contact on `frame` of dimension 6 or 3, towards `fref` (same dimension).
    pub fn new(frame: FrameIndex, kind: ContactType, fref: &[f64]) -> Result<Self> {
        let dim = kind.dim();
        check_vec("force reference", fref, dim)?;
        Ok(Self { frame, dim, fref: Reference::new(fref.to_vec()), eye: DMatrix::identity(dim, dim) })
    }
}

impl ResidualModel for ResidualContactForce {
    fn nr(&self) -> usize {
        self.dim
    }
    fn kind(&self) -> &'static str {
        "contact_force"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: true }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        self.fref.with(|f| linear_in_force(self.frame, &self.eye, Some(f), d, k, false));
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        linear_in_force(self.frame, &self.eye, None, d, k, true);
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.fref.set(reference, "force reference")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.fref.get())
    }
}

/// The linearised wrench cone of a rectangular foot (Crocoddyl `WrenchCone`): `nf + 13` rows
/// `A` and bounds `lb <= A lambda <= ub` (17 rows for `nf = 4`, thesis (5.3)).
#[derive(Clone, Debug, PartialEq)]
pub struct WrenchCone {
    /// Cone matrix (nf + 13) x 6.
    pub a: DMatrix<f64>,
    /// Lower bounds.
    pub lb: DVector<f64>,
    /// Upper bounds.
    pub ub: DVector<f64>,
}

impl WrenchCone {
    /// Cone of friction `mu` for a sole of size `box = [length, width]`, surface rotation `r`,
    /// `nf` facets (even), inner approximation, normal force in `[min_nforce, max_nforce]`.
    pub fn new(r: &Mat3, mu: f64, box_: [f64; 2], nf: usize, inner: bool, min_nforce: f64, max_nforce: f64) -> Result<Self> {
        if nf == 0 || !nf.is_multiple_of(2) {
            return Err(MpcError::InvalidArgument(format!("the number of facets must be even and positive, got {nf}")));
        }
        if !(mu > 0.0 && box_[0] > 0.0 && box_[1] > 0.0 && min_nforce >= 0.0 && max_nforce >= min_nforce) {
            return Err(MpcError::InvalidArgument("wrench cone: mu and the box must be positive, 0 <= min_nforce <= max_nforce".into()));
        }
        let rows = nf + 13;
        let mut a = DMatrix::zeros(rows, 6);
        let mut lb = DVector::from_element(rows, f64::NEG_INFINITY);
        let mut ub = DVector::zeros(rows);
        let theta = 2.0 * std::f64::consts::PI / nf as f64;
        let mu_eff = if inner { mu * (theta * 0.5).cos() } else { mu };
        let rt = r.transpose();
        let set3 = |a: &mut DMatrix<f64>, row: usize, col0: usize, v: nalgebra::Vector3<f64>| {
            let w = rt.transpose() * v; // v^T R^T as a column
            for j in 0..3 {
                a[(row, col0 + j)] = w[j];
            }
        };
        let mu_nsurf = nalgebra::Vector3::new(0.0, 0.0, -mu_eff);
        let mut row = 0;
        for i in 0..nf / 2 {
            let ti = theta * i as f64;
            let tsurf = nalgebra::Vector3::new(ti.cos(), ti.sin(), 0.0);
            set3(&mut a, row, 0, mu_nsurf + tsurf);
            row += 1;
            set3(&mut a, row, 0, mu_nsurf - tsurf);
            row += 1;
        }
        set3(&mut a, nf, 0, nalgebra::Vector3::z());
        lb[nf] = min_nforce;
        ub[nf] = max_nforce;
        let l = box_[0] * 0.5;
        let w = box_[1] * 0.5;
        let e = |i: usize| {
            let mut v = nalgebra::Vector3::zeros();
            v[i] = 1.0;
            v
        };
        set3(&mut a, nf + 1, 0, e(2) * (-w));
        set3(&mut a, nf + 1, 3, e(0));
        set3(&mut a, nf + 2, 0, e(2) * (-w));
        set3(&mut a, nf + 2, 3, -e(0));
        set3(&mut a, nf + 3, 0, e(2) * (-l));
        set3(&mut a, nf + 3, 3, e(1));
        set3(&mut a, nf + 4, 0, e(2) * (-l));
        set3(&mut a, nf + 4, 3, -e(1));
        let mu_lw = -mu_eff * (l + w);
        let lin = [
            nalgebra::Vector3::new(w, l, mu_lw),
            nalgebra::Vector3::new(w, -l, mu_lw),
            nalgebra::Vector3::new(-w, l, mu_lw),
            nalgebra::Vector3::new(-w, -l, mu_lw),
        ];
        let ang = [
            nalgebra::Vector3::new(-mu_eff, -mu_eff, -1.0),
            nalgebra::Vector3::new(-mu_eff, mu_eff, -1.0),
            nalgebra::Vector3::new(mu_eff, -mu_eff, -1.0),
            nalgebra::Vector3::new(mu_eff, mu_eff, -1.0),
        ];
        for k in 0..4 {
            set3(&mut a, nf + 5 + k, 0, lin[k]);
            set3(&mut a, nf + 5 + k, 3, ang[k]);
            set3(&mut a, nf + 9 + k, 0, lin[k]);
            set3(&mut a, nf + 9 + k, 3, -ang[k]);
        }
        Ok(Self { a, lb, ub })
    }
}

/// `r = A lambda` with the wrench cone matrix (Crocoddyl `ResidualModelContactWrenchCone`); use
/// with a quadratic barrier on `[lb, ub]`, or `A (lambda - lambda*)` tracking when built with a
/// reference (thesis walking cost).
#[derive(Debug)]
pub struct ResidualContactWrenchCone {
    frame: FrameIndex,
    a: DMatrix<f64>,
    fref: Option<Reference>,
}

impl ResidualContactWrenchCone {
    /// `A lambda` for the 6D contact on `frame`.
    pub fn new(frame: FrameIndex, cone: &WrenchCone) -> Self {
        Self { frame, a: cone.a.clone(), fref: None }
    }
    /// `A (lambda - lambda_ref)` for the 6D contact on `frame`.
    pub fn tracking(frame: FrameIndex, cone: &WrenchCone, fref: [f64; 6]) -> Result<Self> {
        check_vec("wrench reference", &fref, 6)?;
        Ok(Self { frame, a: cone.a.clone(), fref: Some(Reference::new(fref.to_vec())) })
    }
}

impl ResidualModel for ResidualContactWrenchCone {
    fn nr(&self) -> usize {
        self.a.nrows()
    }
    fn kind(&self) -> &'static str {
        "contact_wrench_cone"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: true }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        match &self.fref {
            Some(f) => f.with(|f| linear_in_force(self.frame, &self.a, Some(f), d, k, false)),
            None => linear_in_force(self.frame, &self.a, None, d, k, false),
        }
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        linear_in_force(self.frame, &self.a, None, d, k, true);
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        match &self.fref {
            Some(f) => f.set(reference, "wrench reference"),
            None => Err(MpcError::InvalidArgument("this wrench-cone residual has no reference".into())),
        }
    }
    fn reference(&self) -> Option<Vec<f64>> {
        self.fref.as_ref().map(|f| f.get())
    }
}

/// The centre-of-pressure support (Crocoddyl `CoPSupport`): `A lambda <= 0` keeps the local CoP
/// of a 6D contact inside the sole box (thesis (5.5)).
pub fn cop_support(r: &Mat3, box_: [f64; 2]) -> Result<(DMatrix<f64>, DVector<f64>, DVector<f64>)> {
    if !(box_[0] > 0.0 && box_[1] > 0.0) {
        return Err(MpcError::InvalidArgument("the CoP box must be positive".into()));
    }
    let l = box_[0] / 2.0;
    let w = box_[1] / 2.0;
    let mut a = DMatrix::zeros(4, 6);
    let c = |i: usize| r.column(i).into_owned();
    let rows: [(nalgebra::Vector3<f64>, nalgebra::Vector3<f64>); 4] = [(-w * c(2), c(0)), (-w * c(2), -c(0)), (-l * c(2), c(1)), (-l * c(2), -c(1))];
    for (i, (lin, ang)) in rows.iter().enumerate() {
        for j in 0..3 {
            a[(i, j)] = lin[j];
            a[(i, 3 + j)] = ang[j];
        }
    }
    Ok((a, DVector::from_element(4, f64::NEG_INFINITY), DVector::zeros(4)))
}

/// `r = A_cop lambda` (Crocoddyl `ResidualModelContactCoPPosition`); use with a quadratic barrier
/// on `(-inf, 0]`.
#[derive(Debug)]
pub struct ResidualContactCoP {
    frame: FrameIndex,
    a: DMatrix<f64>,
}

impl ResidualContactCoP {
    /// For the 6D contact on `frame` with a sole of size `box_ = [length, width]`.
    pub fn new(frame: FrameIndex, r: &Mat3, box_: [f64; 2]) -> Result<Self> {
        Ok(Self { frame, a: cop_support(r, box_)?.0 })
    }
}

impl ResidualModel for ResidualContactCoP {
    fn nr(&self) -> usize {
        4
    }
    fn kind(&self) -> &'static str {
        "contact_cop"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: true }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        linear_in_force(self.frame, &self.a, None, d, k, false);
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        linear_in_force(self.frame, &self.a, None, d, k, true);
    }
}
