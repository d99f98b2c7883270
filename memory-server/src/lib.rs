//! The memory of motion as a gRPC service (thesis Fig. 7.2: the memory runs beside the MPC and
//! answers its `(x0, r*)` with a refined warm start), its client and the load tools' pieces. The
//! memory itself (lookup, refinement, acceptance) is the `memmo-memory` crate.
//!
//! Architecture: a tokio front end decodes and validates requests; each admitted query becomes
//! a job on a fixed pool of refinement threads behind a bounded queue ([`pool`]); a full queue
//! is answered at once with RESOURCE_EXHAUSTED. Libraries are immutable [`memmo_memory::Memory`]s
//! behind an `Arc` that [`MemoryServiceImpl`] swaps on reload, so in-flight requests finish on
//! the library they started with. Shutdown stops admitting queries, lets every admitted one
//! finish (bounded by the drain timeout), then joins the workers.
//!
//! ```no_run
//! # async fn f() -> Result<(), Box<dyn std::error::Error>> {
//! use memmo_memory_server::{config::{LibrarySpec, ServerConfig}, client::{MemoryClient, RemoteQuery}};
//! let lib = LibrarySpec { name: "arm".into(), path: "out/library/talos-arm6-avoid.parquet".into() };
//! let server = memmo_memory_server::start(ServerConfig::loopback(vec![lib], 2, 8)).await?;
//! let mut client = MemoryClient::connect(&server.grpc.to_string()).await?;
//! let answer = client.query(&RemoteQuery::new(&[0.65, 0.45, 0.0])).await?;
//! println!("neighbour {} cost {}", answer.neighbour, answer.cost);
//! server.shutdown().await?;
//! # Ok(()) }
//! ```

#![warn(missing_docs)]

pub mod auth;
pub mod client;
pub mod coalesce;
pub mod config;
pub mod http;
pub mod limits;
pub mod metrics;
pub mod pool;
pub mod probes;
pub mod reload;
pub mod sched;
pub mod service;
pub mod state;
mod status_map;

/// Code generated from `proto/memmo_memory.proto`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod proto {
    tonic::include_proto!("memmo.memory.v1");
}

pub use service::MemoryServiceImpl;

use config::ServerConfig;
use proto::memory_service_server::MemoryServiceServer;
use state::AppState;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use thiserror::Error;
use tokio::net::TcpListener;
use tokio::sync::{oneshot, watch};

/// What can stop a server from starting or running.
#[derive(Debug, Error)]
pub enum ServerError {
    /// Bad flags, environment or config file.
    #[error("configuration: {0}")]
    Config(String),
    /// A library did not load (the server does not start without all of them).
    #[error("library '{name}' ({}): {source}", path.display())]
    Library {
        /// Its name.
        name: String,
        /// Its file.
        path: PathBuf,
        /// Why (boxed: keeps every `Result<_, ServerError>` small).
        #[source]
        source: Box<memmo_memory::MemoryError>,
    },
    /// An address could not be bound.
    #[error("cannot listen on {addr} ({what}): {source}")]
    Bind {
        /// "gRPC" or "metrics".
        what: &'static str,
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Threads could not be started, and other I/O failures.
    #[error("{0}")]
    Io(std::io::Error),
    /// The gRPC transport failed.
    #[error("gRPC transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// A background task failed.
    #[error("{0}")]
    Task(String),
    /// The reflection service could not be built from the descriptor set.
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
}

/// What a started server is bound to: the addresses it actually listens on (the ports are
/// known once bound: port 0 in the configuration picks a free one), and its workers' CPUs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BoundAddrs {
    /// gRPC.
    pub grpc: SocketAddr,
    /// Prometheus metrics (None when disabled).
    pub metrics: Option<SocketAddr>,
    /// The CPU of each refinement worker (None: unbound; see [`sched::Pinning`]).
    pub worker_cpus: Option<Vec<usize>>,
}

async fn bind(what: &'static str, addr: SocketAddr) -> Result<TcpListener, ServerError> {
    TcpListener::bind(addr).await.map_err(|source| ServerError::Bind { what, addr, source })
}

