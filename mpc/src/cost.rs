//! Costs: `weight * activation(residual)` terms, named, in a sum whose terms can be switched on
//! and off (and re-weighted) at run time through a shared model.

use crate::activation::{Activation, ActivationData};
use crate::error::{MpcError, Result};
use crate::residual::{Dependencies, Knot, Requirements, ResidualData, ResidualModel};
use memmo_dynamics::Model;
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// A residual with an activation (Crocoddyl `CostModelResidual`).
#[derive(Debug, Clone)]
pub struct CostModelResidual {
    /// The residual.
    pub residual: Arc<dyn ResidualModel>,
    /// The activation.
    pub activation: Activation,
}

impl CostModelResidual {
    /// A cost; the activation must fit the residual dimension.
    pub fn new(residual: Arc<dyn ResidualModel>, activation: Activation) -> Result<Self> {
        activation.check(residual.nr())?;
        Ok(Self { residual, activation })
    }
    /// With the quadratic activation.
    pub fn quad(residual: Arc<dyn ResidualModel>) -> Self {
        Self { residual, activation: Activation::Quad }
    }
}

/// One named term of a cost sum.
#[derive(Debug)]
pub struct CostItem {
    /// Name.
    pub name: String,
    /// The cost.
    pub cost: CostModelResidual,
    weight: AtomicU64,
    active: AtomicBool,
}

impl CostItem {
    /// Current weight.
    pub fn weight(&self) -> f64 {
        f64::from_bits(self.weight.load(Ordering::Relaxed))
    }
    /// Whether the term is active.
    pub fn active(&self) -> bool {
        self.active.load(Ordering::Relaxed)
    }
}

/// A sum of named weighted costs (Crocoddyl `CostModelSum`).
#[derive(Debug, Default)]
pub struct CostModelSum {
    items: Vec<CostItem>,
}

/// Per-term buffers of a cost sum.
#[derive(Clone, Debug)]
pub struct CostTermData {
    /// Residual data.
    pub residual: ResidualData,
    /// Activation data.
    pub activation: ActivationData,
    /// Unweighted cost value.
    pub value: f64,
    /// `diag(Arr) Rx` (the Gauss-Newton products of the derivatives).
    pub arr_rx: DMatrix<f64>,
    /// `diag(Arr) Ru`.
    pub arr_ru: DMatrix<f64>,
}

/// Buffers of a cost sum.
#[derive(Clone, Debug)]
pub struct CostSumData {
    /// One entry per term (same order as the model).
    pub terms: Vec<CostTermData>,
}

impl CostModelSum {
    /// An empty sum.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a term.
    pub fn add_cost(&mut self, name: &str, cost: CostModelResidual, weight: f64) -> Result<()> {
        if self.items.iter().any(|c| c.name == name) {
            return Err(MpcError::InvalidArgument(format!("cost '{name}' already exists")));
        }
        if !weight.is_finite() {
            return Err(MpcError::NonFinite { what: format!("weight of cost '{name}'"), index: 0 });
        }
        self.items.push(CostItem { name: name.into(), cost, weight: AtomicU64::new(weight.to_bits()), active: AtomicBool::new(true) });
        Ok(())
    }

    /// Switches a term on or off.
    pub fn change_cost_status(&self, name: &str, active: bool) -> Result<()> {
        self.item(name)?.active.store(active, Ordering::Relaxed);
        Ok(())
    }

    /// Changes a term's weight.
    pub fn set_weight(&self, name: &str, weight: f64) -> Result<()> {
        if !weight.is_finite() {
            return Err(MpcError::NonFinite { what: format!("weight of cost '{name}'"), index: 0 });
        }
        self.item(name)?.weight.store(weight.to_bits(), Ordering::Relaxed);
        Ok(())
    }

    /// The named term.
    pub fn item(&self, name: &str) -> Result<&CostItem> {
        self.items.iter().find(|c| c.name == name).ok_or_else(|| MpcError::UnknownName { kind: "cost", name: name.into() })
    }

    /// True when every active term has a non-negative weight and activation, so the sum is
    /// never negative (what lets a line search stop a rollout early).
    pub fn is_nonnegative(&self) -> bool {
        self.items.iter().all(|c| !c.active.load(Ordering::Relaxed) || (c.weight() >= 0.0 && c.cost.activation.is_nonnegative()))
    }

