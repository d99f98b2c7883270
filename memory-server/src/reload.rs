//! What a `Reload` (or SIGHUP) may load, and how: a regular file inside the library directory,
//! one load at a time with the lock held until the load ends (also when the caller went away or
//! the time limit passed: a load on a blocking thread cannot be stopped, so the next one must
//! wait for it rather than pile up), and a library of the served kind unless forced.

use memmo_datasets::LibraryMeta;
use memmo_memory::error::MemoryError;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use thiserror::Error;
use tokio::sync::{Mutex, OwnedMutexGuard};
use tonic::Code;

/// Default load time limit.
pub const DEFAULT_RELOAD_TIMEOUT: Duration = Duration::from_secs(60);

/// Why a reload was refused.
#[derive(Debug, Error)]
pub enum ReloadError {
    /// Another reload is loading.
    #[error("another reload is loading; retry when it ends")]
    Busy,
    /// The path cannot be resolved or opened.
    #[error("{path}: {source}")]
    Io {
        /// The path as resolved.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The path leads out of the library directory.
    #[error("{path} is outside the library directory {dir}")]
    OutsideDir {
        /// The resolved path.
        path: String,
        /// The directory.
        dir: String,
    },
    /// A FIFO, a device, a directory...
    #[error("{path} is not a regular file")]
    NotRegular {
        /// The resolved path.
        path: String,
    },
    /// The load did not end within the limit (it goes on in the background, holding the lock).
    #[error("loading {path} takes longer than the limit of {limit_s} s")]
    TimedOut {
        /// The resolved path.
        path: String,
        /// The limit.
        limit_s: f64,
    },
    /// The new library is of another kind than the served one.
    #[error("{path}: its {what} {new} differs from the served library's {old} (set force to swap anyway)")]
    Mismatch {
        /// The resolved path.
        path: String,
        /// Which property.
        what: &'static str,
        /// The served value.
        old: String,
        /// The new value.
        new: String,
    },
    /// The file did not load as a memory.
    #[error("{path}: {source}")]
    Load {
        /// The resolved path.
        path: String,
        /// Why (boxed: keeps the error small).
        #[source]
        source: Box<MemoryError>,
    },
    /// The loading thread failed.
    #[error("the reload task failed: {0}")]
    Task(String),
}

impl ReloadError {
    /// The gRPC status code of the refusal.
    pub fn code(&self) -> Code {
        use std::io::ErrorKind;
        match self {
            ReloadError::Busy => Code::Aborted,
            ReloadError::Io { source, .. } if source.kind() == ErrorKind::NotFound => Code::NotFound,
            ReloadError::Io { source, .. } if source.kind() == ErrorKind::PermissionDenied => Code::PermissionDenied,
            ReloadError::Io { .. } | ReloadError::NotRegular { .. } => Code::InvalidArgument,
            ReloadError::OutsideDir { .. } => Code::PermissionDenied,
            ReloadError::TimedOut { .. } => Code::DeadlineExceeded,
            ReloadError::Mismatch { .. } => Code::FailedPrecondition,
            ReloadError::Load { source, .. } => super::service::load_status(source),
            ReloadError::Task(_) => Code::Internal,
        }
    }
}

/// A library file that passed the checks, open.
#[derive(Debug)]
pub struct Opened {
    /// Its canonical path (what the server reports).
    pub path: PathBuf,
    /// The path to read it through: on Linux the open descriptor itself (`/proc/self/fd/N`),
    /// so the file that was checked is the file that is read, even if the name is replaced
    /// meanwhile.
    pub read_path: PathBuf,
    _file: std::fs::File,
}

fn io(p: &Path) -> impl FnOnce(std::io::Error) -> ReloadError + '_ {
    move |source| ReloadError::Io { path: p.display().to_string(), source }
}

