//! A client of the memory service: async ([`MemoryClient`]) and blocking
//! ([`BlockingMemoryClient`], which owns a small tokio runtime, for synchronous control loops
//! and the Python bindings).

use super::proto::memory_service_client::MemoryServiceClient;
use super::proto::{self as pb};
use crate::memory::{Candidate, Timings};
use nalgebra::DVector;
use std::time::{Duration, Instant};
use thiserror::Error;
use tonic::transport::{Channel, Endpoint};
use tonic::Code;

/// Extra time the transport deadline (grpc-timeout) gets beyond the request's own deadline, so
/// the server's DEADLINE_EXCEEDED answer arrives before the transport gives up.
const TRANSPORT_GRACE: Duration = Duration::from_millis(500);

/// Largest response accepted (a talos-full trajectory is about 60 kB).
const MAX_RESPONSE_BYTES: usize = 64 << 20;

/// What a call can fail with. Every message starts with the gRPC status name.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The address is not a valid endpoint.
    #[error("INVALID_ARGUMENT: invalid server address '{0}'")]
    InvalidAddress(String),
    /// The server could not be reached.
    #[error("UNAVAILABLE: cannot connect to {addr}: {message}")]
    Connect {
        /// The address.
        addr: String,
        /// Why.
        message: String,
    },
    /// The server answered with an error status.
    #[error("{}: {message}", crate::server::metrics::code_name(*code))]
    Status {
        /// The gRPC status code.
        code: Code,
        /// The server's message.
        message: String,
    },
    /// The answer is inconsistent (sizes do not match its dimensions).
    #[error("INTERNAL: bad response: {0}")]
    BadResponse(String),
    /// The blocking client's runtime could not start.
    #[error("INTERNAL: runtime: {0}")]
    Runtime(String),
}

impl ClientError {
    /// The gRPC status code (UNAVAILABLE for connection failures, INVALID_ARGUMENT for a bad
    /// address, INTERNAL for an inconsistent response).
    pub fn code(&self) -> Code {
        match self {
            ClientError::Status { code, .. } => *code,
            ClientError::Connect { .. } => Code::Unavailable,
            ClientError::InvalidAddress(_) => Code::InvalidArgument,
            ClientError::BadResponse(_) | ClientError::Runtime(_) => Code::Internal,
        }
    }
}

impl ClientError {
    /// The message without the status name.
    pub fn message(&self) -> String {
        match self {
            ClientError::Status { message, .. } => message.clone(),
            ClientError::InvalidAddress(a) => format!("invalid server address '{a}'"),
            ClientError::Connect { addr, message } => format!("cannot connect to {addr}: {message}"),
            ClientError::BadResponse(m) => format!("bad response: {m}"),
            ClientError::Runtime(m) => format!("runtime: {m}"),
        }
    }
}

impl From<tonic::Status> for ClientError {
    fn from(s: tonic::Status) -> Self {
        ClientError::Status { code: s.code(), message: s.message().to_string() }
    }
}

/// A query (see `QueryRequest` in the proto).
#[derive(Clone, Debug)]
pub struct RemoteQuery {
    /// Library name (None: the server's default).
    pub library: Option<String>,
    /// Task key.
    pub target: Vec<f64>,
    /// Current state (None: the library's initial state).
    pub x0: Option<Vec<f64>>,
    /// Neighbours refined.
    pub k: usize,
    /// FDDP iterations.
    pub refine_iters: usize,
    /// Time budget from the server's receipt.
    pub deadline: Option<Duration>,
    /// Ask for the final hand position and the clearance.
    pub diagnostics: bool,
}

impl RemoteQuery {
    /// A query for `target` with the thesis' settings (default library, k = 1, two iterations).
    pub fn new(target: &[f64]) -> Self {
        Self { library: None, target: target.to_vec(), x0: None, k: 1, refine_iters: 2, deadline: None, diagnostics: false }
    }

