//! The closed loop: the receding-horizon MPC, its low level and the memory of motion against the
//! MuJoCo plant, in lock-step simulated time, and everything measured on the plant.
//!
//! One MPC cycle: measure the plant at tick `k` (time `t = k dt`), ask the memory (at its
//! period), set the target `r*(t)`, shift the last solution, offer an arrived memory proposal
//! (Alg. 3), run the FDDP iteration(s) and publish the policy. The cycle's wall time `L` is the
//! latency: the plant runs the *previous* policy for the next `D = ceil(L / dt)` ticks (or the
//! fixed / no latency of [`crate::latency::Latency`]), then the new one, and the next cycle
//! starts with the state at tick `k + D` (the MPC runs back to back, as on the robot). Every
//! metric of the summary is computed from the plant's own state and contacts.

use crate::error::{ControlError, Result};
use crate::latency::Latency;
use crate::log::{Column, Table};
use crate::memory::{shift_proposal, MemoryInLoop, MemoryLoopOptions};
use crate::mpc::RecedingHorizonMpc;
use crate::plant::{MujocoPlant, Pole};
use crate::policy::{Feedback, LowLevel, Policy};
use crate::scenario::{Scenario, ScenarioKind};
use crate::walking::{summarize_walk, WalkProbe, WalkRecord, WalkSummary};
use memmo_mpc::residual::closest_segment_params;
use memmo_mpc::StateMultibody;
use nalgebra::Vector3;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// An external force on a body for a while (world frame, at the body's centre of mass).
#[derive(Clone, Debug, PartialEq)]
pub struct Push {
    /// Start (s).
    pub t: f64,
    /// Force (N).
    pub force: [f64; 3],
    /// Duration (s).
    pub duration: f64,
    /// Body (default: the root link).
    pub body: Option<String>,
}

impl std::str::FromStr for Push {
    type Err = ControlError;
    /// `T:FX,FY,FZ:DURATION`, e.g. `1.0:0,50,0:0.1`.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || ControlError::InvalidArgument(format!("push '{s}': expected T:FX,FY,FZ:DURATION (e.g. 1.0:0,50,0:0.1)"));
        let parts: Vec<&str> = s.split(':').collect();
        if parts.len() != 3 {
            return Err(bad());
        }
        let t: f64 = parts[0].parse().map_err(|_| bad())?;
        let f: Vec<f64> = parts[1].split(',').map(|v| v.parse::<f64>()).collect::<std::result::Result<_, _>>().map_err(|_| bad())?;
        let duration: f64 = parts[2].parse().map_err(|_| bad())?;
        if f.len() != 3 || !(t.is_finite() && t >= 0.0 && duration.is_finite() && duration > 0.0) || f.iter().any(|v| !v.is_finite()) {
            return Err(bad());
        }
        Ok(Push { t, force: [f[0], f[1], f[2]], duration, body: None })
    }
}

/// How the loop runs.
#[derive(Clone, Debug)]
pub struct LoopOptions {
    /// Simulated duration (s).
    pub duration: f64,
    /// Low-level feedback.
    pub feedback: Feedback,
    /// Latency of an MPC cycle.
    pub latency: Latency,
    /// FDDP iterations per cycle (1).
    pub iters: usize,
    /// Threads of the MPC's knot evaluations (0: the default of the model size).
    pub threads: usize,
    /// Shortest MPC period (s); 0: cycles run back to back.
    pub mpc_period: f64,
    /// Pushes on the robot.
    pub pushes: Vec<Push>,
    /// Time at which the hand task ends (its cost is then switched off knot by knot from the end).
    pub release_at: Option<f64>,
    /// The memory of motion, if any.
    pub memory: Option<MemoryLoopOptions>,
    /// Iterations of the initial solve before the motion starts (Alg. 1 line 9).
    pub initial_iters: usize,
    /// For `stuck_fraction`: how far (m, in y) beyond the pole the target must be.
    pub stuck_margin: f64,
    /// Print progress to stderr every simulated second.
    pub progress: bool,
    /// Step the plant on its own thread while the MPC solves (`None`: no). The simulation is
    /// the same either way; only the wall time differs.
    pub plant_thread: Option<bool>,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self {
            duration: 3.0,
            feedback: Feedback::Riccati,
            latency: Latency::Measured,
            iters: 1,
            threads: 0,
            mpc_period: 0.0,
            pushes: Vec::new(),
            release_at: None,
            memory: None,
            initial_iters: 100,
            stuck_margin: 0.05,
            progress: false,
            plant_thread: None,
        }
    }
}

/// What the memory did at one arrival.
#[derive(Clone, Debug, Default)]
pub struct MemoryEvent {
    /// Simulated time of the question.
    pub t_ask: f64,
    /// Simulated time the answer applied.
    pub t_arrive: f64,
    /// Wall time of the query.
    pub wall_ms: f64,
    /// The MPC cycle that considered it.
    pub cycle: usize,
    /// The task key asked (task frame; the library's `theta_dim` values).
    pub theta: Vec<f64>,
    /// Winning neighbour.
    pub neighbour: Option<u64>,
    /// Its key distance.
    pub distance: Option<f64>,
    /// Its cost under the memory's OCP.
    pub refined_cost: Option<f64>,
    /// Its cost under the MPC's current OCP (first state measured).
    pub memory_cost: Option<f64>,
    /// The shifted MPC solution's cost under the same OCP.
    pub current_cost: Option<f64>,
    /// Whether the MPC took it.
    pub accepted: bool,
    /// Why there was no proposal.
    pub error: Option<String>,
}

/// Per MPC cycle.
#[derive(Clone, Debug, Default)]
pub struct CycleRow {
    /// Index (0 is the initial solve).
    pub cycle: usize,
    /// Simulated time of the measurement.
    pub t: f64,
    /// Ticks before the policy applied.
    pub delay_ticks: usize,
    /// Wall time of the cycle (ms).
    pub cycle_ms: f64,
    /// Cost of the new iterate.
    pub cost: f64,
    /// Iterations.
    pub iterations: usize,
    /// Stopping criterion.
    pub stop: f64,
    /// Gap of the new iterate.
    pub ffeas: f64,
    /// Step length.
    pub step: f64,
    /// Target of the cycle.
    pub target: Option<[f64; 3]>,
    /// Index into the memory events when a proposal was considered.
    pub memory_event: Option<usize>,
}