/// Resolves `requested` (relative: in `dir`) and opens it if it is a regular file inside
/// `dir` (canonical). Never blocks on a FIFO: it is opened non-blocking, then refused.
pub fn open_in_dir(dir: &Path, requested: &Path) -> Result<Opened, ReloadError> {
    let joined = if requested.is_relative() { dir.join(requested) } else { requested.to_path_buf() };
    let path = std::fs::canonicalize(&joined).map_err(io(&joined))?;
    if !path.starts_with(dir) {
        return Err(ReloadError::OutsideDir { path: path.display().to_string(), dir: dir.display().to_string() });
    }
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // O_NONBLOCK: opening a FIFO without a writer returns at once; O_NOFOLLOW: a symlink
        // swapped in after the canonicalisation is not followed out of the directory.
        options.custom_flags(libc::O_NONBLOCK | libc::O_NOFOLLOW);
    }
    let file = options.open(&path).map_err(io(&path))?;
    // The descriptor's own type: a name replaced after the open does not matter.
    if !file.metadata().map_err(io(&path))?.is_file() {
        return Err(ReloadError::NotRegular { path: path.display().to_string() });
    }
    let read_path = fd_path(&file).unwrap_or_else(|| path.clone());
    Ok(Opened { path, read_path, _file: file })
}

#[cfg(target_os = "linux")]
fn fd_path(file: &std::fs::File) -> Option<PathBuf> {
    use std::os::unix::io::AsRawFd;
    let p = PathBuf::from(format!("/proc/self/fd/{}", file.as_raw_fd()));
    p.exists().then_some(p)
}

#[cfg(not(target_os = "linux"))]
fn fd_path(_file: &std::fs::File) -> Option<PathBuf> {
    None
}

