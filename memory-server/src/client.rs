//! A client of the memory service: async ([`MemoryClient`]) and blocking
//! ([`BlockingMemoryClient`], which owns a small tokio runtime, for synchronous control loops
//! and the Python bindings).

use super::auth::{Token, AUTHORIZATION};
use super::coalesce::CoalescingIo;
use super::proto::memory_service_client::MemoryServiceClient;
use super::proto::{self as pb};
use memmo_memory::memory::{Candidate, Timings};
use nalgebra::{DMatrix, DVector};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::net::TcpStream;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::transport::{Channel, Endpoint};
use tonic::Code;

/// Extra time the transport deadline (grpc-timeout) gets beyond the request's own deadline, so
/// the server's DEADLINE_EXCEEDED answer arrives before the transport gives up.
const TRANSPORT_GRACE: Duration = Duration::from_millis(500);

/// Largest response accepted (a talos-full trajectory is about 60 kB).
const MAX_RESPONSE_BYTES: usize = 64 << 20;

/// Default deadline of a call that sets none: a lost answer does not hang its caller.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);
/// Default deadline of a Reload (the server's load time limit is 60 s by default).
pub const DEFAULT_RELOAD_TIMEOUT: Duration = Duration::from_secs(90);

/// How a client calls.
#[derive(Clone, Debug)]
pub struct ClientOptions {
    /// Deadline of every call without one of its own (queries without `deadline`, Info,
    /// Health); sent as `grpc-timeout`, so the server stops waiting too.
    pub timeout: Duration,
    /// Deadline of Reload.
    pub reload_timeout: Duration,
    /// The server's shared secret, sent as `authorization: Bearer TOKEN` (None: none).
    pub token: Option<Token>,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self { timeout: DEFAULT_TIMEOUT, reload_timeout: DEFAULT_RELOAD_TIMEOUT, token: None }
    }
}

/// `grpc-timeout` value of a duration (at most 8 digits, gRPC over HTTP/2 spec).
fn grpc_timeout(d: Duration) -> MetadataValue<Ascii> {
    let ms = d.as_millis().max(1);
    let text = if ms < 100_000_000 { format!("{ms}m") } else { format!("{}S", d.as_secs().min(99_999_999)) };
    MetadataValue::try_from(text.as_str()).unwrap_or_else(|_| MetadataValue::from_static("30S"))
}

/// The per-call metadata of a client, built once: a call clones reference-counted values.
#[derive(Clone, Debug)]
struct CallMetadata {
    timeout: MetadataValue<Ascii>,
    reload_timeout: MetadataValue<Ascii>,
    token: Option<MetadataValue<Ascii>>,
}

impl CallMetadata {
    fn new(o: &ClientOptions) -> Self {
        Self { timeout: grpc_timeout(o.timeout), reload_timeout: grpc_timeout(o.reload_timeout), token: o.token.as_ref().map(Token::header_value) }
    }

    /// Adds the default deadline (unless the call has one) and the token.
    fn apply<T>(&self, req: &mut tonic::Request<T>, timeout: &MetadataValue<Ascii>) {
        let m = req.metadata_mut();
        if !m.contains_key(GRPC_TIMEOUT) {
            m.insert(GRPC_TIMEOUT, timeout.clone());
        }
        if let Some(t) = &self.token {
            m.insert(AUTHORIZATION, t.clone());
        }
    }

    fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut req = tonic::Request::new(message);
        self.apply(&mut req, &self.timeout);
        req
    }
}

const GRPC_TIMEOUT: &str = "grpc-timeout";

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
    #[error("{}: {message}", crate::metrics::code_name(*code))]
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
        // The channel's own timer (the call's grpc-timeout) ends a call as CANCELLED: it is
        // the deadline that passed.
        let timer = std::error::Error::source(&s).is_some_and(|e| e.is::<tonic::TimeoutExpired>()) || s.message() == "Timeout expired";
        if s.code() == Code::Cancelled && timer {
            return ClientError::Status { code: Code::DeadlineExceeded, message: "no answer within the call's deadline".into() };
        }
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
    /// States, one column per knot (nx x (T + 1)): the answer's values as they arrived, in
    /// one allocation (`xs.column(k)`; [`RemoteResult::xs_vectors`] for a solver's warm start).
    pub xs: DMatrix<f64>,
    /// Controls, one column per knot (nu x T).
    pub us: DMatrix<f64>,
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

