//! The memory of motion in the loop (thesis Alg. 3, Fig. 7.2): a node beside the MPC that is
//! asked, at a fixed period of simulated time (10 Hz by default), for a warm start for the
//! measured state and the current target, and whose answer reaches the MPC after the query's own
//! latency (measured, or fixed for deterministic runs).
//!
//! The node is a thread that owns the memory (in process, [`memmo_memory::Memory`]) or a client
//! of a running `memory-server`; one query is in flight at a time, as the thesis' memory node
//! worked through its queries one by one. An answer that arrives is offered to the MPC, which
//! takes it when its cost under the current OCP is lower than its own shifted solution's; the
//! proposal is first shifted by the knots that elapsed since it was asked for. A failing or
//! unreachable memory is reported and the loop goes on without it.

use crate::error::{ControlError, Result};
use crate::latency::Latency;
use memmo_datasets::LibraryMeta;
use memmo_dynamics::Model;
use memmo_memory::{Memory, MemoryOptions, OcpSpec, Query};
use memmo_memory_server::client::{BlockingMemoryClient, RemoteQuery};
use nalgebra::DVector;
use std::path::PathBuf;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Where the memory lives.
#[derive(Clone, Debug, PartialEq)]
pub enum MemorySource {
    /// A library file, loaded in process.
    Library(PathBuf),
    /// A running `memory-server` at `host:port`.
    Server(String),
}

/// How the memory is used in the loop.
#[derive(Clone, Debug)]
pub struct MemoryLoopOptions {
    /// The memory.
    pub source: MemorySource,
    /// Period of the queries in simulated time (0.1 s: the thesis' 10 Hz node).
    pub period: f64,
    /// Latency of an answer (measured by default).
    pub latency: Latency,
    /// Neighbours refined per query.
    pub k: usize,
    /// FDDP iterations of the refinement (2, the thesis').
    pub refine_iters: usize,
    /// Threads of an in-process refinement.
    pub threads: usize,
    /// Deadline of a remote query.
    pub timeout: Duration,
}

impl MemoryLoopOptions {
    /// The thesis' settings for a source.
    pub fn new(source: MemorySource) -> Self {
        Self { source, period: 0.1, latency: Latency::Measured, k: 1, refine_iters: 2, threads: 1, timeout: Duration::from_secs(2) }
    }
}

/// A warm start proposed by the memory.
#[derive(Clone, Debug)]
pub struct Proposal {
    /// States (T + 1).
    pub xs: Vec<DVector<f64>>,
    /// Controls (T).
    pub us: Vec<DVector<f64>>,
    /// Its cost under the memory's own OCP (the library's).
    pub refined_cost: f64,
    /// Winning neighbour's task id.
    pub neighbour: u64,
    /// Its key distance.
    pub distance: f64,
}

/// An answer of the memory node.
#[derive(Debug)]
pub struct Answer {
    /// Simulated time of the question.
    pub t_ask: f64,
    /// Wall time the query took.
    pub wall_s: f64,
    /// Simulated time at which the answer applies (`t_ask` + latency).
    pub t_arrive: f64,
    /// The task key asked (task frame: the target, then the pole for a library over a pole
    /// range).
    pub theta: Vec<f64>,
    /// The proposal, or why there is none.
    pub result: std::result::Result<Proposal, String>,
}

struct Request {
    t_ask: f64,
    theta: Vec<f64>,
    x0: Vec<f64>,
}

struct Reply {
    t_ask: f64,
    theta: Vec<f64>,
    wall_s: f64,
    result: std::result::Result<Proposal, String>,
}

enum Backend {
    Local(Arc<Memory>),
    Remote(Box<BlockingMemoryClient>),
}

