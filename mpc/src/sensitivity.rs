//! Sensitivities of the optimal first control (thesis Sec. 4.2): the Riccati gain
//! `K_0 = du_0/dx_0` and the target sensitivity `K_r = du_0/dr*` of a frame-translation cost by
//! the modified backward pass (4.18)-(4.19).

use crate::error::{MpcError, Result};
use crate::fddp::SolverFDDP;
use crate::linalg::llt_solve_columns;
use nalgebra::DMatrix;

/// `L_xr` of a knot for the named frame-translation cost: `-w s J^T H` (ndx x 3), with `s` the
/// integrator's cost scaling (dt for running knots, 1 at the terminal knot); `None` when the
/// knot has no such active cost.
fn lxr(costs: &crate::cost::CostModelSum, data: &crate::cost::CostSumData, name: &str, scale: f64, ndx: usize) -> Result<Option<DMatrix<f64>>> {
    let Some(idx) = costs.items().iter().position(|c| c.name == name) else { return Ok(None) };
    let item = &costs.items()[idx];
    if !item.active() {
        return Ok(None);
    }
    if item.cost.residual.translation_target().is_none() {
        return Err(MpcError::InvalidArgument(format!("cost '{name}' is not a frame-translation cost")));
    }
    let td = &data.terms[idx];
    let h = item.cost.activation.hessian(&td.activation, &td.residual.r);
    let j = td.residual.rx.columns(0, ndx);
    let mut out = DMatrix::zeros(ndx, 3);
    crate::linalg::gemm(-item.weight() * scale, &j, true, &h, false, 0.0, &mut out);
    Ok(Some(out))
}

impl SolverFDDP {
    /// Target sensitivity `K_r = du_0 / dr*` (nu_0 x 3) of the frame-translation cost `name`,
    /// evaluated at the current iterate: derivatives and the Riccati backward pass are
    /// recomputed there first, then the modified backward pass runs.
    pub fn target_sensitivity(&mut self, name: &str) -> Result<DMatrix<f64>> {
        // Fresh derivatives and gains at the current iterate.
        let it = self.iter;
        self.iter = 0;
        let r = self.compute_direction(true);
        self.iter = it;
        r?;
        self.sensitivity_pass(name)
    }

    /// The modified backward pass (4.18)-(4.19) on the problem's current derivatives and the
    /// solver's current backward pass (both must be at the same iterate). In an MPC cycle of one
    /// iteration (see [`SolverFDDP::sensitivity`]) that is the warm start, so the result is the
    /// derivative of the cycle's new first control with respect to the target, with `L_xx`'s
    /// own dependence on `r*` neglected as in the thesis.
    pub(crate) fn sensitivity_pass(&mut self, name: &str) -> Result<DMatrix<f64>> {
        // the modified backward pass needs the dense Fx, Fu, which calcDiff skips for the
        // structured Riccati step
        let problem = &mut self.problem;
        for (m, d) in problem.running.iter().zip(problem.running_datas.iter_mut()) {
            if !d.dense_jacobians {
                m.form_dense_jacobians(d);
            }
        }
        let t = self.horizon();
        let ndx = self.problem.ndx();
        let td = &self.problem.terminal_data;
        let term = self.problem.terminal_model();
        let mut vr = lxr(&term.dam.costs, &td.dam.costs, name, 1.0, ndx)?.unwrap_or_else(|| DMatrix::zeros(ndx, 3));
        let mut found = vr.iter().any(|x| *x != 0.0);
        let mut kr0 = DMatrix::zeros(0, 3);
        for k in (0..t).rev() {
            let m = &self.problem.running_models()[k];
            let d = &self.problem.running_datas[k];
            let nu = m.nu();
            let mut qxr = lxr(&m.dam.costs, &d.dam.costs, name, m.dt, ndx)?
                .inspect(|_l| {
                    found = true;
                })
                .unwrap_or_else(|| DMatrix::zeros(ndx, 3));
            crate::linalg::gemm(1.0, &d.fx, true, &vr, false, 1.0, &mut qxr);
            let mut kr = DMatrix::zeros(nu, 3);
            if nu > 0 {
                crate::linalg::gemm(-1.0, &d.fu, true, &vr, false, 0.0, &mut kr);
                llt_solve_columns(&self.quu_llt[k], &mut kr);
                qxr.gemm(1.0, &self.qxu[k], &kr, 1.0);
            }
            vr = qxr;
            if k == 0 {
                kr0 = kr;
            }
        }
        if !found {
            // a cost switched off at every knot leaves u_0 independent of its target
            let present = self
                .problem
                .running_models()
                .iter()
                .chain(std::iter::once(self.problem.terminal_model()))
                .any(|m| m.dam.costs.items().iter().any(|c| c.name == name));
            if !present {
                return Err(MpcError::UnknownName { kind: "frame-translation cost", name: name.into() });
            }
            return Ok(DMatrix::zeros(self.problem.running_models().first().map_or(0, |m| m.nu()), 3));
        }
        Ok(kr0)
    }
}
