//! Server configuration: command-line flags, `MEMMO_SERVER_*` environment variables and an
//! optional TOML file, in that order of precedence (a flag beats the environment, which beats
//! the file, which beats the defaults).

use super::ServerError;
use clap::Parser;
use serde::Deserialize;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Default gRPC address.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:50051";
/// Default metrics address.
pub const DEFAULT_METRICS: &str = "127.0.0.1:9464";
/// Default cap on FDDP iterations per query (a worker is held about 1 ms per iteration on the
/// 6-DoF arm; a request for a full solve belongs in-process, not on the shared service).
pub const DEFAULT_MAX_REFINE_ITERS: usize = 100;
/// Default largest request message.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 1 << 20;
/// Default deadline of a query that brings none (a refinement takes milliseconds: a query
/// still running after this is stuck behind a backlog and its caller has long moved on).
pub const DEFAULT_REQUEST_TIMEOUT: Duration = Duration::from_secs(30);
/// Default cap on concurrent HTTP/2 streams per connection (a controller has one or two in
/// flight; the queue, not a single connection, is where load waits).
pub const DEFAULT_MAX_STREAMS: u32 = 64;
/// Default HTTP/2 keepalive: a ping after this much silence, and the connection is dropped
/// when the ping is not answered within [`KEEPALIVE_TIMEOUT`] (a peer that vanished without a
/// FIN does not hold its connection forever).
pub const DEFAULT_KEEPALIVE: Duration = Duration::from_secs(60);
/// How long a keepalive ping may go unanswered.
pub const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(20);
/// Default cap on open connections to the metrics endpoint.
pub const DEFAULT_METRICS_CONNECTIONS: usize = 8;

