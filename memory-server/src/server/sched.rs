//! Scheduling policy of the server's threads.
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
}
