//! One row of a library: a task and, when it succeeded, its trajectory ([`TrajectoryRecord`]).

use crate::error::{DatasetError, Result};
use crate::meta::LibraryMeta;

/// The `status` of a successful task.
pub const STATUS_OK: &str = "ok";

/// One task of a library and its trajectory.
///
/// Invariants (checked by [`TrajectoryRecord::validate`], by the writer and by the reader):
/// `theta` has `theta_dim` and `x0` has `nx` finite entries; when `status == "ok"`, `xs` is
/// `(T+1) x nx` and `us` is `T x nu`, every value finite, `cost` and the planner statistics
/// finite or `None`; otherwise `xs`, `us` and `cost` are `None` and `status` is a non-empty
/// failure reason.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryRecord {
    /// The task index (unique in a library).
    pub id: u64,
    /// The task key (hand target position, or an extended key).
    pub theta: Vec<f64>,
    /// The initial state.
    pub x0: Vec<f64>,
    /// States `x_0 .. x_T` (T+1 rows of nx), `None` when the task failed.
    pub xs: Option<Vec<Vec<f64>>>,
    /// Controls `u_0 .. u_{T-1}` (T rows of nu), `None` when the task failed.
    pub us: Option<Vec<Vec<f64>>>,
    /// Cost of `(xs, us)` under the library's OCP, `None` until computed (always `None` for a
    /// failed task).
    pub cost: Option<f64>,
    /// `"ok"` or the failure reason (`goal_in_collision`, `ik_failed`, `plan_timeout`,
    /// `dense_invalid:collision@37`, `error:...`).
    pub status: String,
    /// Planner wall time in seconds.
    pub planner_time_s: Option<f64>,
    /// Number of nodes in the planner's tree(s).
    pub tree_nodes: Option<u64>,
    /// Length of the planned path (planning-space metric).
    pub path_length: Option<f64>,
    /// Minimum obstacle clearance along the stored states, in metres.
    pub min_clearance: Option<f64>,
    /// The offline optimisation of the planned trajectory (successful rows only; `None`: not
    /// optimised, as in every library written before the optimisation columns).
    pub optimization: Option<Optimization>,
}

/// The planned trajectory solved to convergence with the library's OCP for the row's own
/// target (FDDP warm-started by `xs`, `us`), then re-checked for collisions.
///
/// Invariants: `status` is `"ok"` (converged and collision-free) or the failure reason; the
/// trajectory is present exactly when `status == "ok"`, `(T+1) x nx` and `T x nu`, finite;
/// the numbers are finite or `None`.
#[derive(Clone, Debug, PartialEq)]
pub struct Optimization {
    /// `"ok"`, or why the optimised trajectory was not kept: `not_converged:<iterations>`,
    /// `<reason>@<t>:<what>` (state t fails the planner's validity test: `collision`,
    /// `self_collision`, `com`), `error:<message>`.
    pub status: String,
    /// Optimised states `x_0 .. x_T` (`status == "ok"` only).
    pub xs: Option<Vec<Vec<f64>>>,
    /// Optimised controls `u_0 .. u_{T-1}` (`status == "ok"` only).
    pub us: Option<Vec<Vec<f64>>>,
    /// Cost of the solver's last iterate under the library's OCP.
    pub cost: Option<f64>,
    /// FDDP iterations.
    pub iterations: Option<u64>,
    /// Wall time of the optimisation (s).
    pub time_s: Option<f64>,
    /// Minimum obstacle clearance along the optimised states (planner's collision model, m).
    pub min_clearance: Option<f64>,
}

impl Optimization {
    /// Whether the optimised trajectory is kept (`status == "ok"`).
    pub fn is_ok(&self) -> bool {
        self.status == STATUS_OK
    }

    /// A failed optimisation: its reason and what was measured.
    pub fn failed(status: impl Into<String>, cost: Option<f64>, iterations: Option<u64>, time_s: Option<f64>) -> Self {
        Optimization { status: status.into(), xs: None, us: None, cost, iterations, time_s, min_clearance: None }
    }
}

impl TrajectoryRecord {
    /// A successful task with its trajectory; cost and statistics unset.
    pub fn ok(id: u64, theta: Vec<f64>, x0: Vec<f64>, xs: Vec<Vec<f64>>, us: Vec<Vec<f64>>) -> Self {
        TrajectoryRecord {
            id,
            theta,
            x0,
            xs: Some(xs),
            us: Some(us),
            cost: None,
            status: STATUS_OK.into(),
            planner_time_s: None,
            tree_nodes: None,
            path_length: None,
            min_clearance: None,
            optimization: None,
        }
    }

    /// A failed task with its failure reason; statistics unset.
    pub fn failed(id: u64, theta: Vec<f64>, x0: Vec<f64>, status: impl Into<String>) -> Self {
        TrajectoryRecord {
            id,
            theta,
            x0,
            xs: None,
            us: None,
            cost: None,
            status: status.into(),
            planner_time_s: None,
            tree_nodes: None,
            path_length: None,
            min_clearance: None,
            optimization: None,
        }
    }