/// Everything recorded during a run.
#[derive(Clone, Debug, Default)]
pub struct Record {
    /// State size.
    pub nx: usize,
    /// Motors.
    pub nu: usize,
    /// Plant step.
    pub dt: f64,
    /// Per plant step: time.
    pub t: Vec<f64>,
    /// Per plant step: the cycle whose policy was applied.
    pub policy_cycle: Vec<u64>,
    /// Per plant step: the measured state (nx each, before the step).
    pub x: Vec<f64>,
    /// Per plant step: the applied (clipped) torque.
    pub tau: Vec<f64>,
    /// Per plant step: the target.
    pub target: Vec<Option<[f64; 3]>>,
    /// Per plant step: the hand position (world, plant).
    pub hand: Vec<[f64; 3]>,
    /// Per plant step: any torque clipped.
    pub clipped: Vec<bool>,
    /// Per plant step: contacts floor / robot other than feet.
    pub body_floor: Vec<u64>,
    /// Per plant step: contacts pole / robot.
    pub pole_contacts: Vec<u64>,
    /// Per plant step: forearm capsule - pole surface distance (avoid).
    pub clearance: Vec<Option<f64>>,
    /// Per plant step: largest sole displacement in the floor plane since the start.
    pub foot_slip: Vec<f64>,
    /// The MPC cycles.
    pub cycles: Vec<CycleRow>,
    /// The memory's answers.
    pub memory: Vec<MemoryEvent>,
    /// Wall time of the loop, after the initial solve (s).
    pub wall_s: f64,
    /// Wall time of the initial solve (s).
    pub initial_solve_s: f64,
    /// Wall time of the plant steps (s).
    pub plant_s: f64,
    /// Wall time of the low level (s).
    pub lowlevel_s: f64,
    /// Messages (memory unreachable, ...).
    pub notes: Vec<String>,
    /// Walking measurements (walk scenario).
    pub walk: Option<WalkRecord>,
    /// FDDP iterations of the initial solve.
    pub initial_iterations: usize,
    /// Cost after the initial solve.
    pub initial_cost: f64,
    /// The memory's offer before the initial solve (walking library).
    pub initial_memory: Option<InitialMemory>,
}

/// A memory proposal offered before the first solve (Alg. 3's rule against the static warm start).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct InitialMemory {
    /// The library task.
    pub neighbour: u64,
    /// Its key distance.
    pub distance: f64,
    /// Its cost under the OCP (first state measured).
    pub memory_cost: f64,
    /// The static warm start's cost.
    pub static_cost: f64,
    /// Whether it became the warm start.
    pub accepted: bool,
}

/// The `summary.json` of a run (every figure measured on the plant).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Model preset.
    pub model: String,
    /// Low-level feedback.
    pub feedback: String,
    /// Latency model.
    pub latency: String,
    /// Requested duration (s).
    pub duration_s: f64,
    /// Simulated time reached (s).
    pub simulated_s: f64,
    /// Whether the run reached its duration.
    pub completed: bool,
    /// The error that stopped it.
    pub error: Option<String>,
    /// Base height dropped by more than 0.2 m, or a body other than the feet touched the floor.
    pub fell: bool,
    /// Largest drop of the base height (m; free flyer).
    pub base_drop_m: Option<f64>,
    /// Largest displacement of a sole in the floor plane (m; free flyer).
    pub foot_slip_m: Option<f64>,
    /// RMS of the hand-target distance over the run (m).
    pub hand_rms_error_m: Option<f64>,
    /// RMS of the hand-target distance over the last simulated second (m).
    pub hand_rms_error_last_s_m: Option<f64>,
    /// Hand-target distance at the end (m).
    pub hand_final_error_m: Option<f64>,
    /// RMS over the run of the norm of the torque's first difference at the plant rate (N m).
    pub torque_oscillation: f64,
    /// Fraction of the plant steps with a torque clipped to its effort limit.
    pub torque_clipped_fraction: f64,
    /// MPC cycles run.
    pub mpc_cycles: usize,
    /// 1 / mean MPC cycle time (Hz).
    pub mpc_rate_hz: f64,
    /// Median MPC cycle time (ms).
    pub solve_ms_p50: f64,
    /// 99th percentile of the MPC cycle time (ms).
    pub solve_ms_p99: f64,
    /// Longest MPC cycle (ms).
    pub solve_ms_max: f64,
    /// Simulated time over wall time.
    pub real_time_factor: f64,
    /// Wall time of the loop (s).
    pub wall_s: f64,
    /// Share of the wall time spent stepping the plant.
    pub plant_share: f64,
    /// Mean wall time of a plant step (ms).
    pub plant_ms_per_step: f64,
    /// Share of the wall time spent in the MPC cycles.
    pub mpc_share: f64,
    /// Threads of the MPC.
    pub mpc_threads: usize,
    /// FDDP iterations per cycle.
    pub iters: usize,
    /// Plant step (s).
    pub plant_dt: f64,
    /// Avoid: the pole axis (x, y) and radius in the world.
    pub pole: Option<[f64; 3]>,
    /// Wall time of the initial solve, before the motion starts (s).
    pub initial_solve_s: f64,
    /// Avoid: fraction of the time the target is across the pole (in y, by more than the margin)
    /// from the hand.
    pub stuck_fraction: Option<f64>,
    /// Avoid: smallest forearm-capsule - pole surface distance on the plant (m).
    pub min_clearance_m: Option<f64>,
    /// Avoid: plant steps with a contact between the robot and the pole.
    pub arm_pole_contacts: Option<u64>,
    /// Memory: queries sent.
    pub memory_queries: Option<usize>,
    /// Memory: answers considered by the MPC.
    pub memory_answers: Option<usize>,
    /// Memory: answers the MPC took.
    pub memory_accepted: Option<usize>,
    /// Memory: failed queries.
    pub memory_errors: Option<usize>,
    /// Memory: queries skipped while one was in flight.
    pub memory_skipped: Option<usize>,
    /// Memory: median wall time of a query (ms).
    pub memory_latency_ms_p50: Option<f64>,
    /// Memory: what it was.
    pub memory: Option<String>,
    /// FDDP iterations of the initial solve (to convergence, or the cap).
    pub initial_iterations: usize,
    /// Cost after the initial solve.
    pub initial_cost: f64,
    /// The walking memory's offer before the first solve.
    pub initial_memory: Option<InitialMemory>,
    /// Walking: the keys of [`WalkSummary`] (walk scenario).
    #[serde(flatten)]
    pub walk: Option<WalkSummary>,
    /// Messages of the run.
    pub notes: Vec<String>,
}

