//! Prometheus metrics of the server, kept in atomics (the hot path never takes a lock that a
//! scrape could hold for long) and rendered in the Prometheus text format (version 0.0.4).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use tonic::Code;

/// Upper bounds (seconds) of the latency histogram buckets: from a cached-refiner 6-DoF query
/// (about a millisecond) to a queue that is backed up for seconds.
pub const BUCKETS: [f64; 16] = [0.0005, 0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0];

/// The gRPC methods of the service, as metric labels.
pub const METHODS: [&str; 4] = ["Query", "Info", "Health", "Reload"];

/// A fixed-bucket histogram.
#[derive(Debug)]
pub struct Histogram {
    counts: [AtomicU64; BUCKETS.len() + 1],
    sum_ns: AtomicU64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self { counts: std::array::from_fn(|_| AtomicU64::new(0)), sum_ns: AtomicU64::new(0) }
    }
}

impl Histogram {
    /// Records one observation.
    pub fn observe(&self, d: Duration) {
        let s = d.as_secs_f64();
        let i = BUCKETS.iter().position(|&b| s <= b).unwrap_or(BUCKETS.len());
        self.counts[i].fetch_add(1, Ordering::Relaxed);
        self.sum_ns.fetch_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX), Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let sep = if labels.is_empty() { "" } else { "," };
        let mut cumulative = 0u64;
        for (i, b) in BUCKETS.iter().enumerate() {
            cumulative += self.counts[i].load(Ordering::Relaxed);
            let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"{b}\"}} {cumulative}");
        }
        cumulative += self.counts[BUCKETS.len()].load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {cumulative}");
        let braces = if labels.is_empty() { String::new() } else { format!("{{{labels}}}") };
        let _ = writeln!(out, "{name}_sum{braces} {}", self.sum_ns.load(Ordering::Relaxed) as f64 * 1e-9);
        let _ = writeln!(out, "{name}_count{braces} {cumulative}");
    }
}

/// Why a query was refused without being refined.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// The bounded queue was full (RESOURCE_EXHAUSTED).
    QueueFull,
    /// The server is draining (UNAVAILABLE).
    ShuttingDown,
    /// The deadline passed before a worker picked the request up (DEADLINE_EXCEEDED).
    Deadline,
    /// The message could not be decoded or was too large (INVALID_ARGUMENT at the transport).
    Malformed,
}

/// The server's counters and histograms.
#[derive(Debug)]
pub struct Metrics {
    start: Instant,
    requests: Mutex<BTreeMap<(&'static str, &'static str), u64>>,
    latency: [Histogram; METHODS.len()],
    queue_wait: Histogram,
    refine: Histogram,
    rejections: [AtomicU64; 4],
    in_flight: AtomicI64,
    reloads: Mutex<BTreeMap<(String, &'static str), u64>>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            start: Instant::now(),
            requests: Mutex::new(BTreeMap::new()),
            latency: std::array::from_fn(|_| Histogram::default()),
            queue_wait: Histogram::default(),
            refine: Histogram::default(),
            rejections: std::array::from_fn(|_| AtomicU64::new(0)),
            in_flight: AtomicI64::new(0),
            reloads: Mutex::new(BTreeMap::new()),
        }
    }
}

/// Values read from the live server at scrape time.
#[derive(Clone, Debug, Default)]
pub struct Gauges {
    /// Requests waiting in the refinement queue.
    pub queue_depth: usize,
    /// Capacity of the queue.
    pub queue_capacity: usize,
    /// Worker threads.
    pub workers: usize,
    /// Workers refining right now.
    pub busy_workers: usize,
    /// Whether the server accepts queries (false while draining).
    pub serving: bool,
    /// Per library: name, generation, trajectories.
    pub libraries: Vec<(String, u64, usize)>,
}

