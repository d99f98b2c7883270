//! Scheduling policy of the server's threads, and the binding of its workers to cores.
//!
//! The front end runs in short bursts (decode a request, hand it to a worker, encode an
//! answer) on the cores that the refinement workers keep busy. Under the normal policy each
//! burst preempts a worker the moment its socket or a finished job wakes it, so a saturated
//! server switches threads for every request and event, and the workers refill their caches
//! after each switch. Under `SCHED_BATCH` a waking front-end thread does not preempt: it runs
//! at the next scheduling point and then handles every event that arrived meanwhile in one go.
//! On the 2-core benchmark machine this halves the CPU the front end and its clients spend per
//! request at saturation; below saturation a core is free and nothing waits.

use std::io;
use std::str::FromStr;

/// A thread scheduling policy (Linux `sched(7)`; both are the ordinary, unprivileged
/// time-sharing policies).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Policy {
    /// `SCHED_OTHER`: wake-ups preempt the running thread when the scheduler finds it fair.
    Normal,
    /// `SCHED_BATCH`: wake-ups never preempt; for throughput-bound threads.
    #[default]
    Batch,
}

impl FromStr for Policy {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "batch" => Ok(Policy::Batch),
            "normal" | "other" => Ok(Policy::Normal),
            _ => Err(format!("unknown scheduling policy '{s}' (expected batch or normal)")),
        }
    }
}

impl std::fmt::Display for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Policy::Normal => "normal",
            Policy::Batch => "batch",
        })
    }
}

/// Sets the calling thread's policy (threads it creates afterwards inherit it).
#[cfg(target_os = "linux")]
pub fn set_current_thread(policy: Policy) -> io::Result<()> {
    let p = match policy {
        Policy::Normal => libc::SCHED_OTHER,
        Policy::Batch => libc::SCHED_BATCH,
    };
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread and `param` is a valid sched_param for the duration
    // of the call.
    if unsafe { libc::sched_setscheduler(0, p, &param) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Sets the calling thread's policy (not supported off Linux: a no-op for `Normal`).
#[cfg(not(target_os = "linux"))]
pub fn set_current_thread(policy: Policy) -> io::Result<()> {
    match policy {
        Policy::Normal => Ok(()),
        Policy::Batch => Err(io::Error::new(io::ErrorKind::Unsupported, "SCHED_BATCH is Linux-only")),
    }
}

/// The calling thread's policy, if it is one of ours.
#[cfg(target_os = "linux")]
pub fn current_thread() -> Option<Policy> {
    // SAFETY: no arguments besides the calling thread's pid 0.
    match unsafe { libc::sched_getscheduler(0) } {
        libc::SCHED_OTHER => Some(Policy::Normal),
        libc::SCHED_BATCH => Some(Policy::Batch),
        _ => None,
    }
}

/// The calling thread's policy (off Linux: always the normal one).
#[cfg(not(target_os = "linux"))]
pub fn current_thread() -> Option<Policy> {
    Some(Policy::Normal)
}

/// Whether the refinement workers are bound to cores.
///
/// A worker that the scheduler moves to the other core mid-refinement finds its working set
/// (the problem's knots) in the wrong core's cache, and on a saturated machine every wake-up of
/// the front end is a chance for such a move. Bound workers keep their caches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Pinning {
    /// Bind them when there are exactly as many workers as CPUs the server may use (it owns
    /// the machine, as with the default worker count); leave them free otherwise.
    #[default]
    Auto,
    /// Bind worker `i` to the `i`-th allowed CPU (wrapping around when there are more workers).
    On,
    /// Leave placement to the scheduler.
    Off,
}

impl FromStr for Pinning {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Pinning::Auto),
            "on" | "true" | "yes" | "1" => Ok(Pinning::On),
            "off" | "false" | "no" | "0" => Ok(Pinning::Off),
            _ => Err(format!("unknown pinning '{s}' (expected auto, on or off)")),
        }
    }
}

