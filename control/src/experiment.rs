//! One closed-loop experiment from its options to its files: build the scenario and the loop,
//! run it, summarise it on the plant, write the run folder. The command line and the Python API
//! both go through [`run_experiment`].

use crate::closed_loop::{write_run, ClosedLoop, LoopOptions, Summary};
use crate::error::{ControlError, Result};
use crate::scenario::{Scenario, ScenarioOptions};
use std::path::Path;

/// The outcome of an experiment that ran (set-up errors are `Err` of [`run_experiment`]).
#[derive(Debug)]
pub struct Outcome {
    /// The summary (also in `summary.json`).
    pub summary: Summary,
    /// Why the run stopped early, if it did (the files hold everything up to that point).
    pub error: Option<ControlError>,
}

/// Builds, runs and summarises an experiment; writes the run folder when `out` is given (also
/// when the run stops early). `plant_dt` overrides the plant step.
pub fn run_experiment(scenario: &ScenarioOptions, options: &LoopOptions, plant_dt: Option<f64>, out: Option<&Path>) -> Result<Outcome> {
    let mut s = Scenario::build(scenario)?;
    if let Some(dt) = plant_dt {
        s.plant.timestep = dt;
    }
    let model = s.model.clone();
    let mut cl = ClosedLoop::new(s, options.clone())?;
    let (rec, error) = cl.run();
    let summary = cl.summary(&rec, error.as_ref());
    if let Some(dir) = out {
        write_run(dir, &rec, &summary, &model)?;
    }
    Ok(Outcome { summary, error })
}
