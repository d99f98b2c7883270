//! Load generator of `scripts/bench-server`: starts the `memory-server` binary on loopback and
//! measures, on one library,
//! 1. the in-process refinement rate (`Memory::query` on `workers` threads),
//! 2. closed-loop throughput and p50/p99 latency at 1, 2, 8, 32 concurrent clients,
//! 3. an open-loop load at twice the saturating rate (only RESOURCE_EXHAUSTED may fail),
//! 4. a soak (server resident memory sampled over time),
//!
//! and prints a Markdown table (and JSON with `--json FILE`). Every phase is bounded in time
//! and in request count; traffic goes to 127.0.0.1 only.

use clap::Parser;
use memmo_memory::{Memory, MemoryOptions, Query};
use memmo_memory_server::client::{MemoryClient, RemoteQuery};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonic::Code;

#[derive(Parser, Debug)]
#[command(about = "memory-server load benchmark (loopback only)", args_override_self = true)]
struct Args {
    /// The memory-server binary.
    #[arg(long)]
    server_bin: PathBuf,
    /// Library (Parquet) to serve.
    #[arg(long)]
    library: PathBuf,
    /// Server refinement workers (and in-process threads).
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Server queue capacity.
    #[arg(long, default_value_t = 64)]
    queue: usize,
    /// Seconds per measurement phase.
    #[arg(long, default_value_t = 5.0)]
    duration: f64,
    /// Concurrent client counts of the closed-loop phases.
    #[arg(long, value_delimiter = ',', default_value = "1,2,8,32")]
    clients: Vec<usize>,
    /// Overload factor over the saturating throughput.
    #[arg(long, default_value_t = 2.0)]
    overload: f64,
    /// Soak duration in seconds (0: no soak).
    #[arg(long, default_value_t = 300.0)]
    soak: f64,
    /// Clients during the soak.
    #[arg(long, default_value_t = 8)]
    soak_clients: usize,
    /// Cap on requests per phase.
    #[arg(long, default_value_t = 500_000)]
    max_requests: usize,
    /// FDDP iterations per query.
    #[arg(long, default_value_t = 2)]
    refine_iters: usize,
    /// Paired rounds: the in-process rate and the saturating end-to-end rate back to back,
    /// each for `--round-duration` (in-process first in odd rounds, end-to-end first in even
    /// ones, so a steady drift of the machine's speed favours neither). The reported ratio is
    /// the median of the rounds' ratios: on a shared machine whose speed drifts over tens of
    /// seconds, the two sides of one short round run at nearly the same speed, and the median
    /// ignores the rounds a neighbour upset.
    #[arg(long, default_value_t = 20)]
    rounds: usize,
    /// Seconds per side of a paired round.
    #[arg(long, default_value_t = 2.0)]
    round_duration: f64,
    /// The server's `--pin-workers` (auto, on or off).
    #[arg(long, default_value = "auto")]
    pin_workers: String,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Start the server with this token file and send the token on every call (measures
    /// what the token check costs).
    #[arg(long)]
    token_file: Option<PathBuf>,
}

/// How the load generator's clients call (with the token of `--token-file`, if any).
static CLIENT_OPTIONS: std::sync::OnceLock<memmo_memory_server::client::ClientOptions> = std::sync::OnceLock::new();

async fn connect(addr: &str) -> Result<MemoryClient, memmo_memory_server::client::ClientError> {
    MemoryClient::connect_with(addr, CLIENT_OPTIONS.get_or_init(Default::default)).await
}

fn targets(n: usize, seed: u64) -> Vec<Vec<f64>> {
    // the convergence-grid region behind and around the pole (SPEC section 10)
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| vec![rng.random_range(0.55..0.75), rng.random_range(0.05..0.55), rng.random_range(-0.2..0.2)]).collect()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

/// CPU seconds (user + system, all threads) a process has used, from `/proc/PID/stat`
/// (`self` for this process). Clock ticks are USER_HZ = 100 on Linux.
fn cpu_s(pid: &str) -> f64 {
    let Ok(s) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { return f64::NAN };
    // the command name may contain spaces: the fields start after its closing parenthesis
    let fields: Vec<&str> = s.rsplit_once(')').map_or("", |x| x.1).split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(f64::NAN);
    (tick(11) + tick(12)) / 100.0
}

/// CPU seconds per thread group of a process (`self` for this one): the scheduler's exact
/// run time of each thread (`/proc/PID/task/*/schedstat`, nanoseconds; tick-sampled `stat`
/// misattributes the front end's short bursts), threads grouped by name without a trailing
/// `-N` index (`memmo-refine-0` and `memmo-refine-1` -> `memmo-refine`).
fn thread_cpu_s(pid: &str) -> std::collections::BTreeMap<String, f64> {
    let mut out = std::collections::BTreeMap::new();
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) else { return out };
    for e in dir.flatten() {
        let Ok(s) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        let (Some(open), Some(close)) = (s.find('('), s.rfind(')')) else { continue };
        let name = &s[open + 1..close];
        let group = match name.rsplit_once('-') {
            Some((head, tail)) if !tail.is_empty() && tail.bytes().all(|b| b.is_ascii_digit()) => head,
            _ => name,
        };
        *out.entry(group.to_string()).or_insert(0.0) += schedstat_s(&e.path().join("schedstat")).unwrap_or(0.0);
    }
    out
}