/// `knots` points of `dim` values, flat and point after point, as a `dim x knots` matrix (the
/// same layout, so the values are moved, not copied).
fn knots_matrix(v: Vec<f64>, knots: usize, dim: usize, what: &str) -> Result<DMatrix<f64>, ClientError> {
    if dim == 0 || knots.checked_mul(dim) != Some(v.len()) {
        return Err(ClientError::BadResponse(format!("{what} has {} values, expected {knots} x {dim}", v.len())));
    }
    Ok(DMatrix::from_vec(dim, knots, v))
}

impl RemoteResult {
    fn from_response(mut r: pb::QueryResponse, rpc_s: f64) -> Result<Self, ClientError> {
        let t = r.horizon as usize;
        let xs = knots_matrix(std::mem::take(&mut r.xs), t.saturating_add(1), r.nx as usize, "xs")?;
        let us = knots_matrix(std::mem::take(&mut r.us), t, r.nu as usize, "us")?;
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

    /// The states as vectors, e.g. for [`memmo_mpc::SolverFDDP::solve`]'s warm start.
    pub fn xs_vectors(&self) -> Vec<DVector<f64>> {
        self.xs.column_iter().map(|c| c.into_owned()).collect()
    }

    /// The controls as vectors.
    pub fn us_vectors(&self) -> Vec<DVector<f64>> {
        self.us.column_iter().map(|c| c.into_owned()).collect()
    }
}

/// `host:port` or a full `http://host:port` URI.
fn endpoint(addr: &str) -> Result<Endpoint, ClientError> {
    let uri = if addr.contains("://") { addr.to_string() } else { format!("http://{addr}") };
    let ep = Endpoint::from_shared(uri).map_err(|_| ClientError::InvalidAddress(addr.to_string()))?;
    Ok(ep.connect_timeout(Duration::from_secs(5)))
}

/// Opens the TCP connections of a channel: no Nagle delay, writes coalesced
/// ([`CoalescingIo`]), so that a request's HEADERS and DATA frames leave in one segment.
#[derive(Clone, Copy, Debug, Default)]
struct TcpConnector;

impl tower_service::Service<tonic::codegen::http::Uri> for TcpConnector {
    type Response = hyper_util::rt::TokioIo<CoalescingIo<TcpStream>>;
    type Error = std::io::Error;
    type Future = std::pin::Pin<Box<dyn std::future::Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, _cx: &mut std::task::Context<'_>) -> std::task::Poll<Result<(), Self::Error>> {
        std::task::Poll::Ready(Ok(()))
    }

    fn call(&mut self, uri: tonic::codegen::http::Uri) -> Self::Future {
        Box::pin(async move {
            let host = uri.host().unwrap_or_default().trim_start_matches('[').trim_end_matches(']').to_string();
            let port = uri.port_u16().unwrap_or(80);
            let stream = TcpStream::connect((host.as_str(), port)).await?;
            stream.set_nodelay(true)?;
            Ok(hyper_util::rt::TokioIo::new(CoalescingIo::new(stream)))
        })
    }
}

/// Field numbers of `QueryResponse.xs` and `.us` (memory.proto).
const XS_FIELD: u32 = 6;
const US_FIELD: u32 = 7;