fn percentile(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let i = ((p / 100.0) * (s.len() - 1) as f64).round() as usize;
    s[i.min(s.len() - 1)]
}

/// Surface distance between the forearm segment (radius `r_arm`) and the pole.
fn clearance(a: [f64; 3], b: [f64; 3], r_arm: f64, pole: &Pole) -> f64 {
    let (a, b) = (Vector3::from(a), Vector3::from(b));
    let (p, q) = pole.axis();
    let (s, t) = closest_segment_params(&a, &b, &p, &q);
    ((a + (b - a) * s) - (p + (q - p) * t)).norm() - r_arm - pole.radius
}

/// A closed-loop run being set up or run.
pub struct ClosedLoop {
    scenario: Scenario,
    options: LoopOptions,
    plant: MujocoPlant,
    mpc: RecedingHorizonMpc,
    low: LowLevel,
    memory: Option<MemoryInLoop>,
    notes: Vec<String>,
    threads: usize,
    last_policy: Option<Policy>,
}

impl std::fmt::Debug for ClosedLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClosedLoop").field("scenario", &self.scenario.options.kind).field("model", &self.scenario.options.preset).finish()
    }
}

impl ClosedLoop {
    /// Builds the plant, the MPC (with its initial solve still to do), the low level and the
    /// memory node of a scenario.
    pub fn new(mut scenario: Scenario, options: LoopOptions) -> Result<Self> {
        if !(options.duration.is_finite() && options.duration > 0.0) {
            return Err(ControlError::InvalidArgument(format!("the duration must be positive, got {}", options.duration)));
        }
        if !(options.mpc_period.is_finite() && options.mpc_period >= 0.0) {
            return Err(ControlError::InvalidArgument(format!("the MPC period must be >= 0, got {}", options.mpc_period)));
        }
        let preset = scenario.options.preset;
        let model = scenario.model.clone();
        let plant = MujocoPlant::from_preset(&model, preset, None, &scenario.plant)?;
        let threads = if options.threads > 0 {
            options.threads
        } else if model.nv > 12 {
            2
        } else {
            1
        };
        // a problem over the scenario's own knot models (shared, so the scenario's cost handles
        // and hand residual act on the MPC's problem)
        let mpc = {
            let o = &scenario.ocp;
            let problem = memmo_mpc::ShootingProblem::new(o.x0.as_slice(), o.problem.running_models().to_vec(), o.problem.terminal_model().clone())?;
            let mut m = RecedingHorizonMpc::new(problem, o.costs.clone(), scenario.hand.clone(), o.xs.clone(), o.us.clone(), options.iters, threads)?;
            m.set_moving_target(scenario.motion.is_moving());
            if let Some(w) = scenario.walking.as_mut() {
                if let Some(h) = w.horizon.take() {
                    m.set_locomotion(h, w.dt)?;
                }
            }
            m
        };
        let low = LowLevel::new(StateMultibody::new(model.clone()), options.feedback, plant.effort_limits())?;
        let mut notes = Vec::new();
        let memory = match &options.memory {
            None => None,
            Some(mo) => {
                let pole = scenario.pole().map(|p| [p.x, p.y]);
                match MemoryInLoop::open(mo.clone(), &model, preset.name(), pole, mpc.horizon())? {
                    Ok(m) => Some(m),
                    Err(note) => {
                        notes.push(note);
                        None
                    }
                }
            }
        };
        Ok(Self { scenario, options, plant, mpc, low, memory, notes, threads, last_policy: None })
    }

    /// The plant.
    pub fn plant(&self) -> &MujocoPlant {
        &self.plant
    }

    /// The plant, mutable.
    pub fn plant_mut(&mut self) -> &mut MujocoPlant {
        &mut self.plant
    }

    /// The MPC.
    pub fn mpc(&self) -> &RecedingHorizonMpc {
        &self.mpc
    }

    /// The MPC, mutable.
    pub fn mpc_mut(&mut self) -> &mut RecedingHorizonMpc {
        &mut self.mpc
    }

