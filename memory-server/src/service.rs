//! The gRPC handlers. Every request is validated on the async front end (cheap, so bad input
//! never takes a worker or a queue slot), then admitted to the bounded pool or refused at once.

use super::auth;
use super::metrics::{code_name, Metrics, Rejection};
use super::pool::SubmitError;
use super::proto::memory_service_server::MemoryService;
use super::proto::{self as pb, health_response};
use super::reload::{check_compatible, ReloadError};
use super::state::{prepare, AppState, Loaded};
use memmo_datasets::DatasetError;
use memmo_memory::error::MemoryError;
use memmo_memory::memory::{Memory, MemoryOptions, Query, QueryResult, MAX_K};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tonic::{Code, Request, Response, Status};

/// Largest magnitude accepted in a target or a state: a finite value beyond it is physically
/// meaningless and only makes the dynamics overflow inside the refinement.
pub const MAX_ABS_VALUE: f64 = 1e6;

/// How much earlier than the gRPC deadline the handler gives up, so that it (and not tonic's
/// transport timer, which answers CANCELLED) reports DEADLINE_EXCEEDED.
const DEADLINE_MARGIN: Duration = Duration::from_millis(2);

/// The service implementation.
#[derive(Debug, Clone)]
pub struct MemoryServiceImpl {
    state: Arc<AppState>,
}

impl MemoryServiceImpl {
    /// A service over a server state.
    pub fn new(state: Arc<AppState>) -> Self {
        Self { state }
    }
}

/// Counts a request when the handler future ends, also when it is dropped because the client
/// went away (then as CANCELLED).
struct Tracker<'a> {
    metrics: &'a Metrics,
    method: &'static str,
    start: Instant,
    code: Option<Code>,
    verbose: bool,
}

impl<'a> Tracker<'a> {
    fn new(state: &'a AppState, method: &'static str) -> Self {
        state.metrics.enter();
        Self { metrics: &state.metrics, method, start: Instant::now(), code: None, verbose: state.verbose }
    }

    fn finish<T>(&mut self, r: Result<T, Status>) -> Result<T, Status> {
        self.code = Some(match &r {
            Ok(_) => Code::Ok,
            Err(s) => s.code(),
        });
        if self.verbose {
            if let Err(s) = &r {
                tracing::info!("{} -> {}: {}", self.method, code_name(s.code()), s.message());
            }
        }
        r
    }
}

impl Drop for Tracker<'_> {
    fn drop(&mut self) {
        let code = self.code.unwrap_or(Code::Cancelled);
        let elapsed = self.start.elapsed();
        if self.verbose && self.code.is_some_and(|c| c == Code::Ok) {
            tracing::info!("{} -> OK in {:.2} ms", self.method, elapsed.as_secs_f64() * 1e3);
        }
        self.metrics.request_done(self.method, code, elapsed);
        self.metrics.leave();
    }
}

/// Parses a `grpc-timeout` header value (1 to 8 digits and a unit, gRPC over HTTP/2 spec).
pub fn parse_grpc_timeout(v: &str) -> Option<Duration> {
    if v.len() < 2 || v.len() > 9 {
        return None;
    }
    let (digits, unit) = v.split_at(v.len() - 1);
    if !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.checked_mul(3600)?),
        "M" => Duration::from_secs(n.checked_mul(60)?),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