/// The run time in a `schedstat` file (its first field, nanoseconds), in seconds.
fn schedstat_s(path: &std::path::Path) -> Option<f64> {
    std::fs::read_to_string(path).ok()?.split_whitespace().next()?.parse::<f64>().ok().map(|ns| ns * 1e-9)
}

/// CPU seconds the calling thread has run (`/proc/thread-self/schedstat`).
fn own_cpu_s() -> f64 {
    schedstat_s(std::path::Path::new("/proc/thread-self/schedstat")).unwrap_or(f64::NAN)
}

/// Per-request CPU milliseconds of each thread group between two `thread_cpu_s` samples.
fn per_request_ms(before: &std::collections::BTreeMap<String, f64>, after: &std::collections::BTreeMap<String, f64>, n: f64) -> serde_json::Value {
    let m: serde_json::Map<String, serde_json::Value> =
        after.iter().map(|(k, v)| (k.clone(), json!((v - before.get(k).copied().unwrap_or(0.0)) / n * 1e3))).collect();
    serde_json::Value::Object(m)
}

#[derive(Default)]
struct Tally {
    ok: usize,
    codes: std::collections::BTreeMap<String, usize>,
    latencies: Vec<f64>,
    reject_latencies: Vec<f64>,
    /// Server-side query time (lookup + refinement) of each answered request.
    query_s: Vec<f64>,
}

impl Tally {
    fn merge(&mut self, o: Tally) {
        self.ok += o.ok;
        for (k, v) in o.codes {
            *self.codes.entry(k).or_insert(0) += v;
        }
        self.latencies.extend(o.latencies);
        self.reject_latencies.extend(o.reject_latencies);
        self.query_s.extend(o.query_s);
    }
    fn errors_other_than_exhausted(&self) -> usize {
        self.codes.iter().filter(|(k, _)| k.as_str() != "RESOURCE_EXHAUSTED").map(|(_, v)| v).sum()
    }
}

fn record(t: &mut Tally, r: Result<memmo_memory_server::client::RemoteResult, memmo_memory_server::client::ClientError>, dt: f64) {
    match r {
        Ok(r) => {
            t.ok += 1;
            t.query_s.push(r.timings.memory.total_s);
            t.latencies.push(dt);
        }
        Err(e) => {
            if e.code() == Code::ResourceExhausted {
                t.reject_latencies.push(dt);
            }
            *t.codes.entry(memmo_memory_server::metrics::code_name(e.code()).to_string()).or_insert(0) += 1;
        }
    }
}