    fn request(&self) -> Result<tonic::Request<pb::QueryRequest>, ClientError> {
        let bad = |m: String| ClientError::Status { code: Code::InvalidArgument, message: m };
        let k = u32::try_from(self.k).map_err(|_| bad(format!("k = {} is out of range", self.k)))?;
        let refine_iters = u32::try_from(self.refine_iters).map_err(|_| bad(format!("refine_iters = {} is out of range", self.refine_iters)))?;
        let mut req = tonic::Request::new(pb::QueryRequest {
            library: self.library.clone().unwrap_or_default(),
            target: self.target.clone(),
            x0: self.x0.clone().unwrap_or_default(),
            k,
            refine_iters: Some(refine_iters),
            deadline_ms: self.deadline.map_or(0.0, |d| d.as_secs_f64() * 1e3),
            diagnostics: self.diagnostics,
        });
        if let Some(d) = self.deadline {
            req.set_timeout(d + TRANSPORT_GRACE);
        }
        Ok(req)
    }
}

/// Where the time of a remote query went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RemoteTimings {
    /// The memory's own breakdown (lookup, refinement, whole query).
    pub memory: Timings,
    /// Wait for a worker.
    pub queue_s: f64,
    /// In the server's handler (queue + query + encoding).
    pub server_s: f64,
    /// Round trip seen by this client.
    pub rpc_s: f64,
}

/// The memory's answer, as received.
#[derive(Clone, Debug)]
pub struct RemoteResult {
    /// Library that answered and its generation.
    pub library: String,
    /// 1 at start, +1 per reload.
    pub generation: u64,
    /// States (T + 1).
    pub xs: Vec<DVector<f64>>,
    /// Controls (T).
    pub us: Vec<DVector<f64>>,
    /// Cost under the library's OCP.
    pub cost: f64,
    /// Winning neighbour's task id.
    pub neighbour: u64,
    /// Its key distance.
    pub distance: f64,
    /// FDDP iterations.
    pub iterations: usize,
    /// Whether FDDP converged.
    pub converged: bool,
    /// Last stopping criterion.
    pub stop: f64,
    /// Remaining gap.
    pub ffeas: f64,
    /// Every refined candidate.
    pub candidates: Vec<Candidate>,
    /// Timing breakdown.
    pub timings: RemoteTimings,
    /// The hand target in the world frame.
    pub target_world: Vec<f64>,
    /// The neighbour's task key.
    pub neighbour_theta: Vec<f64>,
    /// With diagnostics: final hand position (world).
    pub final_hand: Option<[f64; 3]>,
    /// With diagnostics: smallest forearm-pole clearance.
    pub min_clearance: Option<f64>,
}

fn unflatten(v: &[f64], rows: usize, cols: usize, what: &str) -> Result<Vec<DVector<f64>>, ClientError> {
    if cols == 0 || v.len() != rows * cols {
        return Err(ClientError::BadResponse(format!("{what} has {} values, expected {rows} x {cols}", v.len())));
    }
    Ok(v.chunks_exact(cols).map(DVector::from_column_slice).collect())
}

impl RemoteResult {
    fn from_response(r: pb::QueryResponse, rpc_s: f64) -> Result<Self, ClientError> {
        let t = r.horizon as usize;
        let xs = unflatten(&r.xs, t + 1, r.nx as usize, "xs")?;
        let us = unflatten(&r.us, t, r.nu as usize, "us")?;
        let tm = r.timings.unwrap_or_default();
        let final_hand = match r.final_hand.as_slice() {
            [a, b, c] => Some([*a, *b, *c]),
            _ => None,
        };
        Ok(Self {
            library: r.library,
            generation: r.generation,
            xs,
            us,
            cost: r.cost,
            neighbour: r.neighbour,
            distance: r.distance,
            iterations: r.iterations as usize,
            converged: r.converged,
            stop: r.stop,
            ffeas: r.ffeas,
            candidates: r.candidates.iter().map(|c| Candidate { id: c.id, distance: c.distance, cost: c.cost }).collect(),
            timings: RemoteTimings {
                memory: Timings { lookup_s: tm.lookup_s, refine_s: tm.refine_s, total_s: tm.total_s },
                queue_s: tm.queue_s,
                server_s: tm.server_s,
                rpc_s,
            },
            target_world: r.target_world,
            neighbour_theta: r.neighbour_theta,
            final_hand,
            min_clearance: r.min_clearance,
        })
    }
}