impl std::fmt::Display for Pinning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Pinning::Auto => "auto",
            Pinning::On => "on",
            Pinning::Off => "off",
        })
    }
}

impl Pinning {
    /// The CPU of each of `workers` workers, given the CPUs the process may use (`None`: no
    /// binding).
    pub fn plan(self, workers: usize, allowed: &[usize]) -> Option<Vec<usize>> {
        let bind = match self {
            Pinning::Off => false,
            Pinning::On => !allowed.is_empty(),
            Pinning::Auto => allowed.len() > 1 && workers == allowed.len(),
        };
        bind.then(|| (0..workers).map(|i| allowed[i % allowed.len()]).collect())
    }
}

/// The CPUs the calling thread may run on, in increasing order.
#[cfg(target_os = "linux")]
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data (all-zero is the empty set); the call writes at most
    // `size_of::<cpu_set_t>()` bytes into it and CPU_ISSET reads within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok((0..libc::CPU_SETSIZE as usize).filter(|&c| libc::CPU_ISSET(c, &set)).collect())
    }
}

/// The CPUs the calling thread may run on (off Linux: unknown, so none are listed).
#[cfg(not(target_os = "linux"))]
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    Ok(Vec::new())
}

/// Binds the calling thread to one CPU.
#[cfg(target_os = "linux")]
pub fn pin_current_thread(cpu: usize) -> io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, format!("CPU {cpu} is out of range")));
    }
    // SAFETY: as in `allowed_cpus`; `cpu` is within the set's size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Binds the calling thread to one CPU (not supported off Linux).
#[cfg(not(target_os = "linux"))]
pub fn pin_current_thread(_cpu: usize) -> io::Result<()> {
    Err(io::Error::new(io::ErrorKind::Unsupported, "binding threads to CPUs is Linux-only here"))
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn set_and_read_back_and_inherit() {
        std::thread::spawn(|| {
            set_current_thread(Policy::Batch).unwrap();
            assert_eq!(current_thread(), Some(Policy::Batch));
            // a thread created now inherits the policy (the worker pool resets its own)
            assert_eq!(std::thread::spawn(current_thread).join().unwrap(), Some(Policy::Batch));
            set_current_thread(Policy::Normal).unwrap();
            assert_eq!(current_thread(), Some(Policy::Normal));
        })
        .join()
        .unwrap();
        assert_eq!("Batch".parse::<Policy>(), Ok(Policy::Batch));
        assert_eq!("normal".parse::<Policy>(), Ok(Policy::Normal));
        assert!("fifo".parse::<Policy>().is_err());
    }

    #[test]
    fn pinning_plans_and_binds() {
        assert_eq!(Pinning::Auto.plan(2, &[0, 1]), Some(vec![0, 1]));
        assert_eq!(Pinning::Auto.plan(2, &[0, 1, 2, 3]), None);
        assert_eq!(Pinning::Auto.plan(1, &[3]), None);
        assert_eq!(Pinning::On.plan(3, &[2, 5]), Some(vec![2, 5, 2]));
        assert_eq!(Pinning::On.plan(2, &[]), None);
        assert_eq!(Pinning::Off.plan(2, &[0, 1]), None);
        assert_eq!("ON".parse::<Pinning>(), Ok(Pinning::On));
        assert_eq!("off".parse::<Pinning>(), Ok(Pinning::Off));
        assert!("sometimes".parse::<Pinning>().is_err());
        let allowed = allowed_cpus().unwrap();
        assert!(!allowed.is_empty());
        let last = *allowed.last().unwrap();
        std::thread::spawn(move || {
            pin_current_thread(last).unwrap();
            assert_eq!(allowed_cpus().unwrap(), vec![last]);
            assert!(pin_current_thread(1 << 20).is_err());
        })
        .join()
        .unwrap();
        // the binding was the spawned thread's alone
        assert_eq!(allowed_cpus().unwrap(), allowed);
    }
}