/// `memory-server`: the memory of motion as a gRPC service.
#[derive(Parser, Debug, Clone, Default)]
#[command(name = "memory-server", version, about = "The memory of motion as a gRPC service (thesis Fig. 7.2, Alg. 3)")]
pub struct Args {
    /// Library to serve, `FILE` or `NAME=FILE` (repeatable; the name defaults to the file stem;
    /// the first is the default library). Env: comma-separated.
    #[arg(long = "library", env = "MEMMO_SERVER_LIBRARY", value_delimiter = ',')]
    pub libraries: Vec<String>,
    /// gRPC address [default: 127.0.0.1:50051; port 0 picks a free port].
    #[arg(long, env = "MEMMO_SERVER_LISTEN")]
    pub listen: Option<String>,
    /// Prometheus metrics address, or `off` [default: 127.0.0.1:9464].
    #[arg(long, env = "MEMMO_SERVER_METRICS")]
    pub metrics: Option<String>,
    /// Refinement worker threads [default: the number of cores].
    #[arg(long, env = "MEMMO_SERVER_WORKERS")]
    pub workers: Option<usize>,
    /// Threads of the async front end (decoding, validation, HTTP/2) [default: 1]. One
    /// thread runs the front end on a single-threaded runtime: no hand-offs between front-end
    /// threads, the cheapest per request; more only help past several thousand requests per
    /// second.
    #[arg(long, env = "MEMMO_SERVER_IO_THREADS")]
    pub io_threads: Option<usize>,
    /// Scheduling policy of the front-end threads, `batch` or `normal` [default: batch]: under
    /// `batch` (Linux SCHED_BATCH) a request or a finished refinement does not preempt a busy
    /// worker; the front end handles what arrived at the next scheduling point, which halves
    /// its cost per request at saturation (see `memmo_memory_server::sched`).
    #[arg(long, env = "MEMMO_SERVER_IO_POLICY")]
    pub io_policy: Option<String>,
    /// Bind the refinement workers to cores, `auto`, `on` or `off` [default: auto: bound
    /// when there are as many workers as CPUs the server may use, as with the default worker
    /// count]. Bound workers are not moved away from their caches when the front end runs.
    #[arg(long, env = "MEMMO_SERVER_PIN_WORKERS")]
    pub pin_workers: Option<String>,
    /// Queries that may wait for a worker before new ones are refused with RESOURCE_EXHAUSTED
    /// [default: 4 x workers].
    #[arg(long, env = "MEMMO_SERVER_QUEUE")]
    pub queue: Option<usize>,
    /// Largest `refine_iters` a query may ask for [default: 100].
    #[arg(long, env = "MEMMO_SERVER_MAX_REFINE_ITERS")]
    pub max_refine_iters: Option<usize>,
    /// Largest request message in bytes [default: 1048576].
    #[arg(long, env = "MEMMO_SERVER_MAX_MESSAGE_BYTES")]
    pub max_message_bytes: Option<usize>,
    /// Seconds to wait for in-flight requests after SIGTERM/SIGINT [default: 30].
    #[arg(long, env = "MEMMO_SERVER_DRAIN_TIMEOUT")]
    pub drain_timeout: Option<f64>,
    /// Directory that `Reload` may read library files from (relative request paths are taken
    /// in it) [default: the directory each library was served from].
    #[arg(long, env = "MEMMO_SERVER_LIBRARY_DIR")]
    pub library_dir: Option<PathBuf>,
    /// File holding a shared-secret token: Query, Info and Reload then need the metadata
    /// `authorization: Bearer TOKEN` (Health, grpc.health.v1, reflection and metrics stay
    /// open) [default: no token].
    #[arg(long, env = "MEMMO_SERVER_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Seconds a reload may spend loading before it is refused [default: 60].
    #[arg(long, env = "MEMMO_SERVER_RELOAD_TIMEOUT")]
    pub reload_timeout: Option<f64>,
    /// Deadline in seconds of a query that brings none [default: 30].
    #[arg(long, env = "MEMMO_SERVER_REQUEST_TIMEOUT")]
    pub request_timeout: Option<f64>,
    /// Concurrent HTTP/2 streams per connection [default: 64].
    #[arg(long, env = "MEMMO_SERVER_MAX_STREAMS")]
    pub max_streams: Option<u32>,
    /// Seconds of silence before an HTTP/2 keepalive ping, 0 for none [default: 60; a ping
    /// unanswered for 20 s drops the connection].
    #[arg(long, env = "MEMMO_SERVER_KEEPALIVE")]
    pub keepalive: Option<f64>,
    /// Open connections the metrics endpoint serves at once (more wait) [default: 8].
    #[arg(long, env = "MEMMO_SERVER_METRICS_CONNECTIONS")]
    pub metrics_connections: Option<usize>,
    /// The libraries' stored trajectory the memory refines, `optimized` (the plan solved
    /// offline, where a row has one) or `planned` [default: optimized].
    #[arg(long, env = "MEMMO_SERVER_TRAJECTORY")]
    pub trajectory: Option<String>,
    /// TOML file with the same keys (`library = ["a.parquet", "b=b.parquet"]`, `listen`,
    /// `metrics`, `workers`, `io_threads`, `io_policy`, `pin_workers`, `queue`, `max_refine_iters`,
    /// `max_message_bytes`, `drain_timeout`, `library_dir`, `token_file`, `reload_timeout`,
    /// `request_timeout`, `max_streams`, `keepalive`, `metrics_connections`, `trajectory`; paths
    /// relative to the file).
    #[arg(long, env = "MEMMO_SERVER_CONFIG")]
    pub config: Option<PathBuf>,
    /// Log every request to stderr.
    #[arg(long, env = "MEMMO_SERVER_VERBOSE")]
    pub verbose: bool,
}

/// The TOML configuration file.
#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    #[serde(default)]
    library: Vec<String>,
    listen: Option<String>,
    metrics: Option<String>,
    workers: Option<usize>,
    io_threads: Option<usize>,
    io_policy: Option<String>,
    pin_workers: Option<String>,
    queue: Option<usize>,
    max_refine_iters: Option<usize>,
    max_message_bytes: Option<usize>,
    drain_timeout: Option<f64>,
    library_dir: Option<PathBuf>,
    token_file: Option<PathBuf>,
    reload_timeout: Option<f64>,
    request_timeout: Option<f64>,
    max_streams: Option<u32>,
    keepalive: Option<f64>,
    metrics_connections: Option<usize>,
    trajectory: Option<String>,
    verbose: Option<bool>,
}

/// A library to serve.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LibrarySpec {
    /// Name used in requests.
    pub name: String,
    /// Parquet file.
    pub path: PathBuf,
}

