//! State, control, gravity-compensation and centre-of-mass residuals.

use super::{Dependencies, Knot, Reference, Requirements, ResidualData, ResidualModel};
use crate::error::{check_vec, Result};
use crate::state::StateMultibody;
use memmo_dynamics::data::Data;
use memmo_dynamics::Model;

/// `r = x (-) x_ref` (Crocoddyl `ResidualModelState`).
#[derive(Debug)]
pub struct ResidualState {
    state: StateMultibody,
    xref: Reference,
}

impl ResidualState {
    /// A state residual around `xref` (length nx).
    pub fn new(state: &StateMultibody, xref: &[f64]) -> Result<Self> {
        check_vec("xref", xref, state.nx)?;
        Ok(Self { state: state.clone(), xref: Reference::new(xref.to_vec()) })
    }
}

impl ResidualModel for ResidualState {
    fn nr(&self) -> usize {
        self.state.ndx
    }
    fn kind(&self) -> &'static str {
        "state"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: false }
    }
    fn create_data(&self, model: &Model, nu: usize) -> ResidualData {
        ResidualData::new(self.nr(), model.nv, nu)
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        self.xref.with(|xr| self.state.diff(xr, k.x, d.r.as_mut_slice()));
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        // Rx is block diagonal with a fixed pattern: only the blocks are rewritten.
        let rx = &mut d.rx;
        self.xref.with(|xr| self.state.jdiff_second_blocks(xr, k.x, rx));
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.xref.set(reference, "xref")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.xref.get())
    }
}

/// `r = u - u_ref` (Crocoddyl `ResidualModelControl`).
#[derive(Debug)]
pub struct ResidualControl {
    uref: Reference,
}

impl ResidualControl {
    /// A control residual around `uref` (length nu).
    pub fn new(uref: &[f64]) -> Result<Self> {
        check_vec("uref", uref, uref.len())?;
        Ok(Self { uref: Reference::new(uref.to_vec()) })
    }
}

impl ResidualModel for ResidualControl {
    fn nr(&self) -> usize {
        self.uref.with(|u| u.len())
    }
    fn kind(&self) -> &'static str {
        "control"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: false, v: false, u: true }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        self.uref.with(|ur| {
            for (i, r) in ur.iter().enumerate() {
                d.r[i] = k.u[i] - r;
            }
        });
    }
    fn calc_diff(&self, d: &mut ResidualData, _k: &Knot<'_>) {
        d.ru.as_mut_slice().fill(0.0);
        for i in 0..d.ru.nrows().min(d.ru.ncols()) {
            d.ru[(i, i)] = 1.0;
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.uref.set(reference, "uref")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.uref.get())
    }
}

/// `r = S^T u - g(q)`, the torque minus gravity compensation (Crocoddyl
/// `ResidualModelControlGrav`; dimension nv).
#[derive(Debug)]
pub struct ResidualControlGrav {
    nv: usize,
}

impl ResidualControlGrav {
    /// For a model with `nv` velocities.
    pub fn new(nv: usize) -> Self {
        Self { nv }
    }
}

impl ResidualModel for ResidualControlGrav {
    fn nr(&self) -> usize {
        self.nv
    }
    fn kind(&self) -> &'static str {
        "control_gravity"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: true }
    }
    fn requirements(&self) -> Requirements {
        Requirements { gravity: true, ..Default::default() }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        if let Some(g) = k.gravity {
            for i in 0..self.nv {
                d.r[i] = k.tau[i] - g.g[i];
            }
        }
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let nv = self.nv;
        if let Some(g) = k.gravity {
            for c in 0..nv {
                for r in 0..nv {
                    d.rx[(r, c)] = -g.dg_dq[(r, c)];
                }
            }
        }
        d.ru.as_mut_slice().fill(0.0);
        let o = k.actuation.offset();
        for j in 0..d.ru.ncols() {
            d.ru[(o + j, j)] = 1.0;
        }
    }
}

/// Centre of mass of the whole model, from the placements in `data.o_mi` (writes
/// `data.com[0]`, `data.mass[0]`).
pub fn com_from_placements(model: &Model, data: &mut Data) -> memmo_dynamics::spatial::Vec3 {
    let mut c = memmo_dynamics::spatial::Vec3::zeros();
    let mut m = 0.0;
    for i in 1..model.njoints() {
        let y = &model.inertias[i];
        c += data.o_mi[i].act_point(&y.lever) * y.mass;
        m += y.mass;
    }
    if m > 0.0 {
        c /= m;
    }
    data.com[0] = c;
    data.mass[0] = m;
    c
}

/// CoM Jacobian (3 x nv) from `data.o_mi` and the world joint Jacobians `data.j`, into
/// `data.jcom` (`data.com` and `data.mass` serve as subtree accumulators; `data.com[0]` ends as
/// the CoM).
pub fn jcom_from_jacobians(model: &Model, data: &mut Data) {
    use memmo_dynamics::spatial::Vec3;
    let n = model.njoints();
    for i in 0..n {
        data.com[i] = Vec3::zeros();
        data.mass[i] = 0.0;
    }
    for i in (1..n).rev() {
        let y = &model.inertias[i];
        let mci = data.com[i] + data.o_mi[i].act_point(&y.lever) * y.mass;
        let mi = data.mass[i] + y.mass;
        let j = &model.joints[i];
        for kcol in j.idx_v..j.idx_v + j.nv() {
            let s = &data.j.as_slice()[6 * kcol..6 * kcol + 6];
            let lin = Vec3::new(s[0], s[1], s[2]);
            let ang = Vec3::new(s[3], s[4], s[5]);
            let col = lin * mi + ang.cross(&mci);
            for r in 0..3 {
                data.jcom[(r, kcol)] = col[r];
            }
        }
        let p = model.parents[i];
        data.com[p] += mci;
        data.mass[p] += mi;
        data.com[i] = mci;
        data.mass[i] = mi;
    }
    if data.mass[0] > 0.0 {
        let m0 = data.mass[0];
        data.jcom /= m0;
        data.com[0] /= m0;
    }
}