    /// All terms.
    pub fn items(&self) -> &[CostItem] {
        &self.items
    }

    /// Union of the terms' requirements.
    pub fn requirements(&self) -> Requirements {
        self.items.iter().fold(Requirements::default(), |r, c| r.union(c.cost.residual.requirements()))
    }

    /// Buffers for this sum.
    pub fn create_data(&self, model: &Model, nu: usize) -> CostSumData {
        CostSumData {
            terms: self
                .items
                .iter()
                .map(|c| {
                    let residual = c.cost.residual.create_data(model, nu);
                    let (arr_rx, arr_ru) = (DMatrix::zeros(residual.rx.nrows(), residual.rx.ncols()), DMatrix::zeros(residual.ru.nrows(), residual.ru.ncols()));
                    CostTermData { residual, activation: ActivationData::new(c.cost.residual.nr()), value: 0.0, arr_rx, arr_ru }
                })
                .collect(),
        }
    }

    /// Total cost at a knot.
    pub fn calc(&self, d: &mut CostSumData, k: &Knot<'_>) -> f64 {
        let mut total = 0.0;
        for (item, td) in self.items.iter().zip(d.terms.iter_mut()) {
            if !item.active() {
                td.value = 0.0;
                continue;
            }
            item.cost.residual.calc(&mut td.residual, k);
            item.cost.activation.calc(&mut td.activation, &td.residual.r);
            td.value = td.activation.a_value;
            total += item.weight() * td.value;
        }
        total
    }

    /// Gradient and Gauss-Newton Hessian of the total cost, written into the given buffers
    /// (zeroed first). `lu`, `lxu`, `luu` are ignored at the terminal knot (nu = 0 buffers).
    #[allow(clippy::too_many_arguments)]
    pub fn calc_diff(
        &self,
        d: &mut CostSumData,
        k: &Knot<'_>,
        lx: &mut DVector<f64>,
        lu: &mut DVector<f64>,
        lxx: &mut DMatrix<f64>,
        lxu: &mut DMatrix<f64>,
        luu: &mut DMatrix<f64>,
    ) {
        // slice fills (memset): nalgebra's generic `fill` walks element by element
        lx.as_mut_slice().fill(0.0);
        lu.as_mut_slice().fill(0.0);
        lxx.as_mut_slice().fill(0.0);
        lxu.as_mut_slice().fill(0.0);
        luu.as_mut_slice().fill(0.0);
        let nv = k.model.nv;
        for (item, td) in self.items.iter().zip(d.terms.iter_mut()) {
            if !item.active() {
                continue;
            }
            let w = item.weight();
            if w == 0.0 {
                continue;
            }
            let res = &item.cost.residual;
            res.calc_diff(&mut td.residual, k);
            item.cost.activation.calc_diff(&mut td.activation, &td.residual.r);
            // An inactive barrier (the usual case of limits, wrench cones, CoP, collision
            // away from the obstacle) has zero gradient and Hessian: nothing to add.
            if td.activation.ar.as_slice().iter().all(|x| *x == 0.0) && td.activation.arr.as_slice().iter().all(|x| *x == 0.0) {
                continue;
            }
            let dep = res.dependencies();
            if res.kind() == "state" {
                accumulate_state(k.model, w, &td.residual, &td.activation, lx, lxx);
                continue;
            }
            accumulate(dep, nv, w, td, k.terminal, res.kind(), lx, lu, lxx, lxu, luu);
        }
    }
}

/// State residual: `Rx = blockdiag(dDifference/dq1 per joint, I)`, so `Rx^T diag(Arr) Rx` is
/// block diagonal (scalars but for free-flyer blocks) and costs O(ndx) instead of O(ndx^3).
fn accumulate_state(model: &memmo_dynamics::Model, w: f64, rd: &ResidualData, ad: &ActivationData, lx: &mut DVector<f64>, lxx: &mut DMatrix<f64>) {
    let nv = model.nv;
    for j in model.joints.iter().skip(1) {
        let (iv, n) = (j.idx_v, j.nv());
        if n == 1 {
            let b = rd.rx[(iv, iv)];
            lx[iv] += w * b * ad.ar[iv];
            lxx[(iv, iv)] += w * b * b * ad.arr[iv];
        } else {
            for c in iv..iv + n {
                let mut g = 0.0;
                for r in iv..iv + n {
                    g += rd.rx[(r, c)] * ad.ar[r];
                }
                lx[c] += w * g;
                for c2 in iv..iv + n {
                    let mut h = 0.0;
                    for r in iv..iv + n {
                        h += rd.rx[(r, c)] * ad.arr[r] * rd.rx[(r, c2)];
                    }
                    lxx[(c, c2)] += w * h;
                }
            }
        }
    }
    for k in nv..2 * nv {
        lx[k] += w * ad.ar[k];
        lxx[(k, k)] += w * ad.arr[k];
    }
}