/// The resolved configuration.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Libraries, the default first.
    pub libraries: Vec<LibrarySpec>,
    /// gRPC address.
    pub listen: SocketAddr,
    /// Metrics address (None: no metrics endpoint).
    pub metrics: Option<SocketAddr>,
    /// Worker threads.
    pub workers: usize,
    /// Front-end threads of the binary's runtime (1: a single-threaded runtime). Embedded
    /// servers ([`super::start`]) run on their caller's runtime and ignore it.
    pub io_threads: usize,
    /// Scheduling policy the binary gives its front-end threads (embedded servers leave their
    /// caller's threads alone).
    pub io_policy: super::sched::Policy,
    /// Whether the refinement workers are bound to cores.
    pub pin_workers: super::sched::Pinning,
    /// Queue capacity.
    pub queue: usize,
    /// Largest `refine_iters`.
    pub max_refine_iters: usize,
    /// Largest request message.
    pub max_message_bytes: usize,
    /// Drain timeout.
    pub drain_timeout: Duration,
    /// Log every request.
    pub verbose: bool,
    /// Reload every library from its path on SIGHUP (the binary; not for embedded servers,
    /// where the signal belongs to the host process).
    pub reload_on_sighup: bool,
    /// Directory reloads may read from (None: each library's own directory).
    pub library_dir: Option<PathBuf>,
    /// The shared secret Query, Info and Reload need (None: no token).
    pub token: Option<super::auth::Token>,
    /// Load time limit of a reload.
    pub reload_timeout: Duration,
    /// Deadline of a query that brings none.
    pub request_timeout: Duration,
    /// Concurrent HTTP/2 streams per connection.
    pub max_streams: u32,
    /// HTTP/2 keepalive interval (None: no pings).
    pub keepalive: Option<Duration>,
    /// Open connections of the metrics endpoint.
    pub metrics_connections: usize,
    /// The stored trajectory the memories return (a reload keeps the served one's).
    pub trajectory: memmo_memory::StoredTrajectory,
}

impl ServerConfig {
    /// A configuration with the defaults for these libraries, listening on free loopback ports
    /// (used by tests and benchmarks).
    pub fn loopback(libraries: Vec<LibrarySpec>, workers: usize, queue: usize) -> Self {
        Self {
            libraries,
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            metrics: Some(SocketAddr::from(([127, 0, 0, 1], 0))),
            workers,
            io_threads: 1,
            io_policy: super::sched::Policy::default(),
            pin_workers: super::sched::Pinning::default(),
            queue,
            max_refine_iters: DEFAULT_MAX_REFINE_ITERS,
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            drain_timeout: Duration::from_secs(30),
            verbose: false,
            reload_on_sighup: false,
            library_dir: None,
            token: None,
            reload_timeout: super::reload::DEFAULT_RELOAD_TIMEOUT,
            request_timeout: DEFAULT_REQUEST_TIMEOUT,
            max_streams: DEFAULT_MAX_STREAMS,
            keepalive: Some(DEFAULT_KEEPALIVE),
            metrics_connections: DEFAULT_METRICS_CONNECTIONS,
            trajectory: memmo_memory::StoredTrajectory::default(),
        }
    }
}

fn config_err(msg: impl Into<String>) -> ServerError {
    ServerError::Config(msg.into())
}

/// Parses `host:port` (a name such as `localhost` is resolved).
pub fn parse_addr(what: &str, s: &str) -> Result<SocketAddr, ServerError> {
    if let Ok(a) = s.parse::<SocketAddr>() {
        return Ok(a);
    }
    s.to_socket_addrs().map_err(|e| config_err(format!("{what} '{s}': {e}")))?.next().ok_or_else(|| config_err(format!("{what} '{s}' resolves to no address")))
}

/// Parses `FILE` or `NAME=FILE`.
pub fn parse_library(s: &str) -> Result<LibrarySpec, ServerError> {
    let s = s.trim();
    let (name, path) = match s.split_once('=') {
        Some((n, p)) if !n.is_empty() && !n.contains('/') => (n.to_string(), PathBuf::from(p)),
        _ => {
            let p = PathBuf::from(s);
            let stem = p.file_stem().and_then(|x| x.to_str()).map(str::to_string).unwrap_or_default();
            (stem, p)
        }
    };
    if name.is_empty() || path.as_os_str().is_empty() {
        return Err(config_err(format!("--library '{s}': expected FILE or NAME=FILE")));
    }
    Ok(LibrarySpec { name, path })
}

