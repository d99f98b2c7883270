//! The MPC side of the memory (thesis Alg. 3, lines 15-23): when the memory's proposal
//! `(x^e, u^e)` arrives, the MPC compares its cost under the *current* OCP with the cost of
//! its own warm start, the previous solution shifted by one knot, and takes the cheaper one;
//! either way the first state is the measured one.
//!
//! ```no_run
//! # fn f(solver: &mut memmo_mpc::SolverFDDP, proposal: &memmo_memory::QueryResult) -> memmo_memory::Result<()> {
//! use memmo_memory::accept::MemoryAcceptance;
//! let mut accept = MemoryAcceptance::new();
//! // solver.problem has x0 = measured state and the current target, solver.xs/us the last
//! // solution; a memory-server client's RemoteResult works the same way (xs_vectors, us_vectors)
//! let d = accept.decide_solver(solver, &proposal.refined.xs, &proposal.refined.us)?;
//! let (xs, us) = accept.warm_start();
//! let (xs, us) = (xs.to_vec(), us.to_vec());
//! solver.solve(Some(&xs), Some(&us), 1, false, None)?;
//! println!("memory {} (cost {:.3} vs {:.3})", if d.accepted { "taken" } else { "ignored" }, d.memory_cost, d.current_cost);
//! # Ok(()) }
//! ```

use crate::error::{MemoryError, Result};
use memmo_mpc::{ShootingProblem, SolverFDDP};
use nalgebra::DVector;

/// The outcome of one comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Whether the memory's proposal is the new warm start.
    pub accepted: bool,
    /// Cost of the proposal (first state replaced by the measured one) under the current OCP.
    pub memory_cost: f64,
    /// Cost of the shifted current solution (first state measured) under the current OCP.
    pub current_cost: f64,
}

/// Alg. 3's acceptance rule with reusable buffers (no allocation after the first call of a
/// given horizon).
#[derive(Clone, Debug, Default)]
pub struct MemoryAcceptance {
    shifted_xs: Vec<DVector<f64>>,
    shifted_us: Vec<DVector<f64>>,
    proposal_xs: Vec<DVector<f64>>,
    proposal_us: Vec<DVector<f64>>,
    last: Option<Decision>,
}

fn check(what: &str, v: &[DVector<f64>], dims: &[usize]) -> Result<()> {
    if v.len() != dims.len() {
        return Err(MemoryError::InvalidArgument(format!("{what} has {} entries, the problem {}", v.len(), dims.len())));
    }
    for (i, (x, &n)) in v.iter().zip(dims).enumerate() {
        if x.len() != n {
            return Err(MemoryError::InvalidArgument(format!("{what}[{i}] has {} entries, expected {n}", x.len())));
        }
    }
    Ok(())
}

fn copy_into<'a>(dst: &mut Vec<DVector<f64>>, src: impl ExactSizeIterator<Item = &'a DVector<f64>>) {
    dst.truncate(src.len());
    for (i, s) in src.enumerate() {
        match dst.get_mut(i) {
            Some(d) if d.len() == s.len() => d.copy_from(s),
            Some(d) => *d = s.clone(),
            None => dst.push(s.clone()),
        }
    }
}

impl MemoryAcceptance {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The previous solution shifted by one knot (`x[0..T-1] <- x[1..T]`, `u[0..T-2] <-
    /// u[1..T-1]`, last entries repeated), with `x[0] = x0`.
    pub fn shift_into(xs: &[DVector<f64>], us: &[DVector<f64>], x0: &DVector<f64>, out_xs: &mut Vec<DVector<f64>>, out_us: &mut Vec<DVector<f64>>) {
        let tx = xs.len();
        copy_into(out_xs, (0..tx).map(|i| &xs[(i + 1).min(tx.saturating_sub(1))]));
        let tu = us.len();
        copy_into(out_us, (0..tu).map(|i| &us[(i + 1).min(tu.saturating_sub(1))]));
        if let Some(first) = out_xs.first_mut() {
            if first.len() == x0.len() {
                first.copy_from(x0);
            }
        }
    }

