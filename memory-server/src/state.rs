//! The live state of a server: its libraries (swappable), the refinement pool and the metrics.

use super::auth::Token;
use super::config::{LibrarySpec, ServerConfig};
use super::metrics::{Gauges, Metrics};
use super::pool::WorkerPool;
use super::reload::Reloader;
use memmo_memory::error::MemoryError;
use memmo_memory::memory::{Memory, MemoryOptions, StoredTrajectory};
use memmo_memory::refine::Refiner;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// One served library: an immutable memory. A reload builds a new one and swaps the `Arc`, so
/// requests that already hold the old one finish on it.
#[derive(Debug)]
pub struct Loaded {
    /// Name used in requests.
    pub name: String,
    /// File it was loaded from.
    pub path: PathBuf,
    /// The memory.
    pub memory: Arc<Memory>,
    /// 1 at start, +1 per successful reload.
    pub generation: u64,
    /// Unix time of the load.
    pub loaded_unix_s: f64,
    /// Seconds the load took.
    pub load_s: f64,
}

/// Builds `n` refiners in the memory's pool now, so the first queries after a start or a reload
/// do not pay for building the OCP (the pool keeps every refiner it made).
fn prewarm(memory: &Memory, n: usize) -> Result<(), MemoryError> {
    fn nest(m: &Memory, left: usize) -> Result<(), MemoryError> {
        if left == 0 {
            return Ok(());
        }
        // Holding a refiner while asking for the next forces the pool to build a new one.
        m.with_refiner(|_r: &mut Refiner| nest(m, left - 1))
    }
    nest(memory, n)
}

/// Opens a library file as a memory returning its `trajectory` rows and prepares `refiners`
/// refiners (blocking).
pub fn load_library(name: &str, path: &Path, generation: u64, refiners: usize, trajectory: StoredTrajectory) -> Result<Loaded, MemoryError> {
    let t = Instant::now();
    let memory = Memory::open(path, &MemoryOptions { trajectory, ..MemoryOptions::default() })?;
    prepare(name, path, memory, generation, refiners, t)
}

/// A served library from an opened memory: `refiners` refiners built now (blocking); the load
/// time counts from `started`.
pub fn prepare(name: &str, path: &Path, memory: Memory, generation: u64, refiners: usize, started: Instant) -> Result<Loaded, MemoryError> {
    prewarm(&memory, refiners)?;
    Ok(Loaded {
        name: name.to_string(),
        path: path.to_path_buf(),
        memory: Arc::new(memory),
        generation,
        loaded_unix_s: SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0),
        load_s: started.elapsed().as_secs_f64(),
    })
}

/// Limits applied to every query.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Largest `refine_iters`.
    pub max_refine_iters: usize,
    /// Largest request message.
    pub max_message_bytes: usize,
}

/// Everything the handlers share.
#[derive(Debug)]
pub struct AppState {
    libraries: RwLock<Vec<Arc<Loaded>>>,
    /// Refinement workers and queue.
    pub pool: WorkerPool,
    /// Counters and histograms.
    pub metrics: Metrics,
    serving: AtomicBool,
    /// Per-query limits.
    pub limits: Limits,
    /// Serialises reloads and bounds their time.
    pub reloader: Reloader,
    /// Per library, the directory its reloads may read from (canonical).
    reload_dirs: Vec<(String, PathBuf)>,
    /// The shared secret that Query, Info and Reload need (None: no token).
    pub token: Option<Token>,
    /// Deadline of a query that brings none.
    pub request_timeout: Duration,
    /// Log every request.
    pub verbose: bool,
    started: Instant,
}

