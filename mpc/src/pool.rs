//! A fork-join pool for the knot loops, shaped like OpenMP's parallel-for (what Crocoddyl uses):
//! `nthreads - 1` persistent workers plus the calling thread, one job per region, and workers
//! that spin for a while before they sleep.
//!
//! Why not rayon: a knot of a small model costs 1-3 µs, a region of 100 knots 100-300 µs. A
//! rayon region boxes a job per worker and wakes sleeping workers through its registry, which
//! on this scale cost as much as the work saved. Here a region is one atomic increment seen by
//! spinning workers; they fall asleep only after `MEMMO_SPIN_US` microseconds (default 1000)
//! without work, as OpenMP's `GOMP_SPINCOUNT` does, yielding the core between short spin
//! bursts so that more threads than cores do not starve the ones with work
//! (`MEMMO_SPIN_YIELD=0` spins without yielding).

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering::SeqCst};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The job of a region: called once per thread with the thread's index (0 = caller).
type Job = dyn Fn(usize) + Sync;

struct Shared {
    /// Incremented to publish a job.
    epoch: AtomicU64,
    /// The current job; written by the caller only while no worker runs one.
    job: UnsafeCell<Option<*const Job>>,
    /// Workers still running the current job.
    pending: AtomicUsize,
    /// A worker's job panicked.
    panicked: AtomicBool,
    shutdown: AtomicBool,
    /// Workers asleep (or about to be) on `wake`.
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
    /// The caller is asleep (or about to be) on `done`.
    caller_sleeping: AtomicBool,
    done_lock: Mutex<()>,
    done: Condvar,
    spin: Duration,
    /// Yield the core between spin bursts.
    yield_between: bool,
}

// SAFETY: `job` is written by the caller of `run` only before it publishes a new epoch and
// while `pending == 0` (no worker reads it then); workers read it only after seeing that epoch,
// and `run` does not return before every worker is done with it.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// `n - 1` worker threads and the caller.
pub(crate) struct KnotPool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// Serialises `run` (the pool is shared by `&self`).
    running: Mutex<()>,
    /// The process that started the workers: a forked child has none, and runs every job on
    /// the calling thread.
    pid: u32,
}

impl std::fmt::Debug for KnotPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KnotPool").field("threads", &self.threads()).finish()
    }
}

fn spin_duration() -> Duration {
    let us = std::env::var("MEMMO_SPIN_US").ok().and_then(|s| s.trim().parse::<u64>().ok()).unwrap_or(1000);
    Duration::from_micros(us)
}

/// Spins until `ready()` or until `spin` has passed; returns `ready()`.
fn spin_until(spin: Duration, yield_between: bool, ready: impl Fn() -> bool) -> bool {
    if ready() {
        return true;
    }
    let t0 = Instant::now();
    loop {
        for _ in 0..64 {
            if ready() {
                return true;
            }
            std::hint::spin_loop();
        }
        if t0.elapsed() >= spin {
            return ready();
        }
        // with more threads than cores, hand the core to a thread that has work
        if yield_between {
            std::thread::yield_now();
        }
    }
}