    /// The low level.
    pub fn low_level_mut(&mut self) -> &mut LowLevel {
        &mut self.low
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The last policy the MPC computed (after [`Self::run`]): that of the solver's current
    /// iterate and initial state.
    pub fn last_policy(&self) -> Option<&Policy> {
        self.last_policy.as_ref()
    }

    /// The memory node, when one is in the loop.
    pub fn memory(&self) -> Option<&MemoryInLoop> {
        self.memory.as_ref()
    }

    /// Runs the loop. The record is returned whatever happens; the error, if any, says why the
    /// run stopped early (a diverged simulation, a diverged MPC).
    pub fn run(&mut self) -> (Record, Option<ControlError>) {
        let mut rec = Record { nx: self.scenario.model.nq + self.scenario.model.nv, nu: self.plant.nu(), dt: self.plant.timestep(), ..Record::default() };
        if self.scenario.walking.is_some() {
            rec.walk = Some(WalkRecord::default());
        }
        rec.notes.append(&mut self.notes.clone());
        let outcome = self.run_inner(&mut rec);
        if let Some(m) = &mut self.memory {
            m.shutdown();
        }
        (rec, outcome.err())
    }

    fn run_inner(&mut self, rec: &mut Record) -> Result<()> {
        let concurrent = self.concurrent_plant();
        let Self { scenario, options, plant, mpc, low, memory, last_policy, .. } = self;
        let scenario: &Scenario = scenario;
        let options: &LoopOptions = options;
        let dt = plant.timestep();
        let steps = (options.duration / dt).round() as usize;
        let x_init = scenario.x0.clone();
        plant.set_state(x_init.as_slice())?;
        let has_target = mpc.target().is_some();
        let motion = scenario.motion;
        if has_target {
            mpc.set_target(motion.at(0.0))?;
        }
        let t_init = Instant::now();
        if let Some(p) = scenario.walking.as_ref().and_then(|w| w.memory.as_ref()) {
            let d = mpc.offer_initial(x_init.as_slice(), &p.xs, &p.us)?;
            rec.initial_memory = Some(InitialMemory {
                neighbour: p.neighbour,
                distance: p.distance,
                memory_cost: d.memory_cost,
                static_cost: d.current_cost,
                accepted: d.accepted,
            });
        }
        let st = mpc.initial_solve(x_init.as_slice(), options.initial_iters)?;
        rec.initial_solve_s = t_init.elapsed().as_secs_f64();
        rec.initial_iterations = st.iterations;
        rec.initial_cost = st.cost;
        let mut policy = mpc.empty_policy();
        mpc.write_policy(0, 0.0, &mut policy);
        if has_target && motion.is_moving() {
            let kr = mpc.solver_mut().target_sensitivity(crate::mpc::HAND_COST)?;
            policy.kr = Some(kr);
        }
        rec.cycles.push(CycleRow {
            cycle: 0,
            t: 0.0,
            delay_ticks: 0,
            cycle_ms: f64::NAN,
            cost: st.cost,
            iterations: st.iterations,
            stop: st.stop,
            ffeas: st.ffeas,
            step: st.step,
            target: mpc.target(),
            memory_event: None,
        });
        let mut next = mpc.empty_policy();
        let mut side = PlantSide::new(scenario, options, plant, low, steps, has_target)?;
        let period_ticks = (options.mpc_period / dt).round() as usize;
        let ocp_dt = scenario.ocp.dt;
        let walk_feet: Option<[String; 2]> = scenario.walking.as_ref().map(|w| w.feet.clone());
        log_walk_cycle(mpc, walk_feet.as_ref(), rec.walk.as_mut());
        rec.t.reserve(steps);
        rec.x.reserve(steps * rec.nx);
        rec.tau.reserve(steps * rec.nu);
        let mut x = vec![0.0; rec.nx];
        let mut cycle = 1usize;
        let mut next_progress = 1.0;
        let wall0 = Instant::now();
        let mut body = || -> Result<()> {
            while side.k < steps {
                let t = side.k as f64 * dt;
                side.plant.state_into(&mut x);
                let target = has_target.then(|| motion.at(t));
                if let Some(tr) = options.release_at {
                    if t >= tr {
                        mpc.release_step()?;
                    }
                }
                let c0 = Instant::now();
                if let (Some(m), Some(r)) = (memory.as_mut(), target) {
                    m.maybe_ask(t, r, &x);
                }
                if let Some(r) = target {
                    mpc.set_target(r)?;
                }
                mpc.prepare_at(&x, t)?;
                let mut event_index = None;
                if let Some(m) = memory.as_mut() {
                    if let Some(a) = m.poll(t) {
                        let mut ev =
                            MemoryEvent { t_ask: a.t_ask, t_arrive: a.t_arrive, wall_ms: a.wall_s * 1e3, cycle, theta: a.theta, ..MemoryEvent::default() };
                        match a.result {
                            Ok(mut p) => {
                                ev.neighbour = Some(p.neighbour);
                                ev.distance = Some(p.distance);
                                ev.refined_cost = Some(p.refined_cost);
                                shift_proposal(&mut p, ((t - a.t_ask) / ocp_dt + 1e-9).floor().max(0.0) as usize);
                                match mpc.offer(&p.xs, &p.us) {
                                    Ok(d) => {
                                        ev.memory_cost = Some(d.memory_cost);
                                        ev.current_cost = Some(d.current_cost);
                                        ev.accepted = d.accepted;
                                    }
                                    Err(e) => ev.error = Some(e.to_string()),
                                }
                            }
                            Err(e) => ev.error = Some(e),
                        }
                        event_index = Some(rec.memory.len());
                        rec.memory.push(ev);
                    }
                }
                // The previous policy runs while the MPC computes: on another thread, paced by
                // the wall clock (it never runs ahead of what the measured latency will allow),
                // or after the solve; the two give the same simulation for the same latencies.
                let latency = options.latency;
                let (solved, delay, cycle_s) = if concurrent {
                    let limit = AtomicUsize::new(match latency {
                        Latency::Measured => usize::MAX,
                        l => l.ticks(0.0, dt),
                    });
                    let (solved, ran) = std::thread::scope(|s| {
                        let h = s.spawn(|| side.run_paced(&policy, rec, c0, &limit));
                        let solved = mpc.solve_into(cycle, t, &mut next);
                        let l = c0.elapsed().as_secs_f64();
                        limit.store(latency.ticks(l, dt), Ordering::Release);
                        (solved.map(|st| (st, l)), h.join().unwrap_or_else(|_| Err(ControlError::Plant("the plant thread panicked".into()))))
                    });
                    ran?;
                    let (st, l) = solved?;
                    (st, latency.ticks(l, dt), l)
                } else {
                    let st = mpc.solve_into(cycle, t, &mut next)?;
                    let l = c0.elapsed().as_secs_f64();
                    let d = latency.ticks(l, dt);
                    side.run_ticks(&policy, rec, d)?;
                    (st, d, l)
                };
                rec.cycles.push(CycleRow {
                    cycle,
                    t,
                    delay_ticks: delay,
                    cycle_ms: cycle_s * 1e3,
                    cost: solved.cost,
                    iterations: solved.iterations,
                    stop: solved.stop,
                    ffeas: solved.ffeas,
                    step: solved.step,
                    target: mpc.target(),
                    memory_event: event_index,
                });
                log_walk_cycle(mpc, walk_feet.as_ref(), rec.walk.as_mut());
                std::mem::swap(&mut policy, &mut next);
                // then the new one, until the next cycle starts (at least one step per cycle)
                let after = period_ticks.saturating_sub(delay).max(usize::from(delay == 0));
                side.run_ticks(&policy, rec, after)?;
                cycle += 1;
                if options.progress && side.k as f64 * dt >= next_progress {
                    let done = side.k as f64 * dt;
                    let n = rec.cycles.len().saturating_sub(1).max(1);
                    let mean_ms: f64 = rec.cycles.iter().skip(1).map(|c| c.cycle_ms).sum::<f64>() / n as f64;
                    eprintln!(
                        "  t = {done:5.2} / {:.2} s   wall {:6.2} s   MPC {:6.1} Hz   cycles {}",
                        options.duration,
                        wall0.elapsed().as_secs_f64(),
                        1e3 / mean_ms,
                        rec.cycles.len() - 1
                    );
                    next_progress += 1.0;
                }
            }
            Ok(())
        };
        let result = body();
        rec.wall_s = wall0.elapsed().as_secs_f64();
        *last_policy = Some(policy);
        result
    }

    /// Whether the plant steps on its own thread while the MPC solves (off by default: on this
    /// 2-core machine a second busy thread slows the MPC by more than the plant costs).
    fn concurrent_plant(&self) -> bool {
        self.options.plant_thread.unwrap_or(false) && std::thread::available_parallelism().map_or(1, |n| n.get()) > 1
    }

    /// The summary of a record.
    pub fn summary(&self, rec: &Record, error: Option<&ControlError>) -> Summary {
        summarize(&self.scenario, &self.options, self.threads, self.memory.as_ref(), rec, error)
    }
}

/// The plant, its low level and what is measured at every step: what runs at the plant rate,
/// on the loop's thread or beside the MPC.
struct PlantSide<'a> {
    plant: &'a mut MujocoPlant,
    low: &'a mut LowLevel,
    x: Vec<f64>,
    tau: Vec<f64>,
    k: usize,
    steps: usize,
    dt: f64,
    motion: crate::scenario::TargetMotion,
    has_target: bool,
    pushes: Vec<(Push, i32)>,
    hand_body: Option<i32>,
    elbow_body: Option<i32>,
    walking: Option<&'a crate::scenario::Walking>,
    probe: Option<WalkProbe>,
    pole: Option<Pole>,
    capsule_radius: f64,
    soles: Vec<i32>,
    sole0: Vec<[f64; 3]>,
    slip: f64,
}

