//! The bounded refinement pool: a fixed number of worker threads and a bounded queue in front
//! of them. Refinements are CPU-bound FDDP iterations, so they run on plain threads (one core
//! each, never on the async runtime); admission is decided at submission, so an overloaded
//! server answers at once instead of letting requests time out in an unbounded backlog.

use std::collections::VecDeque;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// A unit of work (it reports its own result, e.g. through a channel).
pub type Job = Box<dyn FnOnce() + Send + 'static>;

/// Why a job was not admitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubmitError {
    /// Every worker is busy and the queue is full.
    Full,
    /// The pool is closing (the server is draining).
    Closed,
}

#[derive(Default)]
struct State {
    jobs: VecDeque<Job>,
    running: usize,
    closed: bool,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    workers: usize,
    capacity: usize,
}

impl Shared {
    // A job that panicked is caught before the lock is retaken, so the mutex is never poisoned
    // by a job; recover the guard anyway rather than propagate a panic on a request path.
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Fixed worker threads with a bounded queue.
pub struct WorkerPool {
    shared: Arc<Shared>,
    handles: Mutex<Vec<JoinHandle<()>>>,
    /// The CPU each worker was asked to bind to.
    cpus: Option<Vec<usize>>,
}

impl std::fmt::Debug for WorkerPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPool").field("workers", &self.shared.workers).field("capacity", &self.shared.capacity).finish()
    }
}

impl WorkerPool {
    /// Starts `workers` threads (at least one); at most `capacity` jobs wait for a free worker.
    pub fn new(workers: usize, capacity: usize) -> std::io::Result<Self> {
        Self::with_cpus(workers, capacity, None)
    }

    /// As [`WorkerPool::new`], with worker `i` bound to CPU `cpus[i % cpus.len()]` (see
    /// [`super::sched::Pinning`]). A binding the system refuses leaves that worker unbound.
    pub fn with_cpus(workers: usize, capacity: usize, cpus: Option<Vec<usize>>) -> std::io::Result<Self> {
        let workers = workers.max(1);
        let cpus: Option<Vec<usize>> = cpus.filter(|c| !c.is_empty()).map(|c| (0..workers).map(|i| c[i % c.len()]).collect());
        let shared = Arc::new(Shared { state: Mutex::new(State::default()), wake: Condvar::new(), workers, capacity });
        let mut handles = Vec::with_capacity(workers);
        for i in 0..workers {
            let s = shared.clone();
            let cpu = cpus.as_ref().map(|c| c[i]);
            handles.push(std::thread::Builder::new().name(format!("memmo-refine-{i}")).spawn(move || worker(&s, cpu))?);
        }
        Ok(Self { shared, handles: Mutex::new(handles), cpus })
    }

    /// The CPU of each worker, when they are bound (a binding the system refused is reported
    /// on stderr by that worker).
    pub fn cpus(&self) -> Option<&[usize]> {
        self.cpus.as_deref()
    }

    /// Admits a job, or refuses it at once when `workers + capacity` jobs are already running
    /// or waiting.
    pub fn try_submit(&self, job: Job) -> Result<(), SubmitError> {
        let mut st = self.shared.lock();
        if st.closed {
            return Err(SubmitError::Closed);
        }
        if st.jobs.len() + st.running >= self.shared.workers + self.shared.capacity {
            return Err(SubmitError::Full);
        }
        st.jobs.push_back(job);
        drop(st);
        self.shared.wake.notify_one();
        Ok(())
    }

    /// Jobs waiting for a worker.
    pub fn queue_depth(&self) -> usize {
        self.shared.lock().jobs.len()
    }

    /// Workers running a job.
    pub fn busy(&self) -> usize {
        self.shared.lock().running
    }

    /// Number of worker threads.
    pub fn workers(&self) -> usize {
        self.shared.workers
    }

    /// Queue capacity.
    pub fn capacity(&self) -> usize {
        self.shared.capacity
    }