impl KnotPool {
    /// A pool of `threads` threads in all (`threads - 1` workers).
    pub(crate) fn new(threads: usize) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            job: UnsafeCell::new(None),
            pending: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            caller_sleeping: AtomicBool::new(false),
            done_lock: Mutex::new(()),
            done: Condvar::new(),
            spin: spin_duration(),
            yield_between: std::env::var("MEMMO_SPIN_YIELD").map_or(true, |v| v.trim() != "0"),
        });
        let mut workers = Vec::new();
        for k in 1..threads.max(1) {
            let sh = shared.clone();
            let h = std::thread::Builder::new().name(format!("memmo-knots-{k}")).spawn(move || worker(&sh, k));
            match h {
                Ok(h) => workers.push(h),
                Err(e) => {
                    let pool = KnotPool { shared, workers, running: Mutex::new(()), pid: std::process::id() };
                    drop(pool);
                    return Err(e);
                }
            }
        }
        Ok(KnotPool { shared, workers, running: Mutex::new(()), pid: std::process::id() })
    }

    /// Threads in all, the caller included.
    pub(crate) fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `f(0)` on the calling thread and `f(k)` on worker `k`, and returns when all are
    /// done. A panic in any of them is resumed here, after every thread has finished.
    pub(crate) fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        let _serial = self.running.lock().unwrap_or_else(|p| p.into_inner());
        let sh = &*self.shared;
        if std::process::id() != self.pid {
            (0..self.threads()).for_each(f);
            return;
        }
        let nw = self.workers.len();
        if nw > 0 {
            // SAFETY: no worker is running a job (`pending == 0` since the last `run` returned);
            // the lifetime is erased because `run` waits below until no worker uses `f`.
            unsafe {
                let p: *const Job = std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static Job>(f);
                *sh.job.get() = Some(p);
            }
            sh.panicked.store(false, SeqCst);
            sh.pending.store(nw, SeqCst);
            sh.epoch.fetch_add(1, SeqCst);
            if sh.sleepers.load(SeqCst) > 0 {
                let _g = sh.lock.lock().unwrap_or_else(|p| p.into_inner());
                sh.wake.notify_all();
            }
        }
        let mine = catch_unwind(AssertUnwindSafe(|| f(0)));
        if nw > 0 {
            if !spin_until(sh.spin, sh.yield_between, || sh.pending.load(SeqCst) == 0) {
                sh.caller_sleeping.store(true, SeqCst);
                let g = sh.done_lock.lock().unwrap_or_else(|p| p.into_inner());
                let g = sh.done.wait_while(g, |_| sh.pending.load(SeqCst) != 0).unwrap_or_else(|p| p.into_inner());
                drop(g);
                sh.caller_sleeping.store(false, SeqCst);
            }
            // SAFETY: every worker is done with the job.
            unsafe {
                *sh.job.get() = None;
            }
        }
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if sh.panicked.load(SeqCst) {
            panic!("a knot worker thread panicked");
        }
    }
}

fn worker(sh: &Shared, index: usize) {
    let mut seen = 0u64;
    loop {
        let fresh = |seen: u64| sh.epoch.load(SeqCst) != seen || sh.shutdown.load(SeqCst);
        if !spin_until(sh.spin, sh.yield_between, || fresh(seen)) {
            let g = sh.lock.lock().unwrap_or_else(|p| p.into_inner());
            sh.sleepers.fetch_add(1, SeqCst);
            let g = sh.wake.wait_while(g, |_| !fresh(seen)).unwrap_or_else(|p| p.into_inner());
            sh.sleepers.fetch_sub(1, SeqCst);
            drop(g);
        }
        if sh.shutdown.load(SeqCst) {
            return;
        }
        seen = sh.epoch.load(SeqCst);
        // SAFETY: the caller published this job before the epoch and keeps it alive until
        // `pending` reaches 0.
        let job = unsafe { *sh.job.get() };
        if let Some(job) = job {
            let f = unsafe { &*job };
            if catch_unwind(AssertUnwindSafe(|| f(index))).is_err() {
                sh.panicked.store(true, SeqCst);
            }
        }
        if sh.pending.fetch_sub(1, SeqCst) == 1 && sh.caller_sleeping.load(SeqCst) {
            let _g = sh.done_lock.lock().unwrap_or_else(|p| p.into_inner());
            sh.done.notify_all();
        }
    }
}

impl Drop for KnotPool {
    fn drop(&mut self) {
        if std::process::id() != self.pid {
            // a forked child: the workers are the parent's, there is nothing to join
            self.workers.drain(..).for_each(std::mem::forget);
            return;
        }
        self.shared.shutdown.store(true, SeqCst);
        {
            let _g = self.shared.lock.lock().unwrap_or_else(|p| p.into_inner());
            self.shared.wake.notify_all();
        }
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::KnotPool;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn every_thread_runs_each_region_once() {
        for threads in [1, 2, 3] {
            let pool = KnotPool::new(threads).unwrap();
            for region in 0..2000 {
                let hits: Vec<AtomicUsize> = (0..threads).map(|_| AtomicUsize::new(0)).collect();
                pool.run(&|k| {
                    hits[k].fetch_add(region + 1, Ordering::Relaxed);
                });
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == region + 1));
                if region % 500 == 0 {
                    // long enough for the workers to fall asleep
                    std::thread::sleep(std::time::Duration::from_millis(3));
                }
            }
        }
    }

    #[test]
    fn a_panicking_job_is_reported_and_the_pool_survives() {
        let pool = KnotPool::new(2).unwrap();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| pool.run(&|k| assert!(k != 1, "knot worker test panic"))));
        assert!(r.is_err());
        let n = AtomicUsize::new(0);
        pool.run(&|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 2);
    }
}