/// Refuses a library of another model, dimensions, scenario or obstacle than the served one:
/// the clients of a name send states and targets of its size and expect its answers.
pub fn check_compatible(path: &Path, old: &LibraryMeta, new: &LibraryMeta) -> Result<(), ReloadError> {
    let scenario = |m: &LibraryMeta| format!("{}{}", m.ocp, m.extra.get("scenario").map(|s| format!(" ({s})")).unwrap_or_default());
    let hash = |m: &LibraryMeta| if old.model_hash.is_empty() || new.model_hash.is_empty() { String::new() } else { m.model_hash.clone() };
    let checks: [(&'static str, String, String); 9] = [
        ("model", old.model.clone(), new.model.clone()),
        ("model hash", hash(old), hash(new)),
        ("nx", old.nx.to_string(), new.nx.to_string()),
        ("nu", old.nu.to_string(), new.nu.to_string()),
        ("theta_dim", old.theta_dim.to_string(), new.theta_dim.to_string()),
        ("horizon", old.horizon.to_string(), new.horizon.to_string()),
        ("time step", old.dt.to_string(), new.dt.to_string()),
        ("scenario", scenario(old), scenario(new)),
        ("obstacle", old.obstacle.to_string(), new.obstacle.to_string()),
    ];
    match checks.into_iter().find(|(_, o, n)| o != n) {
        None => Ok(()),
        Some((what, old, new)) => Err(ReloadError::Mismatch { path: path.display().to_string(), what, old, new }),
    }
}

/// Held from the start of a load until the new library is swapped in (or the load's result is
/// dropped).
#[derive(Debug)]
pub struct ReloadPermit(#[allow(dead_code)] OwnedMutexGuard<()>);

/// Serialises reloads and bounds their time.
#[derive(Debug)]
pub struct Reloader {
    lock: Arc<Mutex<()>>,
    timeout: Duration,
}

impl Reloader {
    /// A reloader with a load time limit.
    pub fn new(timeout: Duration) -> Self {
        Self { lock: Arc::new(Mutex::new(())), timeout }
    }

    /// Whether a load is running (also one whose caller went away).
    pub fn busy(&self) -> bool {
        self.lock.try_lock().is_err()
    }

    /// Opens `requested` in `dir` and runs `load` on it on a blocking thread, at most one at a
    /// time (a second is refused with [`ReloadError::Busy`]) and within the time limit. The
    /// permit comes back with the result: hold it while swapping. If this future is dropped or
    /// the limit passes, the load still ends on its thread, and only then frees the lock.
    pub async fn run<T, F>(&self, dir: &Path, requested: &Path, load: F) -> Result<(T, ReloadPermit), ReloadError>
    where
        T: Send + 'static,
        F: FnOnce(Opened) -> Result<T, ReloadError> + Send + 'static,
    {
        let permit = ReloadPermit(self.lock.clone().try_lock_owned().map_err(|_| ReloadError::Busy)?);
        let (dir, requested) = (dir.to_path_buf(), requested.to_path_buf());
        let shown = if requested.is_relative() { dir.join(&requested) } else { requested.clone() };
        // Resolving and opening touch the file system too: on the blocking thread as well.
        let mut task = tokio::task::spawn_blocking(move || (open_in_dir(&dir, &requested).and_then(load), permit));
        match tokio::time::timeout(self.timeout, &mut task).await {
            Ok(Ok((Ok(v), permit))) => Ok((v, permit)),
            Ok(Ok((Err(e), _permit))) => Err(e),
            Ok(Err(e)) => Err(ReloadError::Task(e.to_string())),
            // Dropping the handle detaches the task: its permit is dropped when it ends.
            Err(_) => Err(ReloadError::TimedOut { path: shown.display().to_string(), limit_s: self.timeout.as_secs_f64() }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::mpsc;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("memmo-reload-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::canonicalize(d).unwrap()
    }

    #[test]
    fn only_regular_files_inside_the_directory() {
        let root = scratch("open");
        let dir = root.join("libs");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("a.parquet"), b"x").unwrap();
        std::fs::write(root.join("outside.parquet"), b"x").unwrap();
        let o = open_in_dir(&dir, Path::new("a.parquet")).unwrap();
        assert_eq!(o.path, dir.join("a.parquet"));
        assert_eq!(std::fs::read(&o.read_path).unwrap(), b"x");
        for outside in [root.join("outside.parquet"), dir.join("../outside.parquet"), PathBuf::from("../outside.parquet"), PathBuf::from("/etc/hostname")] {
            let e = open_in_dir(&dir, &outside).unwrap_err();
            assert_eq!(e.code(), Code::PermissionDenied, "{outside:?}: {e}");
        }
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(root.join("outside.parquet"), dir.join("link.parquet")).unwrap();
            assert_eq!(open_in_dir(&dir, Path::new("link.parquet")).unwrap_err().code(), Code::PermissionDenied);
        }
        assert_eq!(open_in_dir(&dir, Path::new("missing.parquet")).unwrap_err().code(), Code::NotFound);
        let e = open_in_dir(&dir, Path::new(".")).unwrap_err();
        assert!(matches!(e, ReloadError::NotRegular { .. }), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = scratch("fifo");
        let fifo = dir.join("pipe.parquet");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        // No writer ever opens it: a blocking open would never return.
        let e = open_in_dir(&dir, &fifo).unwrap_err();
        assert!(matches!(e, ReloadError::NotRegular { .. }), "{e}");
        assert_eq!(e.code(), Code::InvalidArgument);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn mismatched_libraries_are_named() {
        let p = Path::new("/x.parquet");
        let old = LibraryMeta::new("talos-arm6", 12, 6, 3);
        assert!(check_compatible(p, &old, &old.clone()).is_ok());
        let mut seed = old.clone();
        seed.seed = 9;
        assert!(check_compatible(p, &old, &seed).is_ok(), "another task set of the same kind");
        let mut cases: Vec<(&str, LibraryMeta)> = Vec::new();
        cases.push(("model", LibraryMeta::new("talos-wb22", 12, 6, 3)));
        cases.push(("nx", LibraryMeta::new("talos-arm6", 14, 6, 3)));
        cases.push(("theta_dim", LibraryMeta::new("talos-arm6", 12, 6, 5)));
        let mut m = old.clone();
        m.horizon = 50;
        cases.push(("horizon", m));
        let mut m = old.clone();
        m.obstacle = serde_json::json!({"type": "pole", "x": 0.5, "y": 0.3, "radius": 0.02, "length": 2.0});
        cases.push(("obstacle", m));
        let mut m = old.clone();
        m.extra.insert("scenario".into(), "\"walk\"".into());
        cases.push(("scenario", m));
        for (what, new) in cases {
            let e = check_compatible(p, &old, &new).unwrap_err();
            assert!(matches!(e, ReloadError::Mismatch { what: w, .. } if w == what), "{what}: {e}");
            assert_eq!(e.code(), Code::FailedPrecondition);
        }
    }

    /// A loader that blocks until told to finish, counting the loads that run at once.
    struct Gate {
        running: AtomicUsize,
        most: AtomicUsize,
    }

    fn gated(gate: &Arc<Gate>, rx: mpsc::Receiver<()>) -> impl FnOnce(Opened) -> Result<(), ReloadError> + Send + 'static {
        let gate = gate.clone();
        move |_opened| {
            let now = gate.running.fetch_add(1, Ordering::SeqCst) + 1;
            gate.most.fetch_max(now, Ordering::SeqCst);
            let _ = rx.recv();
            gate.running.fetch_sub(1, Ordering::SeqCst);
            Ok(())
        }
    }

    async fn until_free(r: &Reloader) {
        // The released load ends on its own thread; no timing is asserted, only that it ends.
        for _ in 0..100_000 {
            if !r.busy() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        panic!("the load never released the lock");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_cancelled_reload_keeps_the_lock_until_its_load_ends() {
        let dir = scratch("cancel");
        std::fs::write(dir.join("a.parquet"), b"x").unwrap();
        let r = Arc::new(Reloader::new(Duration::from_secs(3600)));
        let gate = Arc::new(Gate { running: AtomicUsize::new(0), most: AtomicUsize::new(0) });
        let (tx, rx) = mpsc::channel();
        let (r1, d1, g1) = (r.clone(), dir.clone(), gated(&gate, rx));
        let first = tokio::spawn(async move { r1.run(&d1, Path::new("a.parquet"), g1).await.map(|_| ()) });
        while gate.running.load(Ordering::SeqCst) == 0 {
            tokio::task::yield_now().await;
        }
        // the caller goes away mid-load
        first.abort();
        assert!(first.await.unwrap_err().is_cancelled());
        assert!(r.busy(), "the lock outlives the cancelled call");
        let (_tx2, rx2) = mpsc::channel();
        let e = r.run(&dir, Path::new("a.parquet"), gated(&gate, rx2)).await.unwrap_err();
        assert!(matches!(e, ReloadError::Busy), "{e}");
        assert_eq!(e.code(), Code::Aborted);
        tx.send(()).unwrap();
        until_free(&r).await;
        let (tx3, rx3) = mpsc::channel();
        tx3.send(()).unwrap();
        assert!(r.run(&dir, Path::new("a.parquet"), gated(&gate, rx3)).await.is_ok());
        assert_eq!(gate.most.load(Ordering::SeqCst), 1, "loads never overlapped");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_load_past_the_time_limit_is_refused_and_still_holds_the_lock() {
        let dir = scratch("limit");
        std::fs::write(dir.join("a.parquet"), b"x").unwrap();
        let r = Reloader::new(Duration::from_millis(20));
        let gate = Arc::new(Gate { running: AtomicUsize::new(0), most: AtomicUsize::new(0) });
        let (tx, rx) = mpsc::channel();
        let e = r.run(&dir, Path::new("a.parquet"), gated(&gate, rx)).await.unwrap_err();
        assert!(matches!(e, ReloadError::TimedOut { .. }), "{e}");
        assert_eq!(e.code(), Code::DeadlineExceeded);
        assert!(r.busy());
        let (_tx2, rx2) = mpsc::channel();
        assert!(matches!(r.run(&dir, Path::new("a.parquet"), gated(&gate, rx2)).await, Err(ReloadError::Busy)));
        tx.send(()).unwrap();
        until_free(&r).await;
        assert_eq!(gate.most.load(Ordering::SeqCst), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