/// A number of seconds in `0..max` (`what` names the flag).
fn seconds(what: &str, v: f64, max: f64) -> Result<Duration, ServerError> {
    if !(0.0..max).contains(&v) {
        return Err(config_err(format!("{what} must be a number of seconds in 0..{max}, got {v}")));
    }
    Ok(Duration::from_secs_f64(v))
}

fn read_file_config(path: &Path) -> Result<FileConfig, ServerError> {
    let text = std::fs::read_to_string(path).map_err(|e| config_err(format!("config {}: {e}", path.display())))?;
    toml::from_str(&text).map_err(|e| config_err(format!("config {}: {}", path.display(), e.message())))
}

impl Args {
    /// Merges flags/environment with the config file and the defaults, and validates.
    pub fn resolve(self) -> Result<ServerConfig, ServerError> {
        let file = match &self.config {
            Some(p) => read_file_config(p)?,
            None => FileConfig::default(),
        };
        // Library paths of a config file are relative to the file.
        let base = self.config.as_deref().and_then(Path::parent).map(Path::to_path_buf).unwrap_or_default();
        let libraries: Vec<LibrarySpec> = if self.libraries.is_empty() {
            file.library
                .iter()
                .map(|s| {
                    parse_library(s).map(|mut l| {
                        if l.path.is_relative() {
                            l.path = base.join(&l.path);
                        }
                        l
                    })
                })
                .collect::<Result<_, _>>()?
        } else {
            self.libraries.iter().map(|s| parse_library(s)).collect::<Result<_, _>>()?
        };
        if libraries.is_empty() {
            return Err(config_err("no library: pass --library FILE (or MEMMO_SERVER_LIBRARY, or `library = [...]` in --config)"));
        }
        for (i, l) in libraries.iter().enumerate() {
            if libraries[..i].iter().any(|o| o.name == l.name) {
                return Err(config_err(format!("two libraries are named '{}'; use NAME=FILE", l.name)));
            }
        }
        let listen = parse_addr("--listen", self.listen.as_deref().or(file.listen.as_deref()).unwrap_or(DEFAULT_LISTEN))?;
        let metrics = match self.metrics.as_deref().or(file.metrics.as_deref()).unwrap_or(DEFAULT_METRICS) {
            "off" | "none" | "" => None,
            s => Some(parse_addr("--metrics", s)?),
        };
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let workers = self.workers.or(file.workers).unwrap_or(cores);
        if workers == 0 || workers > 1024 {
            return Err(config_err(format!("--workers must be in 1..=1024, got {workers}")));
        }
        let io_threads = self.io_threads.or(file.io_threads).unwrap_or(1);
        if io_threads == 0 || io_threads > 256 {
            return Err(config_err(format!("--io-threads must be in 1..=256, got {io_threads}")));
        }
        let io_policy = match self.io_policy.as_deref().or(file.io_policy.as_deref()) {
            Some(s) => s.parse().map_err(|e: String| config_err(format!("--io-policy: {e}")))?,
            None => super::sched::Policy::default(),
        };
        let pin_workers = match self.pin_workers.as_deref().or(file.pin_workers.as_deref()) {
            Some(s) => s.parse().map_err(|e: String| config_err(format!("--pin-workers: {e}")))?,
            None => super::sched::Pinning::default(),
        };
        let queue = self.queue.or(file.queue).unwrap_or(4 * workers);
        if queue > 1 << 20 {
            return Err(config_err(format!("--queue {queue} is unreasonably large")));
        }
        let max_refine_iters = self.max_refine_iters.or(file.max_refine_iters).unwrap_or(DEFAULT_MAX_REFINE_ITERS);
        if max_refine_iters > memmo_memory::MAX_REFINE_ITERS {
            return Err(config_err(format!("--max-refine-iters must be at most {}", memmo_memory::MAX_REFINE_ITERS)));
        }
        let max_message_bytes = self.max_message_bytes.or(file.max_message_bytes).unwrap_or(DEFAULT_MAX_MESSAGE_BYTES);
        if max_message_bytes < 1024 {
            return Err(config_err("--max-message-bytes must be at least 1024"));
        }
        let drain = self.drain_timeout.or(file.drain_timeout).unwrap_or(30.0);
        if !(0.0..1e6).contains(&drain) {
            return Err(config_err(format!("--drain-timeout must be a non-negative number of seconds, got {drain}")));
        }
        let in_file = |p: Option<PathBuf>| p.map(|p| if p.is_relative() { base.join(p) } else { p });
        let library_dir = self.library_dir.clone().or_else(|| in_file(file.library_dir.clone()));
        let token_file = self.token_file.clone().or_else(|| in_file(file.token_file.clone()));
        let token = token_file.as_deref().map(super::auth::Token::from_file).transpose().map_err(|e| config_err(e.to_string()))?;
        let reload_timeout =
            seconds("--reload-timeout", self.reload_timeout.or(file.reload_timeout).unwrap_or(super::reload::DEFAULT_RELOAD_TIMEOUT.as_secs_f64()), 1e6)?;
        let request_timeout =
            seconds("--request-timeout", self.request_timeout.or(file.request_timeout).unwrap_or(DEFAULT_REQUEST_TIMEOUT.as_secs_f64()), 1e6)?;
        if reload_timeout.is_zero() || request_timeout.is_zero() {
            return Err(config_err("--reload-timeout and --request-timeout must be positive"));
        }
        let max_streams = self.max_streams.or(file.max_streams).unwrap_or(DEFAULT_MAX_STREAMS);
        if max_streams == 0 {
            return Err(config_err("--max-streams must be at least 1"));
        }
        let keepalive = seconds("--keepalive", self.keepalive.or(file.keepalive).unwrap_or(DEFAULT_KEEPALIVE.as_secs_f64()), 1e6)?;
        let metrics_connections = self.metrics_connections.or(file.metrics_connections).unwrap_or(DEFAULT_METRICS_CONNECTIONS);
        if !(1..=1024).contains(&metrics_connections) {
            return Err(config_err(format!("--metrics-connections must be in 1..=1024, got {metrics_connections}")));
        }
        let trajectory = match self.trajectory.clone().or(file.trajectory) {
            None => memmo_memory::StoredTrajectory::default(),
            Some(t) => t.parse().map_err(|e: memmo_memory::MemoryError| config_err(format!("--trajectory: {e}")))?,
        };
        Ok(ServerConfig {
            libraries,
            listen,
            metrics,
            workers,
            io_threads,
            io_policy,
            pin_workers,
            queue,
            max_refine_iters,
            max_message_bytes,
            drain_timeout: Duration::from_secs_f64(drain),
            verbose: self.verbose || file.verbose.unwrap_or(false),
            reload_on_sighup: true,
            library_dir,
            token,
            reload_timeout,
            request_timeout,
            max_streams,
            keepalive: (!keepalive.is_zero()).then_some(keepalive),
            metrics_connections,
            trajectory,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_names() {
        assert_eq!(parse_library("out/lib/talos-arm6-avoid.parquet").unwrap().name, "talos-arm6-avoid");
        let l = parse_library("arm=/tmp/a=b.parquet").unwrap();
        assert_eq!((l.name.as_str(), l.path.to_str().unwrap()), ("arm", "/tmp/a=b.parquet"));
        // a '/' before '=' means the '=' belongs to the path
        assert_eq!(parse_library("/tmp/x=y/lib.parquet").unwrap().name, "lib");
        assert!(parse_library("").is_err());
    }

    #[test]
    fn precedence_and_validation() {
        let dir = std::env::temp_dir().join(format!("memmo-server-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("server.toml");
        std::fs::write(&f, "library = [\"a.parquet\", \"b=/abs/b.parquet\"]\nlisten = \"127.0.0.1:7000\"\nworkers = 3\nio_threads = 2\npin_workers = \"on\"\nmetrics = \"off\"\n").unwrap();
        let c = Args { config: Some(f.clone()), ..Args::default() }.resolve().unwrap();
        assert_eq!(c.libraries[0], LibrarySpec { name: "a".into(), path: dir.join("a.parquet") });
        assert_eq!(c.libraries[1].path, PathBuf::from("/abs/b.parquet"));
        assert_eq!((c.listen.port(), c.workers, c.io_threads, c.queue, c.metrics), (7000, 3, 2, 12, None));
        assert_eq!(c.pin_workers, crate::sched::Pinning::On);
        let c = Args { config: Some(f.clone()), workers: Some(5), listen: Some("127.0.0.1:0".into()), ..Args::default() }.resolve().unwrap();
        assert_eq!((c.listen.port(), c.workers, c.io_threads), (0, 5, 2));
        assert_eq!(Args { libraries: vec!["x.parquet".into()], ..Args::default() }.resolve().unwrap().io_threads, 1);
        assert!(Args { libraries: vec!["x.parquet".into()], io_threads: Some(0), ..Args::default() }.resolve().is_err());
        let lib = || vec!["x.parquet".to_string()];
        assert_eq!(Args { libraries: lib(), ..Args::default() }.resolve().unwrap().io_policy, crate::sched::Policy::Batch);
        assert_eq!(Args { libraries: lib(), io_policy: Some("normal".into()), ..Args::default() }.resolve().unwrap().io_policy, crate::sched::Policy::Normal);
        assert!(Args { libraries: lib(), io_policy: Some("fifo".into()), ..Args::default() }.resolve().is_err());
        assert_eq!(Args { libraries: lib(), ..Args::default() }.resolve().unwrap().pin_workers, crate::sched::Pinning::Auto);
        assert_eq!(Args { libraries: lib(), pin_workers: Some("off".into()), ..Args::default() }.resolve().unwrap().pin_workers, crate::sched::Pinning::Off);
        assert!(Args { libraries: lib(), pin_workers: Some("maybe".into()), ..Args::default() }.resolve().is_err());
        let c = Args { config: Some(f.clone()), ..Args::default() }.resolve().unwrap();
        assert_eq!((c.library_dir, c.token.is_none(), c.max_streams, c.keepalive), (None, true, DEFAULT_MAX_STREAMS, Some(DEFAULT_KEEPALIVE)));
        assert_eq!(
            (c.reload_timeout, c.request_timeout, c.metrics_connections),
            (crate::reload::DEFAULT_RELOAD_TIMEOUT, DEFAULT_REQUEST_TIMEOUT, DEFAULT_METRICS_CONNECTIONS)
        );
        std::fs::write(dir.join("token"), "s3cret\n").unwrap();
        std::fs::write(&f, "library = [\"a.parquet\"]\nlibrary_dir = \"libs\"\ntoken_file = \"token\"\nkeepalive = 0\nmax_streams = 8\n").unwrap();
        let c = Args { config: Some(f.clone()), reload_timeout: Some(5.0), ..Args::default() }.resolve().unwrap();
        assert_eq!((c.library_dir, c.token.is_some()), (Some(dir.join("libs")), true));
        assert!(Args { libraries: lib(), token_file: Some(dir.join("no-such-token")), ..Args::default() }.resolve().is_err());
        assert_eq!((c.keepalive, c.max_streams, c.reload_timeout), (None, 8, Duration::from_secs(5)));
        for bad in [
            Args { reload_timeout: Some(0.0), ..Args::default() },
            Args { request_timeout: Some(-1.0), ..Args::default() },
            Args { max_streams: Some(0), ..Args::default() },
            Args { metrics_connections: Some(0), ..Args::default() },
        ] {
            assert!(Args { libraries: lib(), ..bad }.resolve().is_err());
        }
        assert_eq!(c.trajectory, memmo_memory::StoredTrajectory::Optimized);
        let planned = Args { libraries: lib(), trajectory: Some("planned".into()), ..Args::default() }.resolve().unwrap();
        assert_eq!(planned.trajectory, memmo_memory::StoredTrajectory::Planned);
        let e = Args { libraries: lib(), trajectory: Some("best".into()), ..Args::default() }.resolve().unwrap_err().to_string();
        assert!(e.contains("--trajectory") && e.contains("'optimized' or 'planned'"), "{e}");
        std::fs::write(&f, "library = [\"a.parquet\"]\nbogus = 1\n").unwrap();
        assert!(Args { config: Some(f), ..Args::default() }.resolve().is_err());
        assert!(Args::default().resolve().is_err());
        assert!(Args { libraries: vec!["x.parquet".into(), "y/x.parquet".into()], ..Args::default() }.resolve().is_err());
        assert!(Args { libraries: vec!["x.parquet".into()], workers: Some(0), ..Args::default() }.resolve().is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
