//! The offline optimisation of the planned trajectories (`memmo build-library --optimize`,
//! thesis Sec. 7.2's "dataset of optimal trajectories").
//!
//! For a successful row with target `theta` and plan `(xs_p, us_p)`:
//! `(xs*, us*) = FDDP(OCP(theta), warm start (xs_p, us_p), infeasible)`, run until Crocoddyl's
//! stopping test holds (feasible and `stop < th_stop`) or `max_iter` iterations; `OCP(theta)`
//! is the library's own `avoid` OCP ([`memmo_memory::OcpSpec::from_meta`], the one its `cost`
//! column and the memory's refinement use), with the row's own pole in a library over a pole
//! range. Every optimised state is then re-checked with the planner's validity test
//! ([`memmo_planner::Problem::reject_q`]: joint limits, collisions with the planner's model, the
//! CoM box for a free flyer), against that pole. A row whose optimisation does not converge or
//! fails the check keeps its plan; its `opt_status` says why.
//!
//! The result is a function of the row alone (FDDP restarts its regularisation at every solve),
//! so a library stays deterministic for a seed whatever the order or thread its rows are
//! optimised in, and a row recovered from the journal after a kill is optimised the same way.

use memmo_datasets::{LibraryMeta, Optimization, TrajectoryRecord};
use memmo_dynamics::Model;
use memmo_memory::{OcpSpec, Refiner, MAX_REFINE_ITERS};
use memmo_planner::problem::Workspace;
use memmo_planner::Problem;
use nalgebra::DVector;
use std::borrow::Cow;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Default iteration cap of the offline optimisation.
pub const DEFAULT_MAX_ITER: usize = 500;

/// One solver and one planner workspace (used by one thread at a time).
struct Slot {
    refiner: Refiner,
    ws: Workspace,
}

/// Optimises rows with a library's OCP; shareable between threads (a pool of solvers).
pub struct Optimizer {
    spec: OcpSpec,
    problem: Arc<Problem>,
    max_iter: usize,
    pool: Mutex<Vec<Slot>>,
}

impl std::fmt::Debug for Optimizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Optimizer")
            .field("max_iter", &self.max_iter)
            .finish()
    }
}

impl Optimizer {
    /// The optimiser of the library described by `meta` whose rows start at `x0`; `problem`
    /// is the planner's problem of the run (its collision model checks the results).
    pub fn new(
        meta: &LibraryMeta,
        x0: &[f64],
        model: Arc<Model>,
        problem: Arc<Problem>,
        max_iter: usize,
    ) -> memmo_memory::Result<Self> {
        if max_iter == 0 || max_iter > MAX_REFINE_ITERS {
            return Err(memmo_memory::MemoryError::InvalidArgument(format!(
                "the optimisation's iteration cap must be in 1..={MAX_REFINE_ITERS}, got {max_iter}"
            )));
        }
        let spec = OcpSpec::from_meta(meta, x0, Some(model), true, None)?;
        // built once here so that a bad OCP is an error of the build, not of every row
        let first = Slot {
            refiner: Refiner::new(&spec)?,
            ws: problem.workspace(),
        };
        Ok(Self {
            spec,
            problem,
            max_iter,
            pool: Mutex::new(vec![first]),
        })
    }

    /// The optimisation of a successful row (`None` for a failed one). Never an error: what
    /// goes wrong is the returned status.
    pub fn optimize(&self, rec: &TrajectoryRecord) -> Option<Optimization> {
        let (Some(xs), Some(us)) = (&rec.xs, &rec.us) else {
            return None;
        };
        if !rec.is_ok() {
            return None;
        }
        let t0 = Instant::now();
        let pooled = self.pool.lock().ok().and_then(|mut p| p.pop());
        let mut slot = match pooled {
            Some(s) => s,
            None => match Refiner::new(&self.spec) {
                Ok(refiner) => Slot {
                    refiner,
                    ws: self.problem.workspace(),
                },
                Err(e) => {
                    return Some(Optimization::failed(
                        error_status(&e.to_string()),
                        None,
                        None,
                        None,
                    ))
                }
            },
        };
        let out = self.run(&mut slot, rec, xs, us, t0);
        if let Ok(mut p) = self.pool.lock() {
            p.push(slot);
        }
        Some(out)
    }