impl<'a> PlantSide<'a> {
    /// The plant side of a run of `scenario`.
    fn new(scenario: &'a Scenario, options: &LoopOptions, plant: &'a mut MujocoPlant, low: &'a mut LowLevel, steps: usize, has_target: bool) -> Result<Self> {
        let model = scenario.model.clone();
        let hand_body = match &scenario.hand_frame {
            Some(f) => Some(plant.body_id(f)?),
            None => None,
        };
        let probe = match &scenario.walking {
            Some(w) => Some(WalkProbe::new(plant, w)?),
            None => None,
        };
        let elbow_body = match &scenario.elbow_frame {
            Some(f) => Some(plant.body_id(f)?),
            None => None,
        };
        let soles: Vec<i32> = if model.has_free_flyer() { scenario.plant.soles.iter().map(|s| plant.body_id(s)).collect::<Result<_>>()? } else { Vec::new() };
        let sole0 = soles.iter().map(|&b| plant.body_position(b)).collect();
        let base = plant.base_body();
        let pushes = options
            .pushes
            .iter()
            .map(|p| {
                Ok((
                    p.clone(),
                    match &p.body {
                        Some(b) => plant.body_id(b)?,
                        None => base,
                    },
                ))
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            x: vec![0.0; model.nq + model.nv],
            tau: vec![0.0; plant.nu()],
            dt: plant.timestep(),
            plant,
            low,
            k: 0,
            steps,
            motion: scenario.motion,
            has_target,
            pushes,
            hand_body,
            elbow_body,
            walking: scenario.walking.as_ref(),
            probe,
            pole: scenario.pole(),
            capsule_radius: scenario.capsule_radius,
            soles,
            sole0,
            slip: 0.0,
        })
    }

    /// One plant step under `policy`, measured and logged.
    fn tick(&mut self, policy: &Policy, rec: &mut Record) -> Result<()> {
        let t = self.k as f64 * self.dt;
        self.plant.state_into(&mut self.x);
        let target = self.has_target.then(|| self.motion.at(t));
        for (p, b) in &self.pushes {
            let on = t + 1e-12 >= p.t && t < p.t + p.duration - 1e-12;
            self.plant.set_external_wrench_id(*b, if on { p.force } else { [0.0; 3] }, [0.0; 3]);
        }
        let l0 = Instant::now();
        let clipped = self.low.command(policy, &self.x, target, &mut self.tau);
        let p0 = Instant::now();
        rec.lowlevel_s += (p0 - l0).as_secs_f64();
        let stepped = self.plant.step(&self.tau, 1);
        rec.plant_s += p0.elapsed().as_secs_f64();
        // the kinematics and contacts after a step are those of the state before it
        rec.t.push(t);
        rec.policy_cycle.push(policy.cycle as u64);
        rec.x.extend_from_slice(&self.x);
        rec.tau.extend_from_slice(&self.tau);
        rec.target.push(target);
        rec.clipped.push(clipped);
        if let Err(e) = stepped {
            rec.hand.push([f64::NAN; 3]);
            rec.body_floor.push(0);
            rec.pole_contacts.push(0);
            rec.clearance.push(None);
            rec.foot_slip.push(self.slip);
            return Err(e);
        }
        let hand = self.hand_body.map_or([f64::NAN; 3], |b| self.plant.body_position(b));
        rec.hand.push(hand);
        if let (Some(p), Some(w), Some(wr)) = (self.probe.as_mut(), self.walking, rec.walk.as_mut()) {
            p.measure(self.plant, w, t, wr);
        }
        let c = self.plant.contacts();
        rec.body_floor.push(c.body_floor as u64);
        rec.pole_contacts.push(c.robot_pole as u64);
        rec.clearance.push(match (self.elbow_body, &self.pole) {
            (Some(e), Some(p)) => Some(clearance(self.plant.body_position(e), hand, self.capsule_radius, p)),
            _ => None,
        });
        for (b, s0) in self.soles.iter().zip(&self.sole0) {
            let p = self.plant.body_position(*b);
            self.slip = self.slip.max(((p[0] - s0[0]).powi(2) + (p[1] - s0[1]).powi(2)).sqrt());
        }
        rec.foot_slip.push(self.slip);
        self.k += 1;
        Ok(())
    }