fn check_values(what: &str, v: &[f64], expected: usize, unit: &str) -> Result<(), Status> {
    if v.len() != expected {
        return Err(Status::invalid_argument(format!("{what} has {} entries, expected {expected} ({unit})", v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Status::invalid_argument(format!("{what}[{i}] is not finite ({})", v[i])));
    }
    if let Some(i) = v.iter().position(|x| x.abs() > MAX_ABS_VALUE) {
        return Err(Status::invalid_argument(format!("{what}[{i}] = {} exceeds {MAX_ABS_VALUE:e} in magnitude", v[i])));
    }
    Ok(())
}

/// The status of a memory error raised while answering a request.
pub fn memory_status(e: MemoryError) -> Status {
    use memmo_mpc::MpcError;
    match e {
        MemoryError::InvalidArgument(m) => Status::invalid_argument(m),
        MemoryError::Ocp(MpcError::Dimension { .. } | MpcError::NonFinite { .. } | MpcError::InvalidArgument(_)) => Status::invalid_argument(e.to_string()),
        // The request was valid but FDDP failed from this warm start: the caller may retry
        // (another k, another x0) or keep its own solution.
        MemoryError::Ocp(MpcError::Diverged(_)) => Status::aborted(e.to_string()),
        other => Status::internal(other.to_string()),
    }
}

/// The status of a library that failed to load.
pub fn load_status(e: &MemoryError) -> Code {
    match e {
        MemoryError::Dataset(DatasetError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => Code::NotFound,
        _ => Code::InvalidArgument,
    }
}

fn flatten(v: &[nalgebra::DVector<f64>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.iter().map(|x| x.len()).sum());
    for x in v {
        out.extend_from_slice(x.as_slice());
    }
    out
}

/// The answer to a query, built on the worker that refined it: the trajectories are
/// flattened and the refinement's vectors freed there, where they were allocated, so the front
/// end only encodes (`server_s` is filled in by the handler).
fn query_response(lib: &Loaded, target: &[f64], q: QueryResult, queue_s: f64, diagnostics: Option<([f64; 3], Option<f64>)>) -> pb::QueryResponse {
    let meta = lib.memory.meta();
    let (final_hand, min_clearance) = match diagnostics {
        Some((h, c)) => (h.to_vec(), c),
        None => (Vec::new(), None),
    };
    pb::QueryResponse {
        library: lib.name.clone(),
        generation: lib.generation,
        nx: meta.nx as u32,
        nu: meta.nu as u32,
        horizon: q.refined.us.len() as u32,
        xs: flatten(&q.refined.xs),
        us: flatten(&q.refined.us),
        cost: q.refined.cost,
        neighbour: q.neighbour,
        distance: q.distance,
        iterations: q.refined.iterations as u32,
        converged: q.refined.converged,
        stop: q.refined.stop,
        ffeas: q.refined.ffeas,
        candidates: q.candidates.iter().map(|c| pb::Candidate { id: c.id, distance: c.distance, cost: c.cost }).collect(),
        timings: Some(pb::Timings { lookup_s: q.timings.lookup_s, refine_s: q.timings.refine_s, total_s: q.timings.total_s, queue_s, server_s: 0.0 }),
        target_world: lib.memory.spec().world_target(target).to_vec(),
        neighbour_theta: lib.memory.theta(q.neighbour).map(<[f64]>::to_vec).unwrap_or_default(),
        final_hand,
        min_clearance,
    }
}

enum JobFailure {
    Expired,
}

fn library_info(l: &Loaded) -> pb::LibraryInfo {
    let m = l.memory.meta();
    pb::LibraryInfo {
        name: l.name.clone(),
        path: l.path.display().to_string(),
        model: m.model.clone(),
        ocp: m.ocp.clone(),
        nx: m.nx as u32,
        nu: m.nu as u32,
        theta_dim: m.theta_dim as u32,
        horizon: m.horizon as u32,
        dt: m.dt,
        trajectories: l.memory.len() as u64,
        generation: l.generation,
        loaded_unix_s: l.loaded_unix_s,
        meta_json: meta_json(m).to_string(),
        x0: l.memory.spec().x0.as_slice().to_vec(),
    }
}

/// The library metadata as JSON (the same keys as `memmo.Memory.meta`).
pub fn meta_json(m: &memmo_datasets::LibraryMeta) -> serde_json::Value {
    let extra: serde_json::Map<String, serde_json::Value> =
        m.extra.iter().map(|(k, v)| (k.clone(), serde_json::from_str(v).unwrap_or_else(|_| serde_json::Value::String(v.clone())))).collect();
    serde_json::json!({
        "model": m.model, "model_hash": m.model_hash, "ocp": m.ocp, "ocp_params": m.ocp_params,
        "dt": m.dt, "T": m.horizon, "nx": m.nx, "nu": m.nu, "theta_dim": m.theta_dim,
        "obstacle": m.obstacle, "generator": {"name": m.generator.name, "version": m.generator.version},
        "seed": m.seed, "created_utc": m.created_utc, "extra": serde_json::Value::Object(extra),
    })
}

impl MemoryServiceImpl {
    fn unknown_library(&self, name: &str) -> Status {
        let names: Vec<String> = self.state.libraries().iter().map(|l| l.name.clone()).collect();
        Status::not_found(format!("unknown library '{name}'; this server has: {}", names.join(", ")))
    }

    async fn query_inner(&self, request: Request<pb::QueryRequest>) -> Result<Response<pb::QueryResponse>, Status> {
        let arrived = Instant::now();
        auth::check(self.state.token.as_ref(), request.metadata())?;
        let header_deadline = request
            .metadata()
            .get("grpc-timeout")
            .and_then(|v| v.to_str().ok())
            .and_then(parse_grpc_timeout)
            .map(|d| arrived + d.saturating_sub(DEADLINE_MARGIN));
        let r = request.into_inner();
        let st = &self.state;
        if !st.serving() {
            st.metrics.reject(Rejection::ShuttingDown);
            return Err(Status::unavailable("the memory server is shutting down"));
        }
        let lib = st.library(&r.library).ok_or_else(|| self.unknown_library(&r.library))?;
        let meta = lib.memory.meta();
        check_values("target", &r.target, meta.theta_dim, "the library's theta_dim")?;
        if !r.x0.is_empty() {
            check_values("x0", &r.x0, meta.nx, "nx of the library's model")?;
        }
        let k = if r.k == 0 { 1 } else { r.k as usize };
        if k > MAX_K {
            return Err(Status::invalid_argument(format!("k must be in 1..={MAX_K}, got {k}")));
        }
        let refine_iters = r.refine_iters.map_or(2, |n| n as usize);
        if refine_iters > st.limits.max_refine_iters {
            return Err(Status::invalid_argument(format!("refine_iters = {refine_iters} exceeds this server's limit of {}", st.limits.max_refine_iters)));
        }
        if !(r.deadline_ms.is_finite() && r.deadline_ms >= 0.0 && r.deadline_ms < 1e9) {
            return Err(Status::invalid_argument(format!("deadline_ms must be a non-negative number of milliseconds, got {}", r.deadline_ms)));
        }
        let field_deadline = (r.deadline_ms > 0.0).then(|| arrived + Duration::from_secs_f64(r.deadline_ms * 1e-3));
        // A query that brings no deadline gets the server's: none waits or runs unbounded.
        let deadline = match (field_deadline, header_deadline) {
            (Some(a), Some(b)) => a.min(b),
            (Some(d), None) | (None, Some(d)) => d,
            (None, None) => arrived + st.request_timeout,
        };
        if Instant::now() >= deadline {
            st.metrics.reject(Rejection::Deadline);
            return Err(Status::deadline_exceeded("the deadline passed before the query was admitted"));
        }

        let query = Query { target: r.target.clone(), x0: (!r.x0.is_empty()).then(|| r.x0.clone()), k, refine_iters };
        let (tx, rx) = oneshot::channel::<Result<Result<pb::QueryResponse, MemoryError>, JobFailure>>();
        let job_lib = lib.clone();
        let job_state = self.state.clone();
        let diagnostics = r.diagnostics;
        let submitted = Instant::now();
        let job = Box::new(move || {
            // The caller gave up (deadline or cancellation): do not spend a worker on it.
            if tx.is_closed() {
                return;
            }
            let started = Instant::now();
            let queue_wait = started - submitted;
            job_state.metrics.queue_wait(queue_wait);
            if started >= deadline {
                let _ = tx.send(Err(JobFailure::Expired));
                return;
            }
            let memory = &job_lib.memory;
            let result = memory.query(&query);
            let diagnostics = match (&result, diagnostics) {
                (Ok(q), true) => memory
                    .with_refiner_for(&query.target, |f| {
                        let last = q.refined.xs.last().map(|x| x.as_slice()).unwrap_or(&[]);
                        let hand = f.hand_position(last)?;
                        Ok((hand, f.min_clearance(&q.refined.xs).ok()))
                    })
                    .ok(),
                _ => None,
            };
            job_state.metrics.refine_time(started.elapsed());
            let answer = result.map(|q| query_response(&job_lib, &query.target, q, queue_wait.as_secs_f64(), diagnostics));
            let _ = tx.send(Ok(answer));
        });
        match st.pool.try_submit(job) {
            Ok(()) => {}
            Err(SubmitError::Full) => {
                st.metrics.reject(Rejection::QueueFull);
                return Err(Status::resource_exhausted(format!(
                    "the memory server is at capacity ({} workers busy, {} queued); retry later",
                    st.pool.workers(),
                    st.pool.capacity()
                )));
            }
            Err(SubmitError::Closed) => {
                st.metrics.reject(Rejection::ShuttingDown);
                return Err(Status::unavailable("the memory server is shutting down"));
            }
        }
        let received = match tokio::time::timeout_at(deadline.into(), rx).await {
            Ok(r) => r,
            Err(_) => {
                st.metrics.reject(Rejection::Deadline);
                return Err(Status::deadline_exceeded("the deadline passed while the query waited or was refined"));
            }
        };
        let answer = match received {
            Ok(Ok(answer)) => answer,
            Ok(Err(JobFailure::Expired)) => {
                st.metrics.reject(Rejection::Deadline);
                return Err(Status::deadline_exceeded("the deadline passed while the query waited for a worker"));
            }
            Err(_) => return Err(Status::internal("the refinement worker failed on this request")),
        };
        let mut resp = answer.map_err(memory_status)?;
        if let Some(t) = resp.timings.as_mut() {
            t.server_s = arrived.elapsed().as_secs_f64();
        }
        Ok(Response::new(resp))
    }

    async fn reload_inner(&self, r: pb::ReloadRequest) -> Result<pb::ReloadResponse, Status> {
        let st = &self.state;
        let current = st.library(&r.library).ok_or_else(|| self.unknown_library(&r.library))?;
        let requested = if r.path.is_empty() { current.path.clone() } else { std::path::PathBuf::from(&r.path) };
        let dir = st.reload_dir(&current.name).map(std::path::Path::to_path_buf).unwrap_or_default();
        let (name, generation, workers, force) = (current.name.clone(), current.generation + 1, st.pool.workers(), r.force);
        let served = current.memory.meta().clone();
        let trajectory = current.memory.stored_trajectory();
        // Loading parses the file and builds OCPs: blocking work, off the async runtime, one
        // at a time. The old library serves every request meanwhile.
        let loaded = st
            .reloader
            .run(&dir, &requested, move |f| {
                let started = Instant::now();
                let load_err = |e: MemoryError| ReloadError::Load { path: f.path.display().to_string(), source: Box::new(e) };
                let memory = Memory::open(&f.read_path, &MemoryOptions { trajectory, ..MemoryOptions::default() }).map_err(load_err)?;
                if !force {
                    check_compatible(&f.path, &served, memory.meta())?;
                }
                prepare(&name, &f.path, memory, generation, workers, started).map_err(load_err)
            })
            .await;
        match loaded {
            Ok((l, permit)) => {
                let l = st.swap(l);
                drop(permit);
                st.metrics.reload(&l.name, true);
                tracing::info!(
                    "reloaded '{}' from {} (generation {}, {} trajectories, {:.2} s{})",
                    l.name,
                    l.path.display(),
                    l.generation,
                    l.memory.len(),
                    l.load_s,
                    if force { ", forced" } else { "" }
                );
                Ok(pb::ReloadResponse {
                    library: l.name.clone(),
                    path: l.path.display().to_string(),
                    generation: l.generation,
                    trajectories: l.memory.len() as u64,
                    load_s: l.load_s,
                })
            }
            Err(e) => {
                st.metrics.reload(&current.name, false);
                let msg = format!("refused {e}; library '{}' keeps serving generation {} from {}", current.name, current.generation, current.path.display());
                tracing::warn!("reload {msg}");
                Err(Status::new(e.code(), msg))
            }
        }
    }
}

/// Reloads every library from its current path (SIGHUP); returns one line per library.
pub async fn reload_all(svc: &MemoryServiceImpl) -> Vec<String> {
    let mut out = Vec::new();
    for l in svc.state.libraries() {
        let r = svc.reload_inner(pb::ReloadRequest { library: l.name.clone(), path: String::new(), force: false }).await;
        out.push(match r {
            Ok(r) => format!("'{}': generation {}", r.library, r.generation),
            Err(s) => format!("'{}': {}", l.name, s.message()),
        });
    }
    out
}

#[tonic::async_trait]
impl MemoryService for MemoryServiceImpl {
    async fn query(&self, request: Request<pb::QueryRequest>) -> Result<Response<pb::QueryResponse>, Status> {
        let mut t = Tracker::new(&self.state, "Query");
        let r = self.query_inner(request).await;
        t.finish(r)
    }

    async fn info(&self, request: Request<pb::InfoRequest>) -> Result<Response<pb::InfoResponse>, Status> {
        let mut t = Tracker::new(&self.state, "Info");
        let st = &self.state;
        // Info shows the library paths and metadata: behind the token as well.
        if let Err(s) = auth::check(st.token.as_ref(), request.metadata()) {
            return t.finish(Err(s));
        }
        let libraries: Vec<pb::LibraryInfo> = st.libraries().iter().map(|l| library_info(l)).collect();
        let r = pb::InfoResponse {
            version: env!("CARGO_PKG_VERSION").to_string(),
            default_library: libraries.first().map(|l| l.name.clone()).unwrap_or_default(),
            libraries,
            workers: st.pool.workers() as u32,
            queue_capacity: st.pool.capacity() as u32,
            max_k: MAX_K as u32,
            max_refine_iters: st.limits.max_refine_iters as u32,
            max_message_bytes: st.limits.max_message_bytes as u64,
        };
        t.finish(Ok(Response::new(r)))
    }

    async fn health(&self, _request: Request<pb::HealthRequest>) -> Result<Response<pb::HealthResponse>, Status> {
        let mut t = Tracker::new(&self.state, "Health");
        let st = &self.state;
        let status = if st.serving() { health_response::Status::Serving } else { health_response::Status::NotServing };
        let r = pb::HealthResponse {
            status: status as i32,
            libraries: st.libraries().len() as u32,
            workers: st.pool.workers() as u32,
            busy_workers: st.pool.busy() as u32,
            queue_depth: st.pool.queue_depth() as u32,
            queue_capacity: st.pool.capacity() as u32,
            uptime_s: st.uptime_s(),
        };
        t.finish(Ok(Response::new(r)))
    }

    async fn reload(&self, request: Request<pb::ReloadRequest>) -> Result<Response<pb::ReloadResponse>, Status> {
        let mut t = Tracker::new(&self.state, "Reload");
        if let Err(s) = auth::check(self.state.token.as_ref(), request.metadata()) {
            return t.finish(Err(s));
        }
        let r = self.reload_inner(request.into_inner()).await.map(Response::new);
        t.finish(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeout_header() {
        assert_eq!(parse_grpc_timeout("100m"), Some(Duration::from_millis(100)));
        assert_eq!(parse_grpc_timeout("2S"), Some(Duration::from_secs(2)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("99999999n"), Some(Duration::from_nanos(99_999_999)));
        for bad in ["", "m", "123456789m", "10x", "-1m", "1.5S", "１m"] {
            assert_eq!(parse_grpc_timeout(bad), None, "{bad}");
        }
    }
}