/// Loads the libraries, binds, calls `ready` with the bound addresses, and serves until
/// `shutdown` resolves; then drains (see the module docs) and returns.
pub async fn serve(config: ServerConfig, shutdown: impl Future<Output = ()> + Send + 'static, ready: impl FnOnce(BoundAddrs)) -> Result<(), ServerError> {
    let cfg = config.clone();
    let state = Arc::new(tokio::task::spawn_blocking(move || AppState::new(&cfg)).await.map_err(|e| ServerError::Task(e.to_string()))??);
    let grpc = bind("gRPC", config.listen).await?;
    let grpc_addr = grpc.local_addr().map_err(ServerError::Io)?;
    let (metrics_task, metrics_addr) = match config.metrics {
        Some(a) => {
            let l = bind("metrics", a).await?;
            let addr = l.local_addr().map_err(ServerError::Io)?;
            (Some(tokio::spawn(http::serve_metrics(l, state.clone(), config.metrics_connections))), Some(addr))
        }
        None => (None, None),
    };
    let svc_impl = MemoryServiceImpl::new(state.clone());
    let sighup_task = if config.reload_on_sighup { spawn_sighup_reload(svc_impl.clone()) } else { None };
    let svc = MemoryServiceServer::new(svc_impl).max_decoding_message_size(config.max_message_bytes);
    let (health, health_svc) = probes::Health::new().await;
    let (reflection_v1, reflection_v1alpha) = probes::reflection()?;
    ready(BoundAddrs { grpc: grpc_addr, metrics: metrics_addr, worker_cpus: state.pool.cpus().map(<[usize]>::to_vec) });

    let (drain_tx, mut drain_rx) = watch::channel(false);
    let st = state.clone();
    let signal = async move {
        shutdown.await;
        // From here on queries are refused (UNAVAILABLE); admitted ones run to completion.
        st.stop_serving();
        health.draining().await;
        tracing::info!("draining ({} running, {} queued)", st.pool.busy(), st.pool.queue_depth());
        let _ = drain_tx.send(true);
    };
    let incoming =
        tokio_stream::StreamExt::map(tonic::transport::server::TcpIncoming::from(grpc).with_nodelay(Some(true)), |s| s.map(coalesce::CoalescingIo::new));
    let server = limits::server_builder(&config)
        .layer(status_map::StatusMapLayer::new(state.clone()))
        .add_service(svc)
        .add_service(health_svc)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .serve_with_incoming_shutdown(incoming, signal);
    let drain_timeout = config.drain_timeout;
    let drain_deadline = async move {
        if drain_rx.wait_for(|v| *v).await.is_err() {
            std::future::pending::<()>().await;
        }
        tokio::time::sleep(drain_timeout).await;
    };
    let result = tokio::select! {
        r = server => r.map_err(ServerError::from),
        _ = drain_deadline => {
            tracing::warn!("drain timeout ({:.1} s) reached with requests in flight", drain_timeout.as_secs_f64());
            Ok(())
        }
    };
    if let Some(t) = metrics_task {
        t.abort();
    }
    if let Some(t) = sighup_task {
        t.abort();
    }
    // Every admitted job has answered (or the drain timed out): join the workers off the runtime.
    let st = state.clone();
    tokio::task::spawn_blocking(move || st.pool.close_and_join()).await.map_err(|e| ServerError::Task(e.to_string()))?;
    result
}

#[cfg(unix)]
fn spawn_sighup_reload(svc: MemoryServiceImpl) -> Option<tokio::task::JoinHandle<()>> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut hup = signal(SignalKind::hangup()).ok()?;
    Some(tokio::spawn(async move {
        while hup.recv().await.is_some() {
            for line in service::reload_all(&svc).await {
                tracing::info!("SIGHUP reload {line}");
            }
        }
    }))
}

#[cfg(not(unix))]
fn spawn_sighup_reload(_svc: MemoryServiceImpl) -> Option<tokio::task::JoinHandle<()>> {
    None
}

/// Resolves on SIGTERM or SIGINT (Ctrl-C).
pub async fn termination_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match (signal(SignalKind::terminate()), signal(SignalKind::interrupt())) {
            (Ok(mut term), Ok(mut int)) => {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = int.recv() => {}
                }
            }
            _ => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// A server running on the current tokio runtime (tests, benchmarks, embedding).
#[derive(Debug)]
pub struct ServerHandle {
    /// gRPC address.
    pub grpc: SocketAddr,
    /// Metrics address.
    pub metrics: Option<SocketAddr>,
    stop: Option<oneshot::Sender<()>>,
    join: tokio::task::JoinHandle<Result<(), ServerError>>,
}

/// Starts a server in the background; returns once it listens (or failed to start).
pub async fn start(config: ServerConfig) -> Result<ServerHandle, ServerError> {
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let (ready_tx, ready_rx) = oneshot::channel::<BoundAddrs>();
    let join = tokio::spawn(serve(
        config,
        async move {
            let _ = stop_rx.await;
        },
        move |b| {
            let _ = ready_tx.send(b);
        },
    ));
    match ready_rx.await {
        Ok(b) => Ok(ServerHandle { grpc: b.grpc, metrics: b.metrics, stop: Some(stop_tx), join }),
        Err(_) => match join.await {
            Ok(Err(e)) => Err(e),
            Ok(Ok(())) => Err(ServerError::Task("the server stopped before listening".into())),
            Err(e) => Err(ServerError::Task(e.to_string())),
        },
    }
}

impl ServerHandle {
    /// Graceful shutdown: drains in-flight requests, then returns the server's result.
    pub async fn shutdown(mut self) -> Result<(), ServerError> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        match (&mut self.join).await {
            Ok(r) => r,
            Err(e) => Err(ServerError::Task(e.to_string())),
        }
    }
}