    fn run(
        &self,
        slot: &mut Slot,
        rec: &TrajectoryRecord,
        xs: &[Vec<f64>],
        us: &[Vec<f64>],
        t0: Instant,
    ) -> Optimization {
        if rec.theta.len() < 3 {
            return Optimization::failed("error:task key shorter than 3", None, None, None);
        }
        let xs: Vec<DVector<f64>> = xs.iter().map(|x| DVector::from_column_slice(x)).collect();
        let us: Vec<DVector<f64>> = us.iter().map(|u| DVector::from_column_slice(u)).collect();
        let target = self.spec.world_target(&rec.theta);
        // the row's own pole (a library over a pole range): in the OCP and in the check
        let mut problem = Cow::Borrowed(self.problem.as_ref());
        if let Some(pole) = self.spec.world_pole(&rec.theta) {
            if let Err(e) = slot.refiner.set_pole(&pole) {
                return Optimization::failed(error_status(&e.to_string()), None, None, None);
            }
            match self.problem.with_pole_axis(rec.theta[3], rec.theta[4]) {
                Ok(Some(p)) => problem = Cow::Owned(p),
                Ok(None) => {
                    return Optimization::failed(
                        "error:the start collides with the row's pole",
                        None,
                        None,
                        None,
                    )
                }
                Err(e) => {
                    return Optimization::failed(error_status(&e.to_string()), None, None, None)
                }
            }
        }
        let solved = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            slot.refiner
                .refine(target, Some(&rec.x0), &xs, &us, self.max_iter)
        }));
        let s = match solved {
            Ok(Ok(s)) => s,
            Ok(Err(e)) => {
                return Optimization::failed(
                    error_status(&e.to_string()),
                    None,
                    None,
                    Some(t0.elapsed().as_secs_f64()),
                )
            }
            Err(_) => {
                return Optimization::failed(
                    "error:the solver panicked",
                    None,
                    None,
                    Some(t0.elapsed().as_secs_f64()),
                )
            }
        };
        let time = || Some(t0.elapsed().as_secs_f64());
        let cost = Some(s.cost).filter(|c| c.is_finite());
        let iterations = Some(s.iterations as u64);
        if !s.converged {
            return Optimization::failed(
                format!("not_converged:{}", s.iterations),
                cost,
                iterations,
                time(),
            );
        }
        // the planner's validity test on every optimised state, and the pole clearance
        let nq = problem.model.nq;
        let mut clearance = f64::INFINITY;
        for (t, x) in s.xs.iter().enumerate() {
            let q = &x.as_slice()[..nq];
            if let Some(r) = problem.reject_q(&mut slot.ws, q) {
                let what = problem.describe(&r).replace(['@', '\n'], " ");
                return Optimization::failed(
                    format!("{}@{t}:{what}", r.name()),
                    cost,
                    iterations,
                    time(),
                );
            }
            clearance = clearance.min(problem.collision.pole_clearance(&slot.ws.cd));
        }
        let rows = |v: &[DVector<f64>]| v.iter().map(|x| x.as_slice().to_vec()).collect::<Vec<_>>();
        Optimization {
            status: memmo_datasets::STATUS_OK.into(),
            xs: Some(rows(&s.xs)),
            us: Some(rows(&s.us)),
            cost,
            iterations,
            time_s: time(),
            min_clearance: Some(clearance).filter(|c| c.is_finite()),
        }
    }
}

/// `error:<message>` on one line without the `@` separator, bounded (a library column).
fn error_status(msg: &str) -> String {
    let m: String = msg
        .chars()
        .map(|c| if c.is_control() || c == '@' { ' ' } else { c })
        .take(200)
        .collect();
    format!("error:{}", m.trim())
}