/// `host:port` or a full `http://host:port` URI.
fn endpoint(addr: &str) -> Result<Endpoint, ClientError> {
    let uri = if addr.contains("://") { addr.to_string() } else { format!("http://{addr}") };
    let ep = Endpoint::from_shared(uri).map_err(|_| ClientError::InvalidAddress(addr.to_string()))?;
    Ok(ep.connect_timeout(Duration::from_secs(5)).tcp_nodelay(true))
}

/// An async client (cheap to clone: clones share one HTTP/2 connection).
#[derive(Clone, Debug)]
pub struct MemoryClient {
    inner: MemoryServiceClient<Channel>,
    addr: String,
}

impl MemoryClient {
    /// Connects to `host:port` (fails at once if nothing listens there).
    pub async fn connect(addr: &str) -> Result<Self, ClientError> {
        let channel = endpoint(addr)?.connect().await.map_err(|e| ClientError::Connect { addr: addr.to_string(), message: error_chain(&e) })?;
        Ok(Self::from_channel(channel, addr))
    }

    /// A client over an existing channel.
    pub fn from_channel(channel: Channel, addr: &str) -> Self {
        Self { inner: MemoryServiceClient::new(channel).max_decoding_message_size(MAX_RESPONSE_BYTES), addr: addr.to_string() }
    }

    /// The address this client talks to.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// Liveness and load.
    pub async fn health(&mut self) -> Result<pb::HealthResponse, ClientError> {
        Ok(self.inner.health(pb::HealthRequest {}).await?.into_inner())
    }

    /// Libraries and limits.
    pub async fn info(&mut self) -> Result<pb::InfoResponse, ClientError> {
        Ok(self.inner.info(pb::InfoRequest {}).await?.into_inner())
    }

    /// A refined warm start.
    pub async fn query(&mut self, q: &RemoteQuery) -> Result<RemoteResult, ClientError> {
        let req = q.request()?;
        let t = Instant::now();
        let r = self.inner.query(req).await?.into_inner();
        RemoteResult::from_response(r, t.elapsed().as_secs_f64())
    }

    /// The raw call (for tests that send arbitrary requests).
    pub async fn query_raw(&mut self, req: pb::QueryRequest) -> Result<pb::QueryResponse, ClientError> {
        Ok(self.inner.query(req).await?.into_inner())
    }

    /// Swaps a library in (`library` None: the default; `path` None: its current file).
    pub async fn reload(&mut self, library: Option<&str>, path: Option<&str>) -> Result<pb::ReloadResponse, ClientError> {
        let req = pb::ReloadRequest { library: library.unwrap_or_default().to_string(), path: path.unwrap_or_default().to_string() };
        Ok(self.inner.reload(req).await?.into_inner())
    }
}

fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// A blocking client: its own two-thread tokio runtime, usable from any thread (calls from
/// several threads run concurrently over the one connection).
#[derive(Debug)]
pub struct BlockingMemoryClient {
    rt: tokio::runtime::Runtime,
    client: MemoryClient,
}

impl BlockingMemoryClient {
    /// Connects to `host:port`.
    pub fn connect(addr: &str) -> Result<Self, ClientError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("memmo-client")
            .enable_all()
            .build()
            .map_err(|e| ClientError::Runtime(e.to_string()))?;
        let client = rt.block_on(MemoryClient::connect(addr))?;
        Ok(Self { rt, client })
    }

    /// The address this client talks to.
    pub fn addr(&self) -> &str {
        self.client.addr()
    }

    /// Liveness and load.
    pub fn health(&self) -> Result<pb::HealthResponse, ClientError> {
        let mut c = self.client.clone();
        self.rt.block_on(async move { c.health().await })
    }

    /// Libraries and limits.
    pub fn info(&self) -> Result<pb::InfoResponse, ClientError> {
        let mut c = self.client.clone();
        self.rt.block_on(async move { c.info().await })
    }

    /// A refined warm start.
    pub fn query(&self, q: &RemoteQuery) -> Result<RemoteResult, ClientError> {
        let mut c = self.client.clone();
        self.rt.block_on(async move { c.query(q).await })
    }

    /// Swaps a library in.
    pub fn reload(&self, library: Option<&str>, path: Option<&str>) -> Result<pb::ReloadResponse, ClientError> {
        let mut c = self.client.clone();
        self.rt.block_on(async move { c.reload(library, path).await })
    }
}