    /// `n` steps (fewer at the end of the run).
    fn run_ticks(&mut self, policy: &Policy, rec: &mut Record, n: usize) -> Result<()> {
        for _ in 0..n {
            if self.k >= self.steps {
                break;
            }
            self.tick(policy, rec)?;
        }
        Ok(())
    }

    /// Steps under `policy` while the MPC solves, until `limit` steps: the `j`-th step only once
    /// `(j + 1) dt` of wall time has passed since `start` while the limit is unknown
    /// (`usize::MAX`), so that the count never exceeds `ceil(L / dt)` for the latency `L` to come;
    /// then straight to the limit.
    fn run_paced(&mut self, policy: &Policy, rec: &mut Record, start: Instant, limit: &AtomicUsize) -> Result<usize> {
        let mut j = 0usize;
        loop {
            let lim = limit.load(Ordering::Acquire);
            if j >= lim || self.k >= self.steps {
                return Ok(j);
            }
            if lim == usize::MAX {
                let due = std::time::Duration::from_secs_f64((j + 1) as f64 * self.dt);
                let el = start.elapsed();
                if el < due {
                    let wait = due - el;
                    if wait > std::time::Duration::from_micros(60) {
                        std::thread::sleep(wait - std::time::Duration::from_micros(50));
                    } else {
                        std::hint::spin_loop();
                    }
                    continue;
                }
            }
            self.tick(policy, rec)?;
            j += 1;
        }
    }
}

/// A walking run's per-cycle figures: the normal forces the MPC's iterate predicts at knot 0 and
/// the timeline knot of its knot 0.
fn log_walk_cycle(mpc: &RecedingHorizonMpc, feet: Option<&[String; 2]>, walk: Option<&mut WalkRecord>) {
    if let (Some(feet), Some(w)) = (feet, walk) {
        let mut predicted = [None; 2];
        mpc.predicted_forces(feet, &mut predicted);
        w.predicted_fz.push(predicted.map(|f| f.map_or(f64::NAN, |w| w[2])));
        w.first_knot.push(mpc.first_knot().unwrap_or(0) as u64);
    }
}