    /// Refuses new jobs, lets the workers finish every admitted one, and joins them.
    pub fn close_and_join(&self) {
        self.shared.lock().closed = true;
        self.shared.wake.notify_all();
        let handles = std::mem::take(&mut *self.handles.lock().unwrap_or_else(|p| p.into_inner()));
        for h in handles {
            let _ = h.join();
        }
    }
}

impl Drop for WorkerPool {
    fn drop(&mut self) {
        self.close_and_join();
    }
}

fn worker(s: &Shared, cpu: Option<usize>) {
    // The binary's front end runs under SCHED_BATCH and a thread inherits its creator's
    // policy: the refinements keep the normal one whoever started the pool.
    if super::sched::current_thread() != Some(super::sched::Policy::Normal) {
        let _ = super::sched::set_current_thread(super::sched::Policy::Normal);
    }
    if let Some(cpu) = cpu {
        if let Err(e) = super::sched::pin_current_thread(cpu) {
            tracing::warn!("a refinement worker stays unbound (CPU {cpu}: {e})");
        }
    }
    loop {
        let job = {
            let mut st = s.lock();
            loop {
                if let Some(j) = st.jobs.pop_front() {
                    st.running += 1;
                    break j;
                }
                if st.closed {
                    return;
                }
                st = s.wake.wait(st).unwrap_or_else(|p| p.into_inner());
            }
        };
        // A panicking refinement must cost one request, not a worker: its result channel is
        // dropped (the handler answers INTERNAL) and the thread goes on.
        let _ = catch_unwind(AssertUnwindSafe(job));
        s.lock().running -= 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::mpsc;

    #[test]
    fn bounded_admission_and_drain() {
        let pool = WorkerPool::new(2, 3).unwrap();
        let (gate_tx, gate_rx) = mpsc::channel::<()>();
        let gate = Arc::new(Mutex::new(gate_rx));
        let done = Arc::new(AtomicUsize::new(0));
        let mut admitted = 0;
        let mut refused = 0;
        for _ in 0..10 {
            let (g, d) = (gate.clone(), done.clone());
            match pool.try_submit(Box::new(move || {
                let _ = g.lock().unwrap().recv();
                d.fetch_add(1, Ordering::SeqCst);
            })) {
                Ok(()) => admitted += 1,
                Err(SubmitError::Full) => refused += 1,
                Err(SubmitError::Closed) => panic!("closed"),
            }
        }
        assert_eq!((admitted, refused), (5, 5));
        for _ in 0..admitted {
            gate_tx.send(()).unwrap();
        }
        pool.close_and_join();
        assert_eq!(done.load(Ordering::SeqCst), 5);
        assert_eq!(pool.try_submit(Box::new(|| ())), Err(SubmitError::Closed));
    }

    #[test]
    fn worker_cpus_wrap_around_and_an_empty_list_binds_nothing() {
        let cpu = super::super::sched::allowed_cpus().unwrap().first().copied().unwrap_or(0);
        let pool = WorkerPool::with_cpus(3, 1, Some(vec![cpu])).unwrap();
        assert_eq!(pool.cpus(), Some(&[cpu, cpu, cpu][..]));
        let (tx, rx) = mpsc::channel();
        pool.try_submit(Box::new(move || tx.send(7).unwrap())).unwrap();
        assert_eq!(rx.recv().unwrap(), 7);
        assert_eq!(WorkerPool::with_cpus(2, 1, Some(Vec::new())).unwrap().cpus(), None);
        assert_eq!(WorkerPool::new(2, 1).unwrap().cpus(), None);
    }

    #[test]
    fn a_panicking_job_does_not_kill_the_worker() {
        let pool = WorkerPool::new(1, 4).unwrap();
        pool.try_submit(Box::new(|| panic!("boom (expected in this test)"))).unwrap();
        let (tx, rx) = mpsc::channel();
        pool.try_submit(Box::new(move || tx.send(7).unwrap())).unwrap();
        assert_eq!(rx.recv().unwrap(), 7);
    }
}