    /// Compares the proposal with the shifted current solution using `cost` (the current OCP's
    /// total cost of a trajectory); `x0` is the measured state. Sizes are checked against
    /// `x_dims` (T + 1 state sizes) and `u_dims` (T control sizes).
    #[allow(clippy::too_many_arguments)]
    pub fn decide_with(
        &mut self,
        x0: &DVector<f64>,
        x_dims: &[usize],
        u_dims: &[usize],
        mut cost: impl FnMut(&[DVector<f64>], &[DVector<f64>]) -> Result<f64>,
        current_xs: &[DVector<f64>],
        current_us: &[DVector<f64>],
        proposal_xs: &[DVector<f64>],
        proposal_us: &[DVector<f64>],
    ) -> Result<Decision> {
        self.last = None;
        check("current xs", current_xs, x_dims)?;
        check("current us", current_us, u_dims)?;
        check("proposal xs", proposal_xs, x_dims)?;
        check("proposal us", proposal_us, u_dims)?;
        if let Some(i) = proposal_xs.iter().chain(proposal_us).position(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(MemoryError::InvalidArgument(format!("the proposal has a non-finite entry (vector {i})")));
        }
        Self::shift_into(current_xs, current_us, x0, &mut self.shifted_xs, &mut self.shifted_us);
        copy_into(&mut self.proposal_xs, proposal_xs.iter());
        copy_into(&mut self.proposal_us, proposal_us.iter());
        if let Some(first) = self.proposal_xs.first_mut() {
            first.copy_from(x0);
        }
        let current_cost = cost(&self.shifted_xs, &self.shifted_us)?;
        let memory_cost = cost(&self.proposal_xs, &self.proposal_us)?;
        // Line 16 of Alg. 3: strictly lower. A non-finite current cost (a diverged MPC) loses
        // to any finite proposal; a non-finite proposal never wins.
        let accepted = memory_cost.is_finite() && (!current_cost.is_finite() || memory_cost < current_cost);
        let d = Decision { accepted, memory_cost, current_cost };
        self.last = Some(d);
        Ok(d)
    }

    /// The rule on a shooting problem (its `x0` is the measured state). The problem's data are
    /// left at the proposal's evaluation.
    pub fn decide(
        &mut self,
        problem: &mut ShootingProblem,
        current_xs: &[DVector<f64>],
        current_us: &[DVector<f64>],
        proposal_xs: &[DVector<f64>],
        proposal_us: &[DVector<f64>],
    ) -> Result<Decision> {
        let x0 = problem.x0().clone();
        let x_dims = vec![problem.nx(); problem.horizon() + 1];
        let u_dims: Vec<usize> = problem.running_models().iter().map(|m| m.nu()).collect();
        self.decide_with(&x0, &x_dims, &u_dims, |xs, us| problem.calc(xs, us).map_err(MemoryError::from), current_xs, current_us, proposal_xs, proposal_us)
    }

    /// The rule on a solver: the current solution is the solver's last iterate (`xs`, `us`),
    /// the OCP its problem.
    pub fn decide_solver(&mut self, solver: &mut SolverFDDP, proposal_xs: &[DVector<f64>], proposal_us: &[DVector<f64>]) -> Result<Decision> {
        let s = &mut *solver;
        self.decide(&mut s.problem, &s.xs, &s.us, proposal_xs, proposal_us)
    }

    /// The last decision, if the last call succeeded.
    pub fn last(&self) -> Option<Decision> {
        self.last
    }

    /// The warm start to solve from after the last decision: the proposal if accepted, else the
    /// shifted current solution (both with the measured first state). Empty before any call.
    pub fn warm_start(&self) -> (&[DVector<f64>], &[DVector<f64>]) {
        match self.last {
            Some(d) if d.accepted => (&self.proposal_xs, &self.proposal_us),
            Some(_) => (&self.shifted_xs, &self.shifted_us),
            None => (&[], &[]),
        }
    }

    /// The shifted current solution of the last call.
    pub fn shifted(&self) -> (&[DVector<f64>], &[DVector<f64>]) {
        (&self.shifted_xs, &self.shifted_us)
    }