/// Merges a `repeated double` field, reading a packed run in bulk (whole chunks of the buffer
/// at a time) where prost reads it one value at a time: the trajectories are nearly all of a
/// response. An unpacked value (a conformant sender may use either form) goes through prost,
/// and so do the malformed cases, for prost's own errors.
fn merge_f64s(
    values: &mut Vec<f64>,
    wire_type: prost::encoding::WireType,
    buf: &mut impl prost::bytes::Buf,
    ctx: prost::encoding::DecodeContext,
) -> Result<(), prost::DecodeError> {
    use prost::encoding::{double, WireType};
    if wire_type != WireType::LengthDelimited {
        return double::merge_repeated(wire_type, values, buf, ctx);
    }
    let len = prost::encoding::decode_varint(buf)?;
    let len = match usize::try_from(len) {
        Ok(l) if l <= buf.remaining() => l,
        // prost's buffer-underflow error
        _ => return double::merge(WireType::SixtyFourBit, &mut 0.0, &mut &[][..], ctx),
    };
    let mut left = len / 8;
    values.reserve(left);
    while left > 0 {
        let chunk = buf.chunk();
        let whole = (chunk.len() / 8).min(left);
        if whole == 0 {
            // a value split between two chunks
            values.push(buf.get_f64_le());
            left -= 1;
            continue;
        }
        values.extend(chunk[..8 * whole].chunks_exact(8).map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])));
        buf.advance(8 * whole);
        left -= whole;
    }
    match len % 8 {
        0 => Ok(()),
        // a trailing partial value: prost's error for it
        rest => double::merge(WireType::SixtyFourBit, &mut 0.0, &mut <&mut _ as prost::bytes::Buf>::take(&mut *buf, rest), ctx),
    }
}

/// A `QueryResponse` whose trajectories are decoded by [`merge_f64s`]; every other field by
/// the generated code. Decode-only (encoding defers to the generated message).
#[derive(Clone, Debug, Default, PartialEq)]
struct BulkQueryResponse(pb::QueryResponse);

impl prost::Message for BulkQueryResponse {
    fn encode_raw(&self, buf: &mut impl prost::bytes::BufMut) {
        self.0.encode_raw(buf)
    }

    fn merge_field(
        &mut self,
        tag: u32,
        wire_type: prost::encoding::WireType,
        buf: &mut impl prost::bytes::Buf,
        ctx: prost::encoding::DecodeContext,
    ) -> Result<(), prost::DecodeError> {
        let field = match tag {
            XS_FIELD => ("xs", &mut self.0.xs),
            US_FIELD => ("us", &mut self.0.us),
            _ => return self.0.merge_field(tag, wire_type, buf, ctx),
        };
        merge_f64s(field.1, wire_type, buf, ctx).map_err(|mut e| {
            e.push("QueryResponse", field.0);
            e
        })
    }

    fn encoded_len(&self) -> usize {
        self.0.encoded_len()
    }

    fn clear(&mut self) {
        self.0.clear()
    }
}

/// An async client (cheap to clone: clones share one HTTP/2 connection).
#[derive(Clone, Debug)]
pub struct MemoryClient {
    inner: MemoryServiceClient<Channel>,
    /// `Query` calls, with the bulk decoder of the trajectories.
    grpc: tonic::client::Grpc<Channel>,
    addr: String,
    call: CallMetadata,
}

impl MemoryClient {
    /// Connects to `host:port` (fails at once if nothing listens there), with the default
    /// options (a 30 s deadline on calls without one, no token).
    pub async fn connect(addr: &str) -> Result<Self, ClientError> {
        Self::connect_with(addr, &ClientOptions::default()).await
    }

    /// Connects with options (deadlines, token).
    pub async fn connect_with(addr: &str, options: &ClientOptions) -> Result<Self, ClientError> {
        let channel = endpoint(addr)?
            .connect_with_connector(TcpConnector)
            .await
            .map_err(|e| ClientError::Connect { addr: addr.to_string(), message: error_chain(&e) })?;
        Ok(Self::from_channel_with(channel, addr, options))
    }

    /// A client over an existing channel, with the default options.
    pub fn from_channel(channel: Channel, addr: &str) -> Self {
        Self::from_channel_with(channel, addr, &ClientOptions::default())
    }