impl Backend {
    fn query(&self, o: &MemoryLoopOptions, r: &Request) -> std::result::Result<Proposal, String> {
        match self {
            Backend::Local(m) => {
                let q = Query { target: r.theta.clone(), x0: Some(r.x0.clone()), k: o.k, refine_iters: o.refine_iters };
                let a = m.query(&q).map_err(|e| e.to_string())?;
                Ok(Proposal { xs: a.refined.xs, us: a.refined.us, refined_cost: a.refined.cost, neighbour: a.neighbour, distance: a.distance })
            }
            Backend::Remote(c) => {
                let mut q = RemoteQuery::new(&r.theta);
                q.x0 = Some(r.x0.clone());
                q.k = o.k;
                q.refine_iters = o.refine_iters;
                q.deadline = Some(o.timeout);
                let a = c.query(&q).map_err(|e| format!("memory server: {e}"))?;
                Ok(Proposal { xs: a.xs_vectors(), us: a.us_vectors(), refined_cost: a.cost, neighbour: a.neighbour, distance: a.distance })
            }
        }
    }
}

/// The memory node and the loop's view of it.
pub struct MemoryInLoop {
    options: MemoryLoopOptions,
    spec: OcpSpec,
    /// The scenario's pole axis (task frame) appended to every key, when the library's task
    /// keys carry the pole (a library over a pole range).
    key_pole: Option<[f64; 2]>,
    tx: Option<Sender<Request>>,
    rx: Receiver<Reply>,
    worker: Option<JoinHandle<()>>,
    in_flight: Option<(f64, Instant)>,
    arrived: Option<Reply>,
    next_ask: f64,
    /// Queries sent.
    pub queries: usize,
    /// Queries not sent because the previous one was still in flight.
    pub skipped: usize,
    /// Queries that failed.
    pub errors: usize,
    /// A description of the memory (library path or server address, trajectories).
    pub description: String,
}

impl std::fmt::Debug for MemoryInLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MemoryInLoop").field("source", &self.options.source).field("queries", &self.queries).finish()
    }
}

/// A library's metadata rebuilt from a server's `Info` (the JSON its `meta_json` carries).
fn meta_from_json(text: &str) -> std::result::Result<LibraryMeta, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("the server's library metadata is not JSON: {e}"))?;
    let s = |k: &str| v.get(k).and_then(|x| x.as_str()).unwrap_or_default().to_string();
    let n = |k: &str| v.get(k).and_then(|x| x.as_u64()).map(|x| x as usize).ok_or_else(|| format!("the server's library metadata has no '{k}'"));
    let mut m = LibraryMeta::new(s("model"), n("nx")?, n("nu")?, n("theta_dim")?);
    m.model_hash = s("model_hash");
    m.ocp = s("ocp");
    m.ocp_params = v.get("ocp_params").cloned().unwrap_or_default();
    m.dt = v.get("dt").and_then(|x| x.as_f64()).ok_or("the server's library metadata has no 'dt'")?;
    m.horizon = n("T")?;
    m.obstacle = v.get("obstacle").cloned().unwrap_or_default();
    Ok(m)
}