/// The gRPC status code name, as in the gRPC specification.
pub fn code_name(c: Code) -> &'static str {
    match c {
        Code::Ok => "OK",
        Code::Cancelled => "CANCELLED",
        Code::Unknown => "UNKNOWN",
        Code::InvalidArgument => "INVALID_ARGUMENT",
        Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        Code::NotFound => "NOT_FOUND",
        Code::AlreadyExists => "ALREADY_EXISTS",
        Code::PermissionDenied => "PERMISSION_DENIED",
        Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        Code::FailedPrecondition => "FAILED_PRECONDITION",
        Code::Aborted => "ABORTED",
        Code::OutOfRange => "OUT_OF_RANGE",
        Code::Unimplemented => "UNIMPLEMENTED",
        Code::Internal => "INTERNAL",
        Code::Unavailable => "UNAVAILABLE",
        Code::DataLoss => "DATA_LOSS",
        Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

fn method_index(method: &str) -> Option<usize> {
    METHODS.iter().position(|m| *m == method)
}

/// Resident set size of this process in bytes (Linux `/proc/self/status`), if readable.
pub fn resident_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

impl Metrics {
    /// Counts a finished request and its latency.
    pub fn request_done(&self, method: &'static str, code: Code, latency: Duration) {
        if let Ok(mut m) = self.requests.lock() {
            *m.entry((method, code_name(code))).or_insert(0) += 1;
        }
        if let Some(i) = method_index(method) {
            self.latency[i].observe(latency);
        }
    }

    /// A request entered a handler.
    pub fn enter(&self) {
        self.in_flight.fetch_add(1, Ordering::Relaxed);
    }

    /// A request left a handler.
    pub fn leave(&self) {
        self.in_flight.fetch_sub(1, Ordering::Relaxed);
    }

    /// Counts a rejection.
    pub fn reject(&self, why: Rejection) {
        self.rejections[why as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// Number of rejections of a kind so far.
    pub fn rejections(&self, why: Rejection) -> u64 {
        self.rejections[why as usize].load(Ordering::Relaxed)
    }

    /// Records the time a query waited for a worker.
    pub fn queue_wait(&self, d: Duration) {
        self.queue_wait.observe(d);
    }

    /// Records the time a worker spent on a query.
    pub fn refine_time(&self, d: Duration) {
        self.refine.observe(d);
    }

    /// Counts a reload attempt.
    pub fn reload(&self, library: &str, ok: bool) {
        if let Ok(mut m) = self.reloads.lock() {
            *m.entry((library.to_string(), if ok { "ok" } else { "refused" })).or_insert(0) += 1;
        }
    }

    /// The metrics in the Prometheus text format.
    pub fn render(&self, g: &Gauges) -> String {
        let mut out = String::with_capacity(8192);
        let _ = writeln!(out, "# HELP memmo_requests_total gRPC requests handled, by method and status code.");
        let _ = writeln!(out, "# TYPE memmo_requests_total counter");
        if let Ok(m) = self.requests.lock() {
            for ((method, code), n) in m.iter() {
                let _ = writeln!(out, "memmo_requests_total{{method=\"{method}\",code=\"{code}\"}} {n}");
            }
        }
        let _ = writeln!(out, "# HELP memmo_request_duration_seconds Handler latency, from arrival to response, by method.");
        let _ = writeln!(out, "# TYPE memmo_request_duration_seconds histogram");
        for (i, m) in METHODS.iter().enumerate() {
            self.latency[i].render(&mut out, "memmo_request_duration_seconds", &format!("method=\"{m}\""));
        }
        let _ = writeln!(out, "# HELP memmo_queue_wait_seconds Time a query waited for a refinement worker.");
        let _ = writeln!(out, "# TYPE memmo_queue_wait_seconds histogram");
        self.queue_wait.render(&mut out, "memmo_queue_wait_seconds", "");
        let _ = writeln!(out, "# HELP memmo_refine_seconds Time a worker spent on a query (lookup and refinement).");
        let _ = writeln!(out, "# TYPE memmo_refine_seconds histogram");
        self.refine.render(&mut out, "memmo_refine_seconds", "");
        let _ = writeln!(out, "# HELP memmo_rejections_total Queries refused without refinement, by reason.");
        let _ = writeln!(out, "# TYPE memmo_rejections_total counter");
        for (why, name) in [
            (Rejection::QueueFull, "queue_full"),
            (Rejection::ShuttingDown, "shutting_down"),
            (Rejection::Deadline, "deadline"),
            (Rejection::Malformed, "malformed"),
        ] {
            let _ = writeln!(out, "memmo_rejections_total{{reason=\"{name}\"}} {}", self.rejections(why));
        }
        let _ = writeln!(out, "# HELP memmo_reloads_total Library reloads, by library and result.");
        let _ = writeln!(out, "# TYPE memmo_reloads_total counter");
        if let Ok(m) = self.reloads.lock() {
            for ((lib, result), n) in m.iter() {
                let _ = writeln!(out, "memmo_reloads_total{{library=\"{}\",result=\"{result}\"}} {n}", escape(lib));
            }
        }
        let gauges: [(&str, &str, f64); 7] = [
            ("memmo_queue_depth", "Queries waiting for a refinement worker.", g.queue_depth as f64),
            ("memmo_queue_capacity", "Capacity of the refinement queue.", g.queue_capacity as f64),
            ("memmo_workers", "Refinement worker threads.", g.workers as f64),
            ("memmo_workers_busy", "Workers refining right now.", g.busy_workers as f64),
            ("memmo_in_flight_requests", "Requests inside a handler.", self.in_flight.load(Ordering::Relaxed) as f64),
            ("memmo_serving", "1 while the server accepts queries, 0 while it drains.", if g.serving { 1.0 } else { 0.0 }),
            ("memmo_uptime_seconds", "Seconds since the server started.", self.start.elapsed().as_secs_f64()),
        ];
        for (name, help, v) in gauges {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
        }
        let _ = writeln!(out, "# HELP memmo_library_generation Generation of each library (1 at start, +1 per reload).");
        let _ = writeln!(out, "# TYPE memmo_library_generation gauge");
        for (name, generation, _) in &g.libraries {
            let _ = writeln!(out, "memmo_library_generation{{library=\"{}\"}} {generation}", escape(name));
        }
        let _ = writeln!(out, "# HELP memmo_library_trajectories Trajectories in each library's memory.");
        let _ = writeln!(out, "# TYPE memmo_library_trajectories gauge");
        for (name, _, n) in &g.libraries {
            let _ = writeln!(out, "memmo_library_trajectories{{library=\"{}\"}} {n}", escape(name));
        }
        if let Some(rss) = resident_bytes() {
            let _ = writeln!(out, "# HELP process_resident_memory_bytes Resident memory size in bytes.\n# TYPE process_resident_memory_bytes gauge\nprocess_resident_memory_bytes {rss}");
        }
        out
    }
}

/// Escapes a label value (backslash, quote, newline).
fn escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative() {
        let h = Histogram::default();
        h.observe(Duration::from_micros(100));
        h.observe(Duration::from_millis(4));
        h.observe(Duration::from_secs(100));
        let mut s = String::new();
        h.render(&mut s, "x", "");
        assert!(s.contains("x_bucket{le=\"0.0005\"} 1"), "{s}");
        assert!(s.contains("x_bucket{le=\"0.005\"} 2"), "{s}");
        assert!(s.contains("x_bucket{le=\"10\"} 2"), "{s}");
        assert!(s.contains("x_bucket{le=\"+Inf\"} 3"), "{s}");
        assert!(s.contains("x_count 3"), "{s}");
    }

    #[test]
    fn render_has_every_family() {
        let m = Metrics::default();
        m.request_done("Query", Code::Ok, Duration::from_millis(2));
        m.request_done("Query", Code::ResourceExhausted, Duration::from_micros(20));
        m.reject(Rejection::QueueFull);
        m.reload("lib\"x", false);
        let s = m.render(&Gauges { queue_depth: 3, queue_capacity: 8, workers: 2, busy_workers: 2, serving: true, libraries: vec![("a".into(), 1, 60)] });
        for needle in [
            "memmo_requests_total{method=\"Query\",code=\"OK\"} 1",
            "memmo_requests_total{method=\"Query\",code=\"RESOURCE_EXHAUSTED\"} 1",
            "memmo_rejections_total{reason=\"queue_full\"} 1",
            "memmo_queue_depth 3",
            "memmo_library_generation{library=\"a\"} 1",
            "memmo_reloads_total{library=\"lib\\\"x\",result=\"refused\"} 1",
            "memmo_request_duration_seconds_count{method=\"Query\"} 2",
        ] {
            assert!(s.contains(needle), "missing {needle} in\n{s}");
        }
    }
}