    /// A client over an existing channel.
    pub fn from_channel_with(channel: Channel, addr: &str, options: &ClientOptions) -> Self {
        Self {
            grpc: tonic::client::Grpc::new(channel.clone()).max_decoding_message_size(MAX_RESPONSE_BYTES),
            inner: MemoryServiceClient::new(channel).max_decoding_message_size(MAX_RESPONSE_BYTES),
            addr: addr.to_string(),
            call: CallMetadata::new(options),
        }
    }

    /// The address this client talks to.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    /// Liveness and load.
    pub async fn health(&mut self) -> Result<pb::HealthResponse, ClientError> {
        Ok(self.inner.health(self.call.request(pb::HealthRequest {})).await?.into_inner())
    }

    /// Libraries and limits.
    pub async fn info(&mut self) -> Result<pb::InfoResponse, ClientError> {
        Ok(self.inner.info(self.call.request(pb::InfoRequest {})).await?.into_inner())
    }

    /// A refined warm start.
    pub async fn query(&mut self, q: &RemoteQuery) -> Result<RemoteResult, ClientError> {
        let mut req = q.request()?;
        self.call.apply(&mut req, &self.call.timeout);
        let t = Instant::now();
        self.grpc.ready().await.map_err(|e| ClientError::Status { code: Code::Unavailable, message: format!("the channel is not ready: {e}") })?;
        let codec = tonic_prost::ProstCodec::<pb::QueryRequest, BulkQueryResponse>::default();
        let path = tonic::codegen::http::uri::PathAndQuery::from_static("/memmo.memory.v1.MemoryService/Query");
        let r = self.grpc.unary(req, path, codec).await?.into_inner().0;
        RemoteResult::from_response(r, t.elapsed().as_secs_f64())
    }

    /// The raw call (for tests that send arbitrary requests).
    pub async fn query_raw(&mut self, req: pb::QueryRequest) -> Result<pb::QueryResponse, ClientError> {
        Ok(self.inner.query(self.call.request(req)).await?.into_inner())
    }

    /// Swaps a library in (`library` None: the default; `path` None: its current file).
    pub async fn reload(&mut self, library: Option<&str>, path: Option<&str>) -> Result<pb::ReloadResponse, ClientError> {
        self.reload_with(pb::ReloadRequest { library: library.unwrap_or_default().to_string(), path: path.unwrap_or_default().to_string(), force: false }).await
    }