    /// The proposal (first state measured) of the last call.
    pub fn proposal(&self) -> (&[DVector<f64>], &[DVector<f64>]) {
        (&self.proposal_xs, &self.proposal_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(x)
    }

    /// A toy OCP cost: sum of squares of every entry.
    fn sq(xs: &[DVector<f64>], us: &[DVector<f64>]) -> Result<f64> {
        Ok(xs.iter().chain(us).map(|x| x.norm_squared()).sum())
    }

    #[test]
    fn shift_repeats_the_last_knot_and_sets_x0() {
        let xs = vec![v(&[0.0]), v(&[1.0]), v(&[2.0]), v(&[3.0])];
        let us = vec![v(&[10.0]), v(&[11.0]), v(&[12.0])];
        let (mut ox, mut ou) = (Vec::new(), Vec::new());
        MemoryAcceptance::shift_into(&xs, &us, &v(&[-1.0]), &mut ox, &mut ou);
        assert_eq!(ox, vec![v(&[-1.0]), v(&[2.0]), v(&[3.0]), v(&[3.0])]);
        assert_eq!(ou, vec![v(&[11.0]), v(&[12.0]), v(&[12.0])]);
    }

    #[test]
    fn cheaper_proposal_wins_and_ties_keep_the_current_solution() {
        let mut a = MemoryAcceptance::new();
        let x0 = v(&[0.5]);
        let cur = (vec![v(&[0.0]), v(&[2.0]), v(&[2.0])], vec![v(&[1.0]), v(&[1.0])]);
        let cheap = (vec![v(&[9.0]), v(&[0.1]), v(&[0.1])], vec![v(&[0.1]), v(&[0.1])]);
        let d = a.decide_with(&x0, &[1, 1, 1], &[1, 1], sq, &cur.0, &cur.1, &cheap.0, &cheap.1).unwrap();
        assert!(d.accepted && d.memory_cost < d.current_cost);
        // x0 replaced the proposal's first state
        assert_eq!(a.warm_start().0[0], x0);
        assert!((d.memory_cost - (0.25 + 0.01 * 4.0)).abs() < 1e-12);
        let (sx, su) = (a.shifted().0.to_vec(), a.shifted().1.to_vec());
        let d = a.decide_with(&x0, &[1, 1, 1], &[1, 1], sq, &cur.0, &cur.1, &sx, &su).unwrap();
        assert!(!d.accepted && d.memory_cost == d.current_cost);
        assert_eq!(a.warm_start().0, a.shifted().0);
        // a dearer proposal loses: the decision follows both costs, known here by hand
        let dear = (vec![v(&[0.0]), v(&[3.0]), v(&[3.0])], vec![v(&[2.0]), v(&[2.0])]);
        let d = a.decide_with(&x0, &[1, 1, 1], &[1, 1], sq, &cur.0, &cur.1, &dear.0, &dear.1).unwrap();
        let shifted_cost = 0.25 + 4.0 + 4.0 + 1.0 + 1.0; // x0, xs[2], xs[2] repeated, us[1] twice
        assert!((d.current_cost - shifted_cost).abs() < 1e-12 && (d.memory_cost - (0.25 + 18.0 + 8.0)).abs() < 1e-12);
        assert!(!d.accepted && a.warm_start().0 == a.shifted().0 && a.warm_start().1 == a.shifted().1);
        // a diverged MPC solution loses to a finite proposal
        let nan = |xs: &[DVector<f64>], us: &[DVector<f64>]| if xs[1][0] == 2.0 { Ok(f64::NAN) } else { sq(xs, us) };
        assert!(a.decide_with(&x0, &[1, 1, 1], &[1, 1], nan, &cur.0, &cur.1, &cheap.0, &cheap.1).unwrap().accepted);
    }

    #[test]
    fn wrong_sizes_and_non_finite_proposals_are_errors() {
        let mut a = MemoryAcceptance::new();
        let x0 = v(&[0.0]);
        let good = (vec![v(&[0.0]), v(&[0.0])], vec![v(&[0.0])]);
        let short = (vec![v(&[0.0])], vec![v(&[0.0])]);
        assert!(a.decide_with(&x0, &[1, 1], &[1], sq, &good.0, &good.1, &short.0, &short.1).is_err());
        let wide = (vec![v(&[0.0]), v(&[0.0, 1.0])], vec![v(&[0.0])]);
        assert!(a.decide_with(&x0, &[1, 1], &[1], sq, &good.0, &good.1, &wide.0, &wide.1).is_err());
        let nan = (vec![v(&[0.0]), v(&[f64::NAN])], vec![v(&[0.0])]);
        assert!(a.decide_with(&x0, &[1, 1], &[1], sq, &good.0, &good.1, &nan.0, &nan.1).is_err());
        assert!(a.last().is_none() && a.warm_start().0.is_empty());
    }
}