    /// The optimised trajectory when its optimisation succeeded, else `None`.
    #[allow(clippy::type_complexity)]
    pub fn optimized(&self) -> Option<(&[Vec<f64>], &[Vec<f64>])> {
        match &self.optimization {
            Some(Optimization { xs: Some(xs), us: Some(us), .. }) => Some((xs.as_slice(), us.as_slice())),
            _ => None,
        }
    }

    /// Whether the task succeeded (`status == "ok"`).
    pub fn is_ok(&self) -> bool {
        self.status == STATUS_OK
    }

    /// The failure category: the status up to its first `:` or `@` (`"dense_invalid"` for
    /// `"dense_invalid:collision@37"`), `"ok"` for a success.
    pub fn status_kind(&self) -> &str {
        self.status.split([':', '@']).next().unwrap_or("")
    }

    /// Checks the record against the library's dimensions (see the type's invariants).
    pub fn validate(&self, meta: &LibraryMeta) -> Result<()> {
        let id = self.id;
        let err = |what: String| DatasetError::row(id, what);
        if self.theta.len() != meta.theta_dim {
            return Err(err(format!("theta has length {}, expected theta_dim = {}", self.theta.len(), meta.theta_dim)));
        }
        if let Some(i) = first_non_finite(&self.theta) {
            return Err(err(format!("theta[{i}] = {} is not finite", self.theta[i])));
        }
        if self.x0.len() != meta.nx {
            return Err(err(format!("x0 has length {}, expected nx = {}", self.x0.len(), meta.nx)));
        }
        if let Some(i) = first_non_finite(&self.x0) {
            return Err(err(format!("x0[{i}] = {} is not finite", self.x0[i])));
        }
        if self.status.is_empty() {
            return Err(err("empty status (use \"ok\" or a failure reason)".into()));
        }
        if !self.is_ok() {
            if self.xs.is_some() || self.us.is_some() {
                return Err(err(format!("status {:?} but xs/us are not null", self.status)));
            }
            if self.cost.is_some() {
                return Err(err(format!("status {:?} but cost is not null", self.status)));
            }
            if self.optimization.is_some() {
                return Err(err(format!("status {:?} but opt_status is not null (only a planned trajectory is optimised)", self.status)));
            }
            return Ok(());
        }
        let (Some(xs), Some(us)) = (&self.xs, &self.us) else {
            return Err(err("status \"ok\" but xs or us is null".into()));
        };
        check_matrix(id, "xs", xs, meta.horizon + 1, meta.nx)?;
        check_matrix(id, "us", us, meta.horizon, meta.nu)?;
        for (name, v) in
            [("cost", self.cost), ("planner_time_s", self.planner_time_s), ("path_length", self.path_length), ("min_clearance", self.min_clearance)]
        {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(err(format!("{name} = {v} is not finite")));
                }
            }
        }
        if let Some(o) = &self.optimization {
            if o.status.is_empty() {
                return Err(err("empty opt_status (use \"ok\" or a failure reason)".into()));
            }
            match (o.is_ok(), &o.xs, &o.us) {
                (true, Some(xs), Some(us)) => {
                    check_matrix(id, "xs_opt", xs, meta.horizon + 1, meta.nx)?;
                    check_matrix(id, "us_opt", us, meta.horizon, meta.nu)?;
                }
                (true, _, _) => return Err(err("opt_status \"ok\" but xs_opt or us_opt is null".into())),
                (false, None, None) => {}
                (false, _, _) => return Err(err(format!("opt_status {:?} but xs_opt/us_opt are not null", o.status))),
            }
            for (name, v) in [("cost_opt", o.cost), ("opt_time_s", o.time_s), ("opt_min_clearance", o.min_clearance)] {
                if let Some(v) = v {
                    if !v.is_finite() {
                        return Err(err(format!("{name} = {v} is not finite")));
                    }
                }
            }
        }
        Ok(())
    }
}

fn first_non_finite(v: &[f64]) -> Option<usize> {
    v.iter().position(|x| !x.is_finite())
}

fn check_matrix(id: u64, name: &str, m: &[Vec<f64>], rows: usize, cols: usize) -> Result<()> {
    if m.len() != rows {
        return Err(DatasetError::row(id, format!("{name} has {} rows, expected {rows}", m.len())));
    }
    for (t, row) in m.iter().enumerate() {
        if row.len() != cols {
            return Err(DatasetError::row(id, format!("{name}[{t}] has length {}, expected {cols}", row.len())));
        }
        if let Some(i) = first_non_finite(row) {
            return Err(DatasetError::row(id, format!("{name}[{t}][{i}] = {} is not finite", row[i])));
        }
    }
    Ok(())
}