/// `r = c(q) - c_ref` (Crocoddyl `ResidualModelCoMPosition`).
#[derive(Debug)]
pub struct ResidualCoMPosition {
    cref: Reference,
}

impl ResidualCoMPosition {
    /// Around `cref`.
    pub fn new(cref: [f64; 3]) -> Result<Self> {
        check_vec("cref", &cref, 3)?;
        Ok(Self { cref: Reference::new(cref.to_vec()) })
    }
}

impl ResidualModel for ResidualCoMPosition {
    fn nr(&self) -> usize {
        3
    }
    fn kind(&self) -> &'static str {
        "com_position"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: false, u: false }
    }
    fn requirements(&self) -> Requirements {
        Requirements { com: true, ..Default::default() }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let c = k.pin.com[0];
        self.cref.with(|r| {
            for i in 0..3 {
                d.r[i] = c[i] - r[i];
            }
        });
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let nv = k.model.nv;
        for c in 0..nv {
            for r in 0..3 {
                d.rx[(r, c)] = k.pin.jcom[(r, c)];
            }
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.cref.set(reference, "cref")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.cref.get())
    }
}

/// `r = dc/dt(q, v) - v_ref`, the CoM velocity (thesis Sec. 6.2.1).
#[derive(Debug)]
pub struct ResidualCoMVelocity {
    vref: Reference,
}

impl ResidualCoMVelocity {
    /// Around `vref`.
    pub fn new(vref: [f64; 3]) -> Result<Self> {
        check_vec("vref", &vref, 3)?;
        Ok(Self { vref: Reference::new(vref.to_vec()) })
    }
}

fn vcom(model: &Model, pin: &Data) -> memmo_dynamics::spatial::Vec3 {
    let mut s = memmo_dynamics::spatial::Vec3::zeros();
    let mut m = 0.0;
    for i in 1..model.njoints() {
        let y = &model.inertias[i];
        let v = &pin.v[i];
        s += pin.o_mi[i].rotation * (v.linear + v.angular.cross(&y.lever)) * y.mass;
        m += y.mass;
    }
    if m > 0.0 {
        s / m
    } else {
        s
    }
}

impl ResidualModel for ResidualCoMVelocity {
    fn nr(&self) -> usize {
        3
    }
    fn kind(&self) -> &'static str {
        "com_velocity"
    }
    fn dependencies(&self) -> Dependencies {
        Dependencies { q: true, v: true, u: false }
    }
    fn requirements(&self) -> Requirements {
        Requirements { com: true, vcom: true, gravity: false }
    }
    fn calc(&self, d: &mut ResidualData, k: &Knot<'_>) {
        let vc = vcom(k.model, k.pin);
        self.vref.with(|r| {
            for i in 0..3 {
                d.r[i] = vc[i] - r[i];
            }
        });
    }
    fn calc_diff(&self, d: &mut ResidualData, k: &Knot<'_>) {
        // d/dq of sum_i m_i (v_i + w_i x p_i) with world quantities: for a body i supported by
        // dof c, d(ov_i)/dq_c = (ov_parent(c) - ov_i) x J_c and dp_i/dq_c = J_c at p_i.
        use memmo_dynamics::spatial::{Motion, Vec3};
        let model = k.model;
        let pin = k.pin;
        let nv = model.nv;
        d.rx.as_mut_slice().fill(0.0);
        let mut mtot = 0.0;
        for i in 1..model.njoints() {
            let y = &model.inertias[i];
            if y.mass == 0.0 {
                continue;
            }
            mtot += y.mass;
            let p = pin.o_mi[i].act_point(&y.lever);
            let ov = pin.ov[i];
            let mut col = Some(model.joints[i].idx_v + model.joints[i].nv() - 1);
            while let Some(c) = col {
                let jc = Motion::from_slice(&pin.j.as_slice()[6 * c..6 * c + 6]);
                let jnt = model.joint_of_dof[c];
                let ovp = if model.parents[jnt] > 0 { pin.ov[model.parents[jnt]] } else { Motion::zero() };
                let dv = (ovp - ov).cross(&jc);
                let dp: Vec3 = jc.linear + jc.angular.cross(&p);
                let dvp = dv.linear + dv.angular.cross(&p) + ov.angular.cross(&dp);
                for r in 0..3 {
                    d.rx[(r, c)] += y.mass * dvp[r];
                }
                col = model.parents_from_row[c];
            }
        }
        if mtot > 0.0 {
            for c in 0..nv {
                for r in 0..3 {
                    d.rx[(r, c)] /= mtot;
                    d.rx[(r, nv + c)] = pin.jcom[(r, c)];
                }
            }
        }
    }
    fn set_reference(&self, reference: &[f64]) -> Result<()> {
        self.vref.set(reference, "vref")
    }
    fn reference(&self) -> Option<Vec<f64>> {
        Some(self.vref.get())
    }
}