    /// A Reload as given (e.g. with `force` to swap in a library of another kind).
    pub async fn reload_with(&mut self, req: pb::ReloadRequest) -> Result<pb::ReloadResponse, ClientError> {
        let mut req = tonic::Request::new(req);
        self.call.apply(&mut req, &self.call.reload_timeout);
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
    /// Connects to `host:port` with the default options.
    pub fn connect(addr: &str) -> Result<Self, ClientError> {
        Self::connect_with(addr, &ClientOptions::default())
    }

    /// Connects with options (deadlines, token).
    pub fn connect_with(addr: &str, options: &ClientOptions) -> Result<Self, ClientError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("memmo-client")
            .enable_all()
            .build()
            .map_err(|e| ClientError::Runtime(e.to_string()))?;
        let client = rt.block_on(MemoryClient::connect_with(addr, options))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use prost::bytes::{Buf, Bytes};
    use prost::Message;
    use rand::{Rng, SeedableRng};

    fn random_response(rng: &mut impl Rng) -> pb::QueryResponse {
        let mut v = |n: usize| -> Vec<f64> { (0..n).map(|_| rng.random_range(-1e3..1e3)).collect() };
        let (xs, us, tw) = (v(121), v(60), v(3));
        pb::QueryResponse {
            library: "arm".into(),
            generation: 3,
            nx: 12,
            nu: 6,
            horizon: 10,
            xs,
            us,
            cost: 1.5,
            neighbour: 42,
            distance: 0.25,
            candidates: vec![pb::Candidate { id: 42, distance: 0.25, cost: 1.5 }],
            timings: Some(pb::Timings { lookup_s: 1e-6, refine_s: 2e-3, total_s: 2.1e-3, queue_s: 0.0, server_s: 2.2e-3 }),
            target_world: tw,
            min_clearance: Some(0.3),
            ..Default::default()
        }
    }

    /// A buffer that hands out its bytes in chunks split at `cuts`, so that values straddle
    /// chunk boundaries as they may in a body received in several DATA frames.
    fn chunked(bytes: &[u8], cuts: &[usize]) -> impl Buf {
        let mut parts: Vec<Bytes> = Vec::new();
        let mut start = 0;
        for &c in cuts.iter().chain(std::iter::once(&bytes.len())) {
            let c = c.clamp(start, bytes.len());
            parts.push(Bytes::copy_from_slice(&bytes[start..c]));
            start = c;
        }
        parts.into_iter().fold(Box::new(Bytes::new()) as Box<dyn Buf>, |acc, p| Box::new(acc.chain(p)))
    }

    #[test]
    fn bulk_decoding_matches_prost_on_random_and_chunked_messages() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for round in 0..200 {
            let m = random_response(&mut rng);
            let bytes = m.encode_to_vec();
            let mut cuts: Vec<usize> = (0..rng.random_range(0..6)).map(|_| rng.random_range(0..bytes.len())).collect();
            cuts.sort_unstable();
            let ours = BulkQueryResponse::decode(chunked(&bytes, &cuts)).unwrap().0;
            let theirs = pb::QueryResponse::decode(chunked(&bytes, &cuts)).unwrap();
            assert_eq!(ours, theirs, "round {round}, cuts {cuts:?}");
            assert_eq!(ours, m);
        }
    }

    #[test]
    fn unpacked_and_split_fields_decode_like_prost() {
        use prost::encoding::{encode_key, WireType};
        // xs sent unpacked (one key per value), us packed in two runs: both are conformant
        let mut buf = Vec::new();
        for x in [1.0, -2.5, 3.25] {
            encode_key(XS_FIELD, WireType::SixtyFourBit, &mut buf);
            buf.extend_from_slice(&f64::to_le_bytes(x));
        }
        for run in [[4.0, 5.0], [6.0, 7.0]] {
            prost::encoding::double::encode_packed(US_FIELD, &run, &mut buf);
        }
        let ours = BulkQueryResponse::decode(&buf[..]).unwrap().0;
        assert_eq!(ours, pb::QueryResponse::decode(&buf[..]).unwrap());
        assert_eq!((ours.xs, ours.us), (vec![1.0, -2.5, 3.25], vec![4.0, 5.0, 6.0, 7.0]));
    }

    #[test]
    fn malformed_trajectories_are_errors_as_with_prost() {
        use prost::encoding::{encode_key, encode_varint, WireType};
        let good = random_response(&mut rand_chacha::ChaCha8Rng::seed_from_u64(5)).encode_to_vec();
        // every truncation of a valid message: both decoders fail or both give the same value
        for cut in 0..good.len() {
            let (a, b) = (BulkQueryResponse::decode(&good[..cut]).map(|m| m.0), pb::QueryResponse::decode(&good[..cut]));
            assert_eq!(a.is_ok(), b.is_ok(), "cut at {cut}");
            if let (Ok(a), Ok(b)) = (a, b) {
                assert_eq!(a, b);
            }
        }
        // a packed run whose length is not a multiple of 8, or longer than the message
        for (len, extra) in [(12u64, 12usize), (16, 8)] {
            let mut buf = Vec::new();
            encode_key(XS_FIELD, WireType::LengthDelimited, &mut buf);
            encode_varint(len, &mut buf);
            buf.extend(std::iter::repeat_n(0u8, extra));
            assert!(BulkQueryResponse::decode(&buf[..]).is_err(), "len {len}, {extra} bytes");
            assert!(pb::QueryResponse::decode(&buf[..]).is_err());
        }
    }
}