/// The summary of a run (see [`Summary`]).
pub fn summarize(scenario: &Scenario, o: &LoopOptions, threads: usize, memory: Option<&MemoryInLoop>, rec: &Record, error: Option<&ControlError>) -> Summary {
    let n = rec.t.len();
    let nx = rec.nx;
    let nu = rec.nu;
    let ff = scenario.model.has_free_flyer();
    let simulated = n as f64 * rec.dt;
    // torque oscillation: RMS of |tau_k - tau_{k-1}|
    let mut osc = 0.0;
    for k in 1..n {
        let d: f64 = (0..nu).map(|i| (rec.tau[k * nu + i] - rec.tau[(k - 1) * nu + i]).powi(2)).sum();
        osc += d;
    }
    let torque_oscillation = if n > 1 { (osc / (n - 1) as f64).sqrt() } else { f64::NAN };
    let errs: Vec<f64> =
        (0..n).filter_map(|k| rec.target[k].map(|r| ((0..3).map(|i| (rec.hand[k][i] - r[i]).powi(2)).sum::<f64>()).sqrt())).filter(|e| e.is_finite()).collect();
    let rms = |v: &[f64]| if v.is_empty() { None } else { Some((v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()) };
    let last = (1.0 / rec.dt).round() as usize;
    let (base_drop, fell_drop) = if ff && n > 0 {
        let z0 = rec.x[2];
        let drop = (0..n).map(|k| z0 - rec.x[k * nx + 2]).fold(0.0, f64::max);
        (Some(drop), drop > 0.2)
    } else {
        (None, false)
    };
    let touched = rec.body_floor.iter().any(|&c| c > 0);
    let cycle_ms: Vec<f64> = rec.cycles.iter().skip(1).map(|c| c.cycle_ms).collect();
    let mean_ms = if cycle_ms.is_empty() { f64::NAN } else { cycle_ms.iter().sum::<f64>() / cycle_ms.len() as f64 };
    let mpc_s: f64 = cycle_ms.iter().sum::<f64>() * 1e-3;
    let is_avoid = scenario.options.kind == ScenarioKind::Avoid;
    let stuck = if is_avoid {
        scenario.pole().map(|p| {
            let s = (0..n)
                .filter(|&k| {
                    rec.target[k].is_some_and(|r| {
                        let (ty, hy) = (r[1] - p.y, rec.hand[k][1] - p.y);
                        ty * hy < 0.0 && ty.abs() > o.stuck_margin
                    })
                })
                .count();
            s as f64 / n.max(1) as f64
        })
    } else {
        None
    };
    let min_clear = rec.clearance.iter().flatten().copied().fold(None, |m: Option<f64>, c| Some(m.map_or(c, |m| m.min(c))));
    let mem_lat: Vec<f64> = rec.memory.iter().filter(|e| e.error.is_none()).map(|e| e.wall_ms).collect();
    let has_memory = o.memory.is_some();
    Summary {
        scenario: scenario.options.kind.name().into(),
        model: scenario.options.preset.name().into(),
        feedback: o.feedback.name().into(),
        latency: o.latency.to_string(),
        duration_s: o.duration,
        simulated_s: simulated,
        completed: error.is_none() && (simulated - o.duration).abs() < rec.dt,
        error: error.map(|e| e.to_string()),
        fell: fell_drop || touched,
        base_drop_m: base_drop,
        // a walk's feet move: its slip is the walking summary's max_foot_slip_m
        foot_slip_m: if ff && scenario.walking.is_none() { rec.foot_slip.last().copied() } else { None },
        hand_rms_error_m: rms(&errs),
        hand_rms_error_last_s_m: rms(&errs[errs.len().saturating_sub(last)..]),
        hand_final_error_m: errs.last().copied(),
        torque_oscillation,
        torque_clipped_fraction: rec.clipped.iter().filter(|&&c| c).count() as f64 / n.max(1) as f64,
        mpc_cycles: cycle_ms.len(),
        mpc_rate_hz: 1e3 / mean_ms,
        solve_ms_p50: percentile(&cycle_ms, 50.0),
        solve_ms_p99: percentile(&cycle_ms, 99.0),
        solve_ms_max: cycle_ms.iter().copied().fold(f64::NAN, f64::max),
        real_time_factor: simulated / rec.wall_s,
        wall_s: rec.wall_s,
        plant_share: rec.plant_s / rec.wall_s,
        plant_ms_per_step: 1e3 * rec.plant_s / n.max(1) as f64,
        mpc_share: mpc_s / rec.wall_s,
        mpc_threads: threads,
        iters: o.iters,
        plant_dt: rec.dt,
        pole: scenario.pole().map(|p| [p.x, p.y, p.radius]),
        initial_solve_s: rec.initial_solve_s,
        stuck_fraction: stuck,
        min_clearance_m: if is_avoid { min_clear } else { None },
        arm_pole_contacts: is_avoid.then(|| rec.pole_contacts.iter().filter(|&&c| c > 0).count() as u64),
        memory_queries: has_memory.then(|| memory.map_or(0, |m| m.queries)),
        memory_answers: has_memory.then_some(rec.memory.len()),
        memory_accepted: has_memory.then(|| rec.memory.iter().filter(|e| e.accepted).count()),
        memory_errors: has_memory.then(|| rec.memory.iter().filter(|e| e.error.is_some()).count()),
        memory_skipped: has_memory.then(|| memory.map_or(0, |m| m.skipped)),
        memory_latency_ms_p50: (!mem_lat.is_empty()).then(|| percentile(&mem_lat, 50.0)),
        memory: memory.map(|m| m.description.clone()),
        initial_iterations: rec.initial_iterations,
        initial_cost: rec.initial_cost,
        initial_memory: rec.initial_memory,
        walk: match (&scenario.walking, &rec.walk) {
            (Some(w), Some(wr)) => {
                let c = memmo_mpc::ocp::ContactCostParams::default();
                Some(summarize_walk(w, wr, scenario.model.total_mass() * scenario.model.gravity.linear.norm(), c.mu, [c.half_length, c.half_width], rec.dt))
            }
            _ => None,
        },
        notes: rec.notes.clone(),
    }
}

fn vector_column(values: &[f64], width: usize, rows: usize) -> Column {
    Column::Vector { width, values: values.to_vec(), valid: vec![true; rows] }
}

fn opt3_column(v: &[Option<[f64; 3]>]) -> Column {
    let mut values = Vec::with_capacity(3 * v.len());
    let mut valid = Vec::with_capacity(v.len());
    for r in v {
        values.extend_from_slice(&r.unwrap_or([0.0; 3]));
        valid.push(r.is_some());
    }
    Column::Vector { width: 3, values, valid }
}

/// Writes `log.parquet` (per plant step), `cycles.parquet` (per MPC cycle), `memory.parquet`
/// (per memory answer) and `summary.json` into `dir`.
pub fn write_run(dir: &Path, rec: &Record, summary: &Summary, model: &memmo_dynamics::Model) -> Result<()> {
    let io = |e: std::io::Error| ControlError::Io { path: dir.display().to_string(), reason: e.to_string() };
    std::fs::create_dir_all(dir).map_err(io)?;
    let n = rec.t.len();
    let nq = model.nq;
    let nv = model.nv;
    let mut q = Vec::with_capacity(n * nq);
    let mut v = Vec::with_capacity(n * nv);
    for k in 0..n {
        q.extend_from_slice(&rec.x[k * rec.nx..k * rec.nx + nq]);
        v.extend_from_slice(&rec.x[k * rec.nx + nq..(k + 1) * rec.nx]);
    }
    // per plant step, with the figures of the policy in force and of the memory decisions
    // cycles are recorded in order from 0, so cycle c is row c
    let cycle_of = |c: u64| rec.cycles.get(c as usize).filter(|r| r.cycle as u64 == c);
    let mut mpc_cost = Vec::with_capacity(n);
    let mut solve_ms = Vec::with_capacity(n);
    let mut mem_cost = vec![None; n];
    let mut cur_cost = vec![None; n];
    let mut accepted = vec![None; n];
    let mut last: Option<&CycleRow> = None;
    for &c in &rec.policy_cycle {
        if last.is_none_or(|r| r.cycle as u64 != c) {
            last = cycle_of(c);
        }
        mpc_cost.push(last.map(|r| r.cost));
        solve_ms.push(last.map(|r| r.cycle_ms).filter(|x| x.is_finite()));
    }
    for e in &rec.memory {
        // the decision is marked at the first plant step measured after it
        let k = rec.t.partition_point(|&t| t < e.t_arrive - 1e-12).min(n.saturating_sub(1));
        if n > 0 {
            mem_cost[k] = e.memory_cost;
            cur_cost[k] = e.current_cost;
            accepted[k] = Some(e.accepted);
        }
    }
    let mut steps = Table::default();
    steps.push("t", Column::F64(rec.t.iter().map(|&t| Some(t)).collect()));
    steps.push("cycle", Column::U64(rec.policy_cycle.clone()));
    steps.push("q", vector_column(&q, nq, n));
    steps.push("v", vector_column(&v, nv, n));
    steps.push("tau", vector_column(&rec.tau, rec.nu, n));
    steps.push("target", opt3_column(&rec.target));
    steps.push("hand", opt3_column(&rec.hand.iter().map(|h| Some(*h)).collect::<Vec<_>>()));
    steps.push("clipped", Column::Bool(rec.clipped.iter().map(|&c| Some(c)).collect()));
    steps.push("body_floor_contacts", Column::U64(rec.body_floor.clone()));
    steps.push("pole_contacts", Column::U64(rec.pole_contacts.clone()));
    steps.push("clearance", Column::F64(rec.clearance.clone()));
    steps.push("foot_slip", Column::F64(rec.foot_slip.iter().map(|&s| Some(s)).collect()));
    steps.push("mpc_cost", Column::F64(mpc_cost));
    steps.push("solve_ms", Column::F64(solve_ms));
    steps.push("memory_cost", Column::F64(mem_cost));
    steps.push("current_cost", Column::F64(cur_cost));
    steps.push("accepted", Column::Bool(accepted));
    if let Some(w) = &rec.walk {
        // a step that diverged has no walking measurement: its row is null
        let col = |mut values: Vec<f64>, width: usize| {
            let m = values.len() / width;
            values.resize(width * n, f64::NAN);
            Column::Vector { width, values, valid: (0..n).map(|k| k < m).collect() }
        };
        let flat6 = |v: &[[f64; 6]]| v.iter().take(n).flatten().copied().collect::<Vec<f64>>();
        steps.push("com", col(w.com.iter().take(n).flatten().copied().collect(), 3));
        steps.push("feet", col(flat6(&w.feet), 6));
        steps.push("feet_yaw", col(w.yaw.iter().take(n).flatten().copied().collect(), 2));
        steps.push("feet_force", col(flat6(&w.force), 6));
        steps.push("feet_cop", col(flat6(&w.cop), 6));
        steps.push("feet_reference", col(flat6(&w.reference), 6));
        steps.push("planned_contacts", col(w.planned.iter().take(n).flat_map(|c| c.map(|b| if b { 1.0 } else { 0.0 })).collect(), 2));
    }
    let meta = vec![
        ("memmo_run".to_string(), serde_json::to_string(summary).unwrap_or_default()),
        ("joint_names".to_string(), serde_json::to_string(&model.names[1..]).unwrap_or_default()),
    ];
    steps.write(&dir.join("log.parquet"), &meta)?;
    let c = &rec.cycles;
    let mut cycles = Table::default();
    cycles.push("cycle", Column::U64(c.iter().map(|r| r.cycle as u64).collect()));
    cycles.push("t", Column::F64(c.iter().map(|r| Some(r.t)).collect()));
    cycles.push("delay_ticks", Column::U64(c.iter().map(|r| r.delay_ticks as u64).collect()));
    cycles.push("cycle_ms", Column::F64(c.iter().map(|r| Some(r.cycle_ms).filter(|x| x.is_finite())).collect()));
    cycles.push("cost", Column::F64(c.iter().map(|r| Some(r.cost)).collect()));
    cycles.push("iterations", Column::U64(c.iter().map(|r| r.iterations as u64).collect()));
    cycles.push("stop", Column::F64(c.iter().map(|r| Some(r.stop)).collect()));
    cycles.push("ffeas", Column::F64(c.iter().map(|r| Some(r.ffeas)).collect()));
    cycles.push("step", Column::F64(c.iter().map(|r| Some(r.step)).collect()));
    cycles.push("target", opt3_column(&c.iter().map(|r| r.target).collect::<Vec<_>>()));
    cycles.push("memory_event", Column::F64(c.iter().map(|r| r.memory_event.map(|i| i as f64)).collect()));
    if let Some(w) = &rec.walk {
        let m = w.predicted_fz.len().min(c.len());
        let mut fz: Vec<f64> = w.predicted_fz[..m].iter().flatten().copied().collect();
        let mut knots: Vec<u64> = w.first_knot[..m].to_vec();
        fz.resize(2 * c.len(), f64::NAN);
        knots.resize(c.len(), 0);
        cycles.push("predicted_fz", vector_column(&fz, 2, c.len()));
        cycles.push("first_knot", Column::U64(knots));
    }
    cycles.write(&dir.join("cycles.parquet"), &meta)?;
    let m = &rec.memory;
    let mut mem = Table::default();
    mem.push("t_ask", Column::F64(m.iter().map(|e| Some(e.t_ask)).collect()));
    mem.push("t_arrive", Column::F64(m.iter().map(|e| Some(e.t_arrive)).collect()));
    mem.push("wall_ms", Column::F64(m.iter().map(|e| Some(e.wall_ms)).collect()));
    mem.push("cycle", Column::U64(m.iter().map(|e| e.cycle as u64).collect()));
    let key_dim = m.first().map_or(0, |e| e.theta.len());
    if key_dim > 0 && m.iter().all(|e| e.theta.len() == key_dim) {
        let keys: Vec<f64> = m.iter().flat_map(|e| e.theta.iter().copied()).collect();
        mem.push("theta", vector_column(&keys, key_dim, m.len()));
    }
    mem.push("neighbour", Column::F64(m.iter().map(|e| e.neighbour.map(|x| x as f64)).collect()));
    mem.push("distance", Column::F64(m.iter().map(|e| e.distance).collect()));
    mem.push("refined_cost", Column::F64(m.iter().map(|e| e.refined_cost).collect()));
    mem.push("memory_cost", Column::F64(m.iter().map(|e| e.memory_cost).collect()));
    mem.push("current_cost", Column::F64(m.iter().map(|e| e.current_cost).collect()));
    mem.push("accepted", Column::Bool(m.iter().map(|e| Some(e.accepted)).collect()));
    mem.push("error", Column::Str(m.iter().map(|e| e.error.clone()).collect()));
    mem.write(&dir.join("memory.parquet"), &meta)?;
    let json = serde_json::to_string_pretty(summary).map_err(|e| ControlError::Io { path: "summary.json".into(), reason: e.to_string() })?;
    let tmp = dir.join("summary.json.partial");
    std::fs::write(&tmp, json + "\n").map_err(io)?;
    std::fs::rename(&tmp, dir.join("summary.json")).map_err(io)?;
    Ok(())
}