/// `clients` closed-loop clients, each on its own connection, for `duration`. The clients
/// connect before the clock starts: the rate is of queries, not of connection set-ups.
async fn closed_loop(addr: &str, clients: usize, duration: Duration, cap: usize, iters: usize, seed: u64) -> (Tally, f64) {
    let mut connected = Vec::with_capacity(clients);
    let mut failed = Tally::default();
    for _ in 0..clients {
        match connect(addr).await {
            Ok(c) => connected.push(c),
            Err(_) => *failed.codes.entry("CONNECT".into()).or_insert(0) += 1,
        }
    }
    let issued = Arc::new(AtomicUsize::new(0));
    let mut tasks = Vec::new();
    let start = Instant::now();
    let stop_at = start + duration;
    for (c, mut client) in connected.into_iter().enumerate() {
        let issued = issued.clone();
        let ts = targets(256, seed + c as u64);
        tasks.push(tokio::spawn(async move {
            let mut t = Tally::default();
            let mut i = 0;
            while Instant::now() < stop_at && issued.fetch_add(1, Ordering::Relaxed) < cap {
                let q = RemoteQuery { refine_iters: iters, ..RemoteQuery::new(&ts[i % ts.len()]) };
                let t0 = Instant::now();
                let r = client.query(&q).await;
                record(&mut t, r, t0.elapsed().as_secs_f64());
                i += 1;
            }
            t
        }));
    }
    let mut total = failed;
    for t in tasks {
        if let Ok(t) = t.await {
            total.merge(t);
        }
    }
    (total, start.elapsed().as_secs_f64())
}