/// `dst[:, c0..c0 + nc] = diag(s) src[:, c0..c0 + nc]` (column-major, contiguous columns).
fn scale_rows(s: &DVector<f64>, src: &DMatrix<f64>, dst: &mut DMatrix<f64>, c0: usize, nc: usize) {
    let nr = s.len();
    let (a, b) = (src.as_slice(), dst.as_mut_slice());
    for c in c0..c0 + nc {
        for ((d, x), w) in b[c * nr..(c + 1) * nr].iter_mut().zip(&a[c * nr..(c + 1) * nr]).zip(s.iter()) {
            *d = w * x;
        }
    }
}

/// Adds `w` times the cost derivatives of one term, skipping the zero blocks of its Jacobians.
#[allow(clippy::too_many_arguments)]
fn accumulate(
    dep: Dependencies,
    nv: usize,
    w: f64,
    td: &mut CostTermData,
    terminal: bool,
    kind: &str,
    lx: &mut DVector<f64>,
    lu: &mut DVector<f64>,
    lxx: &mut DMatrix<f64>,
    lxu: &mut DMatrix<f64>,
    luu: &mut DMatrix<f64>,
) {
    let CostTermData { residual: rd, activation: ad, arr_rx: arr_rx_buf, arr_ru, .. } = td;
    let nr = rd.r.len();
    let with_u = dep.u && !terminal && !lu.is_empty();
    // Control residual: Ru = I.
    if kind == "control" {
        if with_u {
            for i in 0..nr {
                lu[i] += w * ad.ar[i];
                luu[(i, i)] += w * ad.arr[i];
            }
        }
        return;
    }
    // Gravity-compensation residual: Ru = S^T, a selection of the actuated rows (offset o =
    // nv - nu), so its products are copies.
    if kind == "control_gravity" {
        let nu = rd.ru.ncols();
        let o = nr - nu;
        if with_u {
            for j in 0..nu {
                lu[j] += w * ad.ar[o + j];
                luu[(j, j)] += w * ad.arr[o + j];
                let wa = w * ad.arr[o + j];
                for c in 0..nv {
                    lxu[(c, j)] += wa * rd.rx[(o + j, c)];
                }
            }
        }
        scale_rows(&ad.arr, &rd.rx, arr_rx_buf, 0, nv);
        let rx = rd.rx.columns(0, nv);
        lx.rows_mut(0, nv).gemv_tr(w, &rx, &ad.ar, 1.0);
        crate::linalg::gemm(w, &rx, true, &arr_rx_buf.columns(0, nv), false, 1.0, &mut lxx.view_mut((0, 0), (nv, nv)));
        return;
    }
    if with_u {
        scale_rows(&ad.arr, &rd.ru, arr_ru, 0, rd.ru.ncols());
        lu.gemv_tr(w, &rd.ru, &ad.ar, 1.0);
        crate::linalg::gemm(w, &rd.ru, true, &*arr_ru, false, 1.0, luu);
    }
    let (c0, nc) = match (dep.q, dep.v) {
        (true, true) => (0, 2 * nv),
        (true, false) => (0, nv),
        (false, true) => (nv, nv),
        (false, false) => return,
    };
    scale_rows(&ad.arr, &rd.rx, arr_rx_buf, c0, nc);
    let rx = rd.rx.columns(c0, nc);
    let arr_rx = arr_rx_buf.columns(c0, nc);
    lx.rows_mut(c0, nc).gemv_tr(w, &rx, &ad.ar, 1.0);
    crate::linalg::gemm(w, &rx, true, &arr_rx, false, 1.0, &mut lxx.view_mut((c0, c0), (nc, nc)));
    if with_u {
        crate::linalg::gemm(w, &rx, true, &*arr_ru, false, 1.0, &mut lxu.rows_mut(c0, nc));
    }
}