impl MemoryInLoop {
    /// Opens the memory and checks that it serves this MPC: the same model (preset and
    /// fingerprint), the same pole (world frame, to 1 mm) and horizon. A server that cannot be
    /// reached is `Ok(None)` with the reason (the loop then runs without memory); a library file
    /// that does not fit is an error.
    pub fn open(
        options: MemoryLoopOptions,
        model: &Arc<Model>,
        preset: &str,
        pole_xy: Option<[f64; 2]>,
        horizon: usize,
    ) -> Result<std::result::Result<Self, String>> {
        if !(options.period.is_finite() && options.period > 0.0) {
            return Err(ControlError::InvalidArgument(format!("the memory period must be positive, got {}", options.period)));
        }
        let (backend, spec, description) = match &options.source {
            MemorySource::Library(path) => {
                let mo = MemoryOptions { model: Some(model.clone()), threads: options.threads, ..MemoryOptions::default() };
                let memory = Memory::open(path, &mo)?;
                if memory.meta().model != preset {
                    return Err(ControlError::InvalidArgument(format!("the library {} is for {}, the MPC runs {preset}", path.display(), memory.meta().model)));
                }
                let spec = memory.spec().clone();
                let d = format!("{} ({} trajectories)", path.display(), memory.len());
                (Backend::Local(Arc::new(memory)), spec, d)
            }
            MemorySource::Server(addr) => {
                let client = match BlockingMemoryClient::connect(addr) {
                    Ok(c) => c,
                    Err(e) => return Ok(Err(format!("the memory server at {addr} is unreachable ({e}); running without memory"))),
                };
                let info = match client.info() {
                    Ok(i) => i,
                    Err(e) => return Ok(Err(format!("the memory server at {addr} does not answer ({e}); running without memory"))),
                };
                let lib = info
                    .libraries
                    .iter()
                    .find(|l| l.name == info.default_library)
                    .ok_or_else(|| ControlError::InvalidArgument(format!("the memory server at {addr} serves no library")))?;
                let meta = meta_from_json(&lib.meta_json).map_err(ControlError::InvalidArgument)?;
                if meta.model != preset {
                    return Err(ControlError::InvalidArgument(format!(
                        "the memory server's library '{}' is for {}, the MPC runs {preset}",
                        lib.name, meta.model
                    )));
                }
                let spec = OcpSpec::from_meta(&meta, &lib.x0, Some(model.clone()), true, None)?;
                let d = format!("memory-server {addr}, library '{}' ({} trajectories)", lib.name, lib.trajectories);
                (Backend::Remote(Box::new(client)), spec, d)
            }
        };
        if spec.params.reach.horizon != horizon {
            return Err(ControlError::InvalidArgument(format!("the library's horizon is {} knots, the MPC's {horizon}", spec.params.reach.horizon)));
        }
        let key_pole = match (spec.pole_range, pole_xy) {
            (Some(r), Some([x, y])) => {
                // the key's pole is in the task frame, as the library's
                let t = spec.task_pole([x, y]);
                if !r.contains(t) {
                    return Err(ControlError::InvalidArgument(format!(
                        "the scenario's pole ({x:.3}, {y:.3}) (world; ({:.3}, {:.3}) in the task frame) is outside the library's pole range x {:?}, y {:?}",
                        t[0], t[1], r.x, r.y
                    )));
                }
                Some(t)
            }
            (Some(_), None) => return Err(ControlError::InvalidArgument("the library's task keys carry the pole, and this scenario has none".into())),
            _ => None,
        };
        if let (Some([x, y]), None) = (pole_xy, key_pole) {
            let p = &spec.params.pole;
            if (p.x - x).abs() > 1e-3 || (p.y - y).abs() > 1e-3 {
                return Err(ControlError::InvalidArgument(format!(
                    "the library was built for the pole at ({:.3}, {:.3}) (world), the scenario's pole is at ({x:.3}, {y:.3})",
                    p.x, p.y
                )));
            }
        }
        let (tx, rx_req) = channel::<Request>();
        let (tx_rep, rx) = channel::<Reply>();
        let o = options.clone();
        let worker = std::thread::Builder::new()
            .name("memmo-memory-node".into())
            .spawn(move || {
                for r in rx_req {
                    let t0 = Instant::now();
                    let result = backend.query(&o, &r);
                    if tx_rep.send(Reply { t_ask: r.t_ask, theta: r.theta, wall_s: t0.elapsed().as_secs_f64(), result }).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| ControlError::InvalidArgument(format!("cannot start the memory thread: {e}")))?;
        Ok(Ok(Self {
            options,
            spec,
            key_pole,
            tx: Some(tx),
            rx,
            worker: Some(worker),
            in_flight: None,
            arrived: None,
            next_ask: 0.0,
            queries: 0,
            skipped: 0,
            errors: 0,
            description,
        }))
    }

    /// The memory's refinement OCP (task frame, pole).
    pub fn spec(&self) -> &OcpSpec {
        &self.spec
    }

    /// Asks the memory for `target_world` at the measured state when a period has elapsed;
    /// returns whether a query was sent.
    pub fn maybe_ask(&mut self, t: f64, target_world: [f64; 3], x: &[f64]) -> bool {
        if t + 1e-12 < self.next_ask {
            return false;
        }
        while self.next_ask <= t + 1e-12 {
            self.next_ask += self.options.period;
        }
        if self.in_flight.is_some() || self.arrived.is_some() {
            self.skipped += 1;
            return false;
        }
        let mut theta = self.spec.theta_of_world(&target_world).to_vec();
        theta.extend(self.key_pole.iter().flatten());
        let Some(tx) = &self.tx else { return false };
        if tx.send(Request { t_ask: t, theta, x0: x.to_vec() }).is_err() {
            self.errors += 1;
            return false;
        }
        self.in_flight = Some((t, Instant::now()));
        self.queries += 1;
        true
    }

    /// The answer that has arrived by simulated time `t`, if any. With a fixed latency, or when
    /// the simulation runs ahead of the wall clock, this waits for the node so that an answer
    /// always applies at `t_ask + latency` of simulated time.
    pub fn poll(&mut self, t: f64) -> Option<Answer> {
        if let Some((t_ask, sent)) = self.in_flight {
            let lat_known = match self.options.latency {
                Latency::Fixed(s) => Some(s),
                Latency::None => Some(0.0),
                Latency::Measured => None,
            };
            let elapsed = sent.elapsed().as_secs_f64();
            // must the answer be in by now? (fixed: at t_ask + s; measured: if the simulation
            // has run past t_ask + the wall time so far, the answer is due whenever it comes)
            let due = match lat_known {
                Some(s) => t + 1e-12 >= t_ask + s,
                None => t + 1e-12 >= t_ask + elapsed,
            };
            let reply = if due {
                loop {
                    match self.rx.recv_timeout(Duration::from_secs(30)) {
                        Ok(r) => break Some(r),
                        Err(RecvTimeoutError::Timeout) => continue,
                        Err(RecvTimeoutError::Disconnected) => break None,
                    }
                }
            } else {
                self.rx.try_recv().ok()
            };
            if let Some(r) = reply {
                self.in_flight = None;
                self.arrived = Some(r);
            } else if due {
                self.in_flight = None;
                self.errors += 1;
            }
        }
        let r = self.arrived.as_ref()?;
        let lat = self.options.latency.seconds(r.wall_s);
        let t_arrive = r.t_ask + lat;
        if t + 1e-12 < t_arrive {
            return None;
        }
        let r = self.arrived.take()?;
        if r.result.is_err() {
            self.errors += 1;
        }
        Some(Answer { t_ask: r.t_ask, wall_s: r.wall_s, t_arrive, theta: r.theta, result: r.result })
    }

    /// Stops the node.
    pub fn shutdown(&mut self) {
        self.tx = None;
        if let Some(h) = self.worker.take() {
            let _ = h.join();
        }
    }
}

impl Drop for MemoryInLoop {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// A proposal shifted by `knots` (the time elapsed since it was asked for): `x[k] <- x[k +
/// knots]`, the last entries repeated.
pub fn shift_proposal(p: &mut Proposal, knots: usize) {
    if knots == 0 {
        return;
    }
    let tx = p.xs.len();
    let tu = p.us.len();
    for k in 0..tx {
        let src = (k + knots).min(tx - 1);
        if src != k {
            let v = p.xs[src].clone();
            p.xs[k] = v;
        }
    }
    for k in 0..tu {
        let src = (k + knots).min(tu - 1);
        if src != k {
            let v = p.us[src].clone();
            p.us[k] = v;
        }
    }
}