impl AppState {
    /// Loads every library of the configuration (all must load) and starts the pool.
    pub fn new(config: &ServerConfig) -> Result<Self, super::ServerError> {
        let mut libraries = Vec::with_capacity(config.libraries.len());
        let mut reload_dirs = Vec::with_capacity(config.libraries.len());
        let canonical_dir = |what: &str, d: &Path| match std::fs::canonicalize(d) {
            Ok(c) if c.is_dir() => Ok(c),
            Ok(_) => Err(super::ServerError::Config(format!("{what} {} is not a directory", d.display()))),
            Err(e) => Err(super::ServerError::Config(format!("{what} {}: {e}", d.display()))),
        };
        let library_dir = config.library_dir.as_deref().map(|d| canonical_dir("--library-dir", d)).transpose()?;
        for LibrarySpec { name, path } in &config.libraries {
            let l = load_library(name, path, 1, config.workers, config.trajectory).map_err(|e| super::ServerError::Library {
                name: name.clone(),
                path: path.clone(),
                source: Box::new(e),
            })?;
            // Without --library-dir a library is reloaded from the directory it was served from.
            let dir = match &library_dir {
                Some(d) => d.clone(),
                None => canonical_dir("the directory of", path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")))?,
            };
            reload_dirs.push((name.clone(), dir));
            libraries.push(Arc::new(l));
        }
        // Unknown CPUs (the call failed, or off Linux) leave the workers unbound.
        let cpus = config.pin_workers.plan(config.workers, &super::sched::allowed_cpus().unwrap_or_default());
        Ok(Self {
            libraries: RwLock::new(libraries),
            pool: WorkerPool::with_cpus(config.workers, config.queue, cpus).map_err(super::ServerError::Io)?,
            metrics: Metrics::default(),
            serving: AtomicBool::new(true),
            limits: Limits { max_refine_iters: config.max_refine_iters, max_message_bytes: config.max_message_bytes },
            reloader: Reloader::new(config.reload_timeout),
            reload_dirs,
            token: config.token.clone(),
            request_timeout: config.request_timeout,
            verbose: config.verbose,
            started: Instant::now(),
        })
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Vec<Arc<Loaded>>> {
        // The lock is only held to clone or swap an Arc: nothing can panic under it.
        self.libraries.read().unwrap_or_else(|p| p.into_inner())
    }

    /// The library of a request (`""`: the default one).
    pub fn library(&self, name: &str) -> Option<Arc<Loaded>> {
        let libs = self.read();
        if name.is_empty() {
            libs.first().cloned()
        } else {
            libs.iter().find(|l| l.name == name).cloned()
        }
    }

    /// The directory the reloads of a library may read from.
    pub fn reload_dir(&self, name: &str) -> Option<&Path> {
        self.reload_dirs.iter().find(|(n, _)| n == name).map(|(_, d)| d.as_path())
    }

    /// Every library, the default first.
    pub fn libraries(&self) -> Vec<Arc<Loaded>> {
        self.read().clone()
    }

    /// Replaces a library by name (a no-op if it vanished, which cannot happen today: the set
    /// of names is fixed at start).
    pub fn swap(&self, new: Loaded) -> Arc<Loaded> {
        let new = Arc::new(new);
        let mut libs = self.libraries.write().unwrap_or_else(|p| p.into_inner());
        if let Some(slot) = libs.iter_mut().find(|l| l.name == new.name) {
            *slot = new.clone();
        }
        new
    }

    /// Whether queries are accepted.
    pub fn serving(&self) -> bool {
        self.serving.load(Ordering::SeqCst)
    }

    /// Stops accepting queries (draining).
    pub fn stop_serving(&self) {
        self.serving.store(false, Ordering::SeqCst);
    }

    /// Seconds since start.
    pub fn uptime_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// The live values for a metrics scrape.
    pub fn gauges(&self) -> Gauges {
        Gauges {
            queue_depth: self.pool.queue_depth(),
            queue_capacity: self.pool.capacity(),
            workers: self.pool.workers(),
            busy_workers: self.pool.busy(),
            serving: self.serving(),
            libraries: self.read().iter().map(|l| (l.name.clone(), l.generation, l.memory.len())).collect(),
        }
    }
}