/// Open-loop arrivals at `rate` per second for `duration` (at most `cap` requests, at most
/// 4096 outstanding), spread over 16 connections.
async fn open_loop(addr: &str, rate: f64, duration: Duration, cap: usize, iters: usize) -> (Tally, f64) {
    let mut clients = Vec::new();
    for _ in 0..16 {
        if let Ok(c) = connect(addr).await {
            clients.push(c);
        }
    }
    let tally = Arc::new(Mutex::new(Tally::default()));
    if clients.is_empty() {
        tally.lock().unwrap().codes.insert("CONNECT".into(), 1);
        return (Arc::try_unwrap(tally).ok().map(|m| m.into_inner().unwrap()).unwrap_or_default(), 0.0);
    }
    let ts = targets(1024, 99);
    let outstanding = Arc::new(AtomicUsize::new(0));
    let period = Duration::from_secs_f64(1.0 / rate.max(1.0));
    let start = Instant::now();
    let mut next = start;
    let mut handles = Vec::new();
    let mut n = 0usize;
    let mut skipped = 0usize;
    while start.elapsed() < duration && n < cap {
        tokio::time::sleep_until(next.into()).await;
        next += period;
        if outstanding.load(Ordering::Relaxed) >= 4096 {
            skipped += 1;
            continue;
        }
        let mut c = clients[n % clients.len()].clone();
        let q = RemoteQuery { refine_iters: iters, ..RemoteQuery::new(&ts[n % ts.len()]) };
        let (tally, outstanding) = (tally.clone(), outstanding.clone());
        outstanding.fetch_add(1, Ordering::Relaxed);
        handles.push(tokio::spawn(async move {
            let t0 = Instant::now();
            let r = c.query(&q).await;
            let dt = t0.elapsed().as_secs_f64();
            record(&mut tally.lock().unwrap(), r, dt);
            outstanding.fetch_sub(1, Ordering::Relaxed);
        }));
        n += 1;
    }
    for h in handles {
        let _ = h.await;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let mut t = Arc::try_unwrap(tally).ok().map(|m| m.into_inner().unwrap()).unwrap_or_default();
    if skipped > 0 {
        t.codes.insert("CLIENT_SKIPPED".into(), skipped);
    }
    (t, elapsed)
}

fn in_process_rate(memory: &Arc<Memory>, threads: usize, duration: Duration, cap: usize, iters: usize) -> (f64, usize, Vec<f64>, f64) {
    // warm the refiner pool and caches
    for t in targets(4, 7) {
        let _ = memory.query(&Query { refine_iters: iters, ..Query::new(&t) });
    }
    let stop = Arc::new(AtomicBool::new(false));
    let count = Arc::new(AtomicUsize::new(0));
    let lat = Arc::new(Mutex::new(Vec::new()));
    let start = Instant::now();
    let cpu = Arc::new(Mutex::new(0.0f64));
    let handles = (0..threads)
        .map(|i| {
            let (memory, stop, count, lat, cpu) = (memory.clone(), stop.clone(), count.clone(), lat.clone(), cpu.clone());
            std::thread::Builder::new().name(format!("in-process-{i}")).spawn(move || {
                let ts = targets(256, 1000 + i as u64);
                let cpu0 = own_cpu_s();
                let mut j = 0;
                let mut mine = Vec::new();
                while !stop.load(Ordering::Relaxed) && count.fetch_add(1, Ordering::Relaxed) < cap {
                    let t0 = Instant::now();
                    let _ = memory.query(&Query { refine_iters: iters, ..Query::new(&ts[j % ts.len()]) });
                    mine.push(t0.elapsed().as_secs_f64());
                    j += 1;
                }
                *cpu.lock().unwrap() += own_cpu_s() - cpu0;
                lat.lock().unwrap().extend(mine);
            })
        })
        .collect::<Result<Vec<_>, _>>()
        .expect("spawn in-process threads");
    while start.elapsed() < duration && count.load(Ordering::Relaxed) < cap {
        std::thread::sleep(Duration::from_millis(10));
    }
    stop.store(true, Ordering::Relaxed);
    for h in handles {
        let _ = h.join();
    }
    let elapsed = start.elapsed().as_secs_f64();
    let cpu_ms = *cpu.lock().unwrap() * 1e3;
    let mut lat = Arc::try_unwrap(lat).ok().map(|m| m.into_inner().unwrap()).unwrap_or_default();
    lat.sort_by(f64::total_cmp);
    let n = lat.len();
    (n as f64 / elapsed, n, lat, cpu_ms / n.max(1) as f64)
}

fn main() {
    let a = Args::parse();
    let d = Duration::from_secs_f64(a.duration);
    let mut server = Command::new(&a.server_bin);
    if let Some(f) = &a.token_file {
        let token = memmo_memory_server::auth::Token::from_file(f).unwrap_or_else(|e| panic!("{e}"));
        let _ = CLIENT_OPTIONS.set(memmo_memory_server::client::ClientOptions { token: Some(token), ..Default::default() });
        server.arg("--token-file").arg(f);
    }
    let mut child = server
        .arg("--library")
        .arg(format!("arm={}", a.library.display()))
        .args(["--listen", "127.0.0.1:0", "--metrics", "127.0.0.1:0"])
        .args(["--workers", &a.workers.to_string(), "--queue", &a.queue.to_string(), "--pin-workers", &a.pin_workers])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn memory-server");
    let pid = child.id();
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut line).expect("listening line");
    let v: serde_json::Value = serde_json::from_str(&line).expect("listening JSON");
    let addr = v["grpc"].as_str().expect("grpc").to_string();
    let rss_start = rss_kb(pid).unwrap_or(0);
    let pinned = v["pinned"].clone();
    eprintln!(
        "bench: server pid {pid} on {addr}, {} workers (bound to CPUs: {pinned}), queue {}, RSS {:.1} MiB",
        a.workers,
        a.queue,
        rss_start as f64 / 1024.0
    );

    eprintln!("bench: in-process rate ({} threads, {:.0} s)", a.workers, a.duration);
    // CPU per query of the in-process query threads over the timed loop
    let memory = Arc::new(Memory::open(&a.library, &MemoryOptions::default()).expect("open library in process"));
    let (inproc_rate, inproc_n, inproc_lat, inproc_cpu_ms) = in_process_rate(&memory, a.workers, d, a.max_requests, a.refine_iters);
    let spid = pid.to_string();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().expect("runtime");

    let mut rows = Vec::new();
    let mut best = 0.0f64;
    let mut all_errors = 0usize;
    for &c in &a.clients {
        eprintln!("bench: {c} closed-loop clients ({:.0} s)", a.duration);
        let (s0, c0, st0, ct0) = (cpu_s(&spid), cpu_s("self"), thread_cpu_s(&spid), thread_cpu_s("self"));
        let (mut t, el) = rt.block_on(closed_loop(&addr, c, d, a.max_requests, a.refine_iters, 10 * c as u64));
        let n = t.ok.max(1) as f64;
        let (server_cpu_ms, client_cpu_ms) = ((cpu_s(&spid) - s0) / n * 1e3, (cpu_s("self") - c0) / n * 1e3);
        let (server_threads, client_threads) = (per_request_ms(&st0, &thread_cpu_s(&spid), n), per_request_ms(&ct0, &thread_cpu_s("self"), n));
        t.latencies.sort_by(f64::total_cmp);
        t.query_s.sort_by(f64::total_cmp);
        let thr = t.ok as f64 / el;
        best = best.max(thr);
        all_errors += t.codes.values().sum::<usize>();
        rows.push(json!({"clients": c, "requests": t.ok, "throughput": thr, "p50_ms": percentile(&t.latencies, 0.5) * 1e3,
                         "p99_ms": percentile(&t.latencies, 0.99) * 1e3, "errors": t.codes,
                         "server_cpu_ms_per_request": server_cpu_ms, "client_cpu_ms_per_request": client_cpu_ms,
                         "server_thread_cpu_ms_per_request": server_threads, "client_thread_cpu_ms_per_request": client_threads,
                         "server_query_p50_ms": percentile(&t.query_s, 0.5) * 1e3}));
    }

    // paired rounds of the two sides at the saturating client count
    let sat_clients = rows
        .iter()
        .max_by(|x, y| x["throughput"].as_f64().unwrap_or(0.0).total_cmp(&y["throughput"].as_f64().unwrap_or(0.0)))
        .and_then(|r| r["clients"].as_u64())
        .unwrap_or(8) as usize;
    let (mut best_inproc, mut best_e2e) = (inproc_rate, best);
    let mut rounds = Vec::new();
    let mut ratios = Vec::new();
    let rd = Duration::from_secs_f64(a.round_duration);
    eprintln!("bench: {} paired rounds: in-process and {sat_clients} clients, alternately first ({:.1} s each)", a.rounds, a.round_duration);
    for r in 0..a.rounds {
        let in_process = || in_process_rate(&memory, a.workers, rd, a.max_requests, a.refine_iters).0;
        let end_to_end = || rt.block_on(closed_loop(&addr, sat_clients, rd, a.max_requests, a.refine_iters, 1000 + r as u64));
        let (ip, (t, el)) = if r % 2 == 0 {
            let ip = in_process();
            (ip, end_to_end())
        } else {
            let e = end_to_end();
            (in_process(), e)
        };
        all_errors += t.codes.values().sum::<usize>();
        let e2e = t.ok as f64 / el;
        best_inproc = best_inproc.max(ip);
        best_e2e = best_e2e.max(e2e);
        ratios.push(e2e / ip);
        rounds.push(json!({"in_process": ip, "end_to_end": e2e, "ratio": e2e / ip, "clients": sat_clients}));
    }
    ratios.sort_by(f64::total_cmp);
    let paired_median = if ratios.is_empty() { f64::NAN } else { 0.5 * (ratios[(ratios.len() - 1) / 2] + ratios[ratios.len() / 2]) };
    drop(memory);

    let overload_rate = a.overload * best;
    eprintln!("bench: open loop at {overload_rate:.0}/s ({}x saturation, {:.0} s)", a.overload, a.duration);
    let (mut ov, ov_el) = rt.block_on(open_loop(&addr, overload_rate, d, a.max_requests, a.refine_iters));
    ov.latencies.sort_by(f64::total_cmp);
    ov.reject_latencies.sort_by(f64::total_cmp);
    let exhausted = ov.codes.get("RESOURCE_EXHAUSTED").copied().unwrap_or(0);
    let ov_other = ov.errors_other_than_exhausted();
    let alive = rt.block_on(async { connect(&addr).await.ok()?.health().await.ok() }).is_some() && child.try_wait().ok().flatten().is_none();
    let overload = json!({"offered_rate": overload_rate, "offered": ov.ok + exhausted + ov_other, "ok": ov.ok, "ok_rate": ov.ok as f64 / ov_el,
                          "resource_exhausted": exhausted, "other_errors": ov_other, "codes": ov.codes,
                          "ok_p50_ms": percentile(&ov.latencies, 0.5) * 1e3, "ok_p99_ms": percentile(&ov.latencies, 0.99) * 1e3,
                          "reject_p50_ms": percentile(&ov.reject_latencies, 0.5) * 1e3, "reject_p99_ms": percentile(&ov.reject_latencies, 0.99) * 1e3,
                          "server_alive": alive});

    let mut soak = serde_json::Value::Null;
    if a.soak > 0.0 {
        eprintln!("bench: soak, {} clients for {:.0} s", a.soak_clients, a.soak);
        let samples = Arc::new(Mutex::new(Vec::<(f64, u64)>::new()));
        let done = Arc::new(AtomicBool::new(false));
        let sampler = {
            let (samples, done) = (samples.clone(), done.clone());
            std::thread::spawn(move || {
                let t0 = Instant::now();
                while !done.load(Ordering::Relaxed) {
                    if let Some(kb) = rss_kb(pid) {
                        samples.lock().unwrap().push((t0.elapsed().as_secs_f64(), kb));
                    }
                    for _ in 0..20 {
                        if done.load(Ordering::Relaxed) {
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            })
        };
        let (t, el) = rt.block_on(closed_loop(&addr, a.soak_clients, Duration::from_secs_f64(a.soak), usize::MAX / 2, a.refine_iters, 777));
        done.store(true, Ordering::Relaxed);
        let _ = sampler.join();
        let s = samples.lock().unwrap().clone();
        // steady state: after the first 10% (refiner pool, allocator arenas, connection buffers)
        let warm = s.iter().find(|(t, _)| *t >= 0.1 * el).or(s.first()).map_or(0, |x| x.1);
        let end = s.last().map_or(0, |x| x.1);
        let max = s.iter().map(|x| x.1).max().unwrap_or(0);
        all_errors += t.codes.values().sum::<usize>();
        soak = json!({"seconds": el, "clients": a.soak_clients, "requests": t.ok, "throughput": t.ok as f64 / el, "errors": t.codes,
                      "rss_start_mib": rss_start as f64 / 1024.0, "rss_after_warmup_mib": warm as f64 / 1024.0,
                      "rss_end_mib": end as f64 / 1024.0, "rss_max_mib": max as f64 / 1024.0,
                      "rss_growth_after_warmup_mib": (end as f64 - warm as f64) / 1024.0, "samples": s.len()});
    }

    let _ = Command::new("kill").arg("-TERM").arg(pid.to_string()).status();
    let exit = child.wait().ok().and_then(|s| s.code());
    let ratio = best_e2e / best_inproc;
    let result = json!({
        "library": a.library.display().to_string(), "workers": a.workers, "worker_cpus": pinned, "queue": a.queue, "refine_iters": a.refine_iters,
        "phase_seconds": a.duration, "in_process": {"threads": a.workers, "rate": inproc_rate, "requests": inproc_n,
        "p50_ms": percentile(&inproc_lat, 0.5) * 1e3, "p99_ms": percentile(&inproc_lat, 0.99) * 1e3,
        "cpu_ms_per_query": inproc_cpu_ms},
        "closed_loop": rows, "saturating_throughput": best, "rounds": rounds, "best_in_process": best_inproc, "best_end_to_end": best_e2e,
        "end_to_end_ratio": ratio, "paired_round_ratio_median": paired_median, "overload": overload, "soak": soak,
        "closed_loop_errors": all_errors, "server_exit_code": exit,
    });

    println!("| clients | requests | throughput (req/s) | p50 (ms) | p99 (ms) | server CPU ms/req | client CPU ms/req | errors |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---|");
    for r in result["closed_loop"].as_array().into_iter().flatten() {
        println!(
            "| {} | {} | {:.0} | {:.2} | {:.2} | {:.2} | {:.2} | {} |",
            r["clients"],
            r["requests"],
            r["throughput"].as_f64().unwrap_or(0.0),
            r["p50_ms"].as_f64().unwrap_or(f64::NAN),
            r["p99_ms"].as_f64().unwrap_or(f64::NAN),
            r["server_cpu_ms_per_request"].as_f64().unwrap_or(f64::NAN),
            r["client_cpu_ms_per_request"].as_f64().unwrap_or(f64::NAN),
            if r["errors"].as_object().is_some_and(|o| o.is_empty()) { "none".to_string() } else { r["errors"].to_string() }
        );
    }
    let o = &result["overload"];
    println!(
        "| open loop {:.0}/s ({}x) | {} offered | {:.0} ok/s | {:.2} | {:.2} | | | {} RESOURCE_EXHAUSTED (p50 {:.2} ms), {} other; server alive: {} |",
        overload_rate,
        a.overload,
        o["offered"],
        o["ok_rate"].as_f64().unwrap_or(0.0),
        o["ok_p50_ms"].as_f64().unwrap_or(f64::NAN),
        o["ok_p99_ms"].as_f64().unwrap_or(f64::NAN),
        exhausted,
        o["reject_p50_ms"].as_f64().unwrap_or(f64::NAN),
        ov_other,
        alive
    );
    println!();
    println!(
        "in-process refinement rate ({} threads): {:.0} queries/s (p50 {:.2} ms); end-to-end saturating {:.0} req/s",
        a.workers,
        inproc_rate,
        percentile(&inproc_lat, 0.5) * 1e3,
        best
    );
    for r in result["closed_loop"].as_array().into_iter().flatten() {
        println!(
            "query time inside the server at {} clients: p50 {:.2} ms (in process {:.2} ms)",
            r["clients"],
            r["server_query_p50_ms"].as_f64().unwrap_or(f64::NAN),
            percentile(&inproc_lat, 0.5) * 1e3
        );
    }
    for (k, r) in rounds.iter().enumerate() {
        println!(
            "round {}: in-process {:.0} queries/s, end-to-end {:.0} req/s at {} clients: {:.1}%",
            k + 1,
            r["in_process"].as_f64().unwrap_or(f64::NAN),
            r["end_to_end"].as_f64().unwrap_or(f64::NAN),
            sat_clients,
            100.0 * r["ratio"].as_f64().unwrap_or(f64::NAN)
        );
    }
    println!(
        "end-to-end / in-process, median of {} paired rounds: {:.1}% (rounds {:.1}-{:.1}%)",
        ratios.len(),
        100.0 * paired_median,
        100.0 * ratios.first().copied().unwrap_or(f64::NAN),
        100.0 * ratios.last().copied().unwrap_or(f64::NAN)
    );
    println!("best end-to-end {best_e2e:.0} req/s / best in-process {best_inproc:.0} queries/s = {:.1}%", 100.0 * ratio);
    let best_row = result["closed_loop"]
        .as_array()
        .and_then(|rs| rs.iter().max_by(|x, y| x["throughput"].as_f64().unwrap_or(0.0).total_cmp(&y["throughput"].as_f64().unwrap_or(0.0))));
    if let Some(r) = best_row {
        let (sc, cc) = (r["server_cpu_ms_per_request"].as_f64().unwrap_or(f64::NAN), r["client_cpu_ms_per_request"].as_f64().unwrap_or(f64::NAN));
        println!(
            "CPU per query: in-process {inproc_cpu_ms:.2} ms; at {} clients the server {sc:.2} ms (server efficiency {:.1}%), the load generator {cc:.2} ms on the same cores",
            r["clients"], 100.0 * inproc_cpu_ms / sc
        );
    }
    for r in result["closed_loop"].as_array().into_iter().flatten() {
        let show = |v: &serde_json::Value| {
            v.as_object().map_or(String::new(), |o| o.iter().map(|(k, x)| format!("{k} {:.3}", x.as_f64().unwrap_or(f64::NAN))).collect::<Vec<_>>().join(", "))
        };
        println!(
            "CPU ms per request by thread at {} clients: server {}; load generator {}",
            r["clients"],
            show(&r["server_thread_cpu_ms_per_request"]),
            show(&r["client_thread_cpu_ms_per_request"])
        );
    }
    if !soak.is_null() {
        println!(
            "soak: {:.0} s, {} clients, {} requests, errors {}; server RSS start {:.1} MiB, after warm-up {:.1}, end {:.1}, max {:.1} (growth after warm-up {:+.2} MiB)",
            soak["seconds"].as_f64().unwrap_or(0.0), a.soak_clients, soak["requests"], soak["errors"], soak["rss_start_mib"].as_f64().unwrap_or(0.0),
            soak["rss_after_warmup_mib"].as_f64().unwrap_or(0.0), soak["rss_end_mib"].as_f64().unwrap_or(0.0), soak["rss_max_mib"].as_f64().unwrap_or(0.0),
            soak["rss_growth_after_warmup_mib"].as_f64().unwrap_or(0.0)
        );
    }
    println!("server exit code after SIGTERM: {exit:?}");
    if let Some(p) = &a.json {
        if let Err(e) = std::fs::write(p, serde_json::to_string_pretty(&result).unwrap_or_default()) {
            eprintln!("bench: cannot write {}: {e}", p.display());
        }
    }
    let failed = all_errors > 0 || ov_other > 0 || !alive || exit != Some(0);
    std::process::exit(if failed { 1 } else { 0 });
}
