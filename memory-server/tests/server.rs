//! The real `memory-server` binary on loopback ports (port 0), driven by the Rust client:
//! agreement with the in-process memory (bit for bit), concurrent clients, reload under load,
//! graceful shutdown with requests in flight, overload, bad and malformed input, corrupt
//! libraries, metrics, and Alg. 3's acceptance rule against the served proposals.
//!
//! The library is synthetic but real: talos-arm6 `avoid` solutions from the static warm start
//! (the planner needs Python; the Python tests use planner-built libraries).

use memmo_datasets::{write_library, LibraryMeta, TrajectoryRecord};
use memmo_memory::accept::MemoryAcceptance;
use memmo_memory::{Memory, MemoryOptions, OcpSpec, Query, Refiner};
use memmo_memory_server::auth::Token;
use memmo_memory_server::client::{ClientError, ClientOptions, MemoryClient, RemoteQuery, RemoteResult};
use memmo_memory_server::proto as pb;
use nalgebra::DVector;
use proptest::prelude::*;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::sync::{Arc, OnceLock};
use std::time::Duration;
use tonic::Code;

// ---------------------------------------------------------------------------------------------
// fixtures

fn scratch() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("memmo-server-tests-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("scratch dir");
        d
    })
}

/// A talos-arm6 avoid library: targets on a small grid behind/around the pole, each solved by
/// FDDP from the static warm start (`iters` iterations), costs filled.
fn build_library(path: &Path, y_offset: f64, iters: usize) {
    let model = Arc::new(memmo_dynamics::load_preset(memmo_dynamics::Preset::TalosArm6, None).expect("talos-arm6"));
    let q0 = model.reference_configuration("half_sitting").expect("half_sitting").clone();
    let mut x0 = q0.as_slice().to_vec();
    x0.extend(std::iter::repeat_n(0.0, model.nv));
    let nx = model.nq + model.nv;
    let mut meta = LibraryMeta::new("talos-arm6", nx, model.nv, 3);
    meta.model_hash = format!("{:016x}", model.fingerprint());
    meta.obstacle = memmo_scenario::Obstacle::pole(memmo_scenario::Pole::default(), memmo_scenario::TaskFrame::Base).to_json();
    let spec = OcpSpec::from_meta(&meta, &x0, Some(model.clone()), true, None).expect("spec");
    let mut refiner = Refiner::new(&spec).expect("refiner");
    let mut records = Vec::new();
    let mut id = 0u64;
    for &y in &[0.1, 0.25, 0.4, 0.5] {
        for &z in &[-0.15, 0.0, 0.15] {
            let theta = vec![0.65, y + y_offset, z];
            let r = refiner.solve_static(spec.world_target(&theta), None, iters).expect("static solve");
            let xs = r.xs.iter().map(|x| x.as_slice().to_vec()).collect();
            let us = r.us.iter().map(|u| u.as_slice().to_vec()).collect();
            let mut rec = TrajectoryRecord::ok(id, theta, x0.clone(), xs, us);
            rec.cost = Some(r.cost);
            records.push(rec);
            id += 1;
        }
    }
    records.push(TrajectoryRecord::failed(id, vec![0.6, 0.3, 0.0], x0, "goal_in_collision"));
    write_library(path, &meta, &records).expect("write library");
}

fn library_a() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let p = scratch().join("arm-a.parquet");
        build_library(&p, 0.0, 8);
        p
    })
}

fn library_b() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let p = scratch().join("arm-b.parquet");
        build_library(&p, 0.03, 5);
        p
    })
}

fn corrupt_library() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let p = scratch().join("corrupt.parquet");
        // a Parquet magic with garbage in between, and a truncated copy of a real file
        let mut bytes = b"PAR1".to_vec();
        bytes.extend((0..5000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8));
        bytes.extend_from_slice(b"PAR1");
        std::fs::write(&p, bytes).expect("write corrupt");
        let real = std::fs::read(library_a()).expect("read a");
        std::fs::write(scratch().join("truncated.parquet"), &real[..real.len() / 2]).expect("write truncated");
        p
    })
}

fn memory_a() -> &'static Memory {
    static M: OnceLock<Memory> = OnceLock::new();
    M.get_or_init(|| Memory::open(library_a(), &MemoryOptions::default()).expect("memory a"))
}

/// The server binary as a child process.
struct Server {
    child: Child,
    grpc: String,
    metrics: Option<String>,
    stderr: Arc<std::sync::Mutex<String>>,
}

impl Server {
    fn start(libs: &[String], extra: &[&str]) -> Self {
        Self::try_start(libs, extra).unwrap_or_else(|(code, err)| panic!("server did not start (exit {code:?}): {err}"))
    }

    /// Starts the binary; Err((exit code, stderr)) when it exits before listening.
    fn try_start(libs: &[String], extra: &[&str]) -> Result<Self, (Option<i32>, String)> {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_memory-server"));
        for l in libs {
            cmd.arg("--library").arg(l);
        }
        cmd.args(["--listen", "127.0.0.1:0", "--metrics", "127.0.0.1:0"]).args(extra);
        cmd.env_remove("MEMMO_SERVER_CONFIG").stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = cmd.spawn().expect("spawn memory-server");
        let stderr = Arc::new(std::sync::Mutex::new(String::new()));
        let mut err_pipe = child.stderr.take().expect("stderr");
        let sink = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err_pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock().unwrap().push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        });
        let mut line = String::new();
        let stdout = child.stdout.take().expect("stdout");
        let mut reader = BufReader::new(stdout);
        let n = reader.read_line(&mut line).unwrap_or(0);
        if n == 0 {
            let status = child.wait().expect("wait");
            std::thread::sleep(Duration::from_millis(50));
            return Err((status.code(), stderr.lock().unwrap().clone()));
        }
        let v: serde_json::Value = serde_json::from_str(&line).expect("listening line is JSON");
        assert_eq!(v["event"], "listening");
        let grpc = v["grpc"].as_str().expect("grpc addr").to_string();
        let metrics = v["metrics"].as_str().map(str::to_string);
        Ok(Self { child, grpc, metrics, stderr })
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// (thread name, scheduling policy number of `sched(7)`: 0 normal, 3 batch) of every
    /// thread, from `/proc/PID/task/*/stat` (field 41).
    fn thread_policies(&self) -> Vec<(String, i64)> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(format!("/proc/{}/task", self.pid())).expect("task dir").flatten() {
            let Ok(s) = std::fs::read_to_string(e.path().join("stat")) else { continue };
            let (open, close) = (s.find('(').unwrap(), s.rfind(')').unwrap());
            let fields: Vec<&str> = s[close + 1..].split_whitespace().collect();
            out.push((s[open + 1..close].to_string(), fields[38].parse().unwrap()));
        }
        out
    }

    /// (thread name, `Cpus_allowed_list`) of every thread, from `/proc/PID/task/*/status`.
    fn thread_cpus(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(format!("/proc/{}/task", self.pid())).expect("task dir").flatten() {
            let Ok(s) = std::fs::read_to_string(e.path().join("status")) else { continue };
            let field = |k: &str| s.lines().find_map(|l| l.strip_prefix(k)).map(|v| v.trim().to_string()).unwrap_or_default();
            out.push((field("Name:"), field("Cpus_allowed_list:")));
        }
        out
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill").arg(format!("-{sig}")).arg(self.pid().to_string()).status().expect("kill").success();
        assert!(ok, "kill -{sig} failed");
    }

    /// SIGTERM and wait; returns the exit code.
    fn terminate(mut self) -> Option<i32> {
        self.signal("TERM");
        let code = self.child.wait().expect("wait").code();
        std::mem::forget(self);
        code
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    fn scrape(&self) -> String {
        let addr = self.metrics.as_ref().expect("metrics enabled");
        let mut s = std::net::TcpStream::connect(addr).expect("connect metrics");
        s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n").expect("write");
        let mut out = String::new();
        s.read_to_string(&mut out).expect("read");
        out
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn lib_arg(name: &str, p: &Path) -> String {
    format!("{name}={}", p.display())
}

fn metric(text: &str, name_and_labels: &str) -> f64 {
    text.lines().find_map(|l| l.strip_prefix(name_and_labels).and_then(|r| r.strip_prefix(' ')).and_then(|v| v.trim().parse().ok())).unwrap_or(0.0)
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("runtime")
}

fn targets() -> Vec<Vec<f64>> {
    vec![vec![0.65, 0.45, 0.0], vec![0.62, 0.12, -0.1], vec![0.7, 0.33, 0.12], vec![0.6, 0.5, -0.18], vec![0.66, 0.2, 0.05]]
}

fn perturbed_x0(scale: f64) -> Vec<f64> {
    let mut x = memory_a().spec().x0.as_slice().to_vec();
    for (i, v) in x.iter_mut().enumerate() {
        *v += scale * ((i as f64 * 0.7).sin());
    }
    x
}

fn assert_bits(a: &[DVector<f64>], b: &[DVector<f64>], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(x.len(), y.len(), "{what}[{i}] length");
        for (j, (p, q)) in x.iter().zip(y.iter()).enumerate() {
            assert_eq!(p.to_bits(), q.to_bits(), "{what}[{i}][{j}]: {p} vs {q}");
        }
    }
}

fn assert_same(remote: &RemoteResult, q: &Query) {
    let local = memory_a().query(q).expect("in-process query");
    assert_eq!(remote.neighbour, local.neighbour);
    assert_eq!(remote.distance.to_bits(), local.distance.to_bits());
    assert_eq!(remote.cost.to_bits(), local.refined.cost.to_bits(), "cost {} vs {}", remote.cost, local.refined.cost);
    assert_eq!(remote.iterations, local.refined.iterations);
    assert_eq!(remote.converged, local.refined.converged);
    // one column per knot, each the in-process vector bit for bit
    assert_eq!((remote.xs.ncols(), remote.us.ncols()), (local.refined.xs.len(), local.refined.us.len()));
    assert_bits(&remote.xs_vectors(), &local.refined.xs, "xs");
    assert_bits(&remote.us_vectors(), &local.refined.us, "us");
    assert_eq!(remote.candidates.len(), local.candidates.len());
    for (a, b) in remote.candidates.iter().zip(&local.candidates) {
        assert_eq!((a.id, a.cost.to_bits()), (b.id, b.cost.to_bits()));
    }
}

fn remote_query(q: &Query) -> RemoteQuery {
    RemoteQuery { library: None, target: q.target.clone(), x0: q.x0.clone(), k: q.k, refine_iters: q.refine_iters, deadline: None, diagnostics: false }
}

fn code_of<T: std::fmt::Debug>(r: &Result<T, ClientError>) -> Code {
    match r {
        Ok(_) => Code::Ok,
        Err(e) => e.code(),
    }
}

// ---------------------------------------------------------------------------------------------
// tests

#[test]
fn queries_agree_bit_for_bit_with_the_in_process_memory() {
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "2", "--queue", "8"]);
    rt().block_on(async {
        let mut c = MemoryClient::connect(&server.grpc).await.expect("connect");
        let h = c.health().await.expect("health");
        assert_eq!(h.status, pb::health_response::Status::Serving as i32);
        let info = c.info().await.expect("info");
        assert_eq!(info.default_library, "arm");
        let lib = &info.libraries[0];
        assert_eq!((lib.model.as_str(), lib.nx, lib.nu, lib.theta_dim, lib.horizon, lib.trajectories), ("talos-arm6", 12, 6, 3, 100, 12));
        assert_eq!(lib.x0, memory_a().spec().x0.as_slice());
        let meta: serde_json::Value = serde_json::from_str(&lib.meta_json).expect("meta json");
        assert_eq!(meta["ocp"], "avoid");
        for (i, t) in targets().iter().enumerate() {
            for (k, iters, x0) in [(1, 2, None), (3, 2, None), (1, 0, None), (2, 5, Some(perturbed_x0(0.01)))] {
                let q = Query { target: t.clone(), x0: x0.clone(), k, refine_iters: iters };
                let mut rq = remote_query(&q);
                rq.library = if i % 2 == 0 { Some("arm".into()) } else { None };
                rq.diagnostics = k == 1;
                let r = c.query(&rq).await.expect("query");
                assert_same(&r, &q);
                assert_eq!((r.library.as_str(), r.generation), ("arm", 1));
                assert_eq!(r.target_world, memory_a().spec().world_target(t).to_vec());
                assert_eq!(r.neighbour_theta, memory_a().theta(r.neighbour).unwrap());
                if rq.diagnostics {
                    let (hand, clearance) = memory_a()
                        .with_refiner(|f| Ok((f.hand_position(r.xs_vectors().last().unwrap().as_slice())?, f.min_clearance(&r.xs_vectors())?)))
                        .unwrap();
                    assert_eq!(r.final_hand, Some(hand));
                    assert_eq!(r.min_clearance.map(f64::to_bits), Some(clearance.to_bits()));
                } else {
                    assert!(r.final_hand.is_none() && r.min_clearance.is_none());
                }
                let t = r.timings;
                assert!(t.memory.total_s >= 0.0 && t.server_s >= t.memory.total_s && t.rpc_s >= t.server_s);
            }
        }
    });
    let text = server.scrape();
    assert!(text.starts_with("HTTP/1.1 200 OK"), "{text}");
    assert_eq!(metric(&text, "memmo_requests_total{method=\"Query\",code=\"OK\"}"), 20.0);
    assert_eq!(metric(&text, "memmo_request_duration_seconds_count{method=\"Query\"}"), 20.0);
    assert_eq!(metric(&text, "memmo_workers"), 2.0);
    assert_eq!(metric(&text, "memmo_queue_capacity"), 8.0);
    assert_eq!(metric(&text, "memmo_library_generation{library=\"arm\"}"), 1.0);
    assert!(metric(&text, "process_resident_memory_bytes") > 0.0);
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn concurrent_clients_get_their_own_answers() {
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "2", "--queue", "16", "--pin-workers", "on"]);
    let failures = rt().block_on(async {
        let base = MemoryClient::connect(&server.grpc).await.expect("connect");
        let mut tasks = Vec::new();
        for c in 0..8usize {
            // half the clients share one HTTP/2 connection, half have their own
            let shared = base.clone();
            let addr = server.grpc.clone();
            tasks.push(tokio::spawn(async move {
                let mut client = if c % 2 == 0 { shared } else { MemoryClient::connect(&addr).await.expect("connect") };
                let mut answers = Vec::new();
                for i in 0..6usize {
                    let t = &targets()[(c + i) % 5];
                    let q = Query { target: t.clone(), x0: Some(perturbed_x0(0.002 * c as f64)), k: 1 + (i % 2), refine_iters: 2 };
                    answers.push((q.clone(), client.query(&remote_query(&q)).await));
                }
                answers
            }));
        }
        let mut failures = 0;
        for t in tasks {
            for (q, r) in t.await.expect("task") {
                match r {
                    Ok(r) => assert_same(&r, &q),
                    Err(e) => {
                        eprintln!("failed: {e}");
                        failures += 1;
                    }
                }
            }
        }
        failures
    });
    assert_eq!(failures, 0);
    // the default front end: one thread (the main one) under SCHED_BATCH; the refinement
    // workers keep the normal policy
    let policies = server.thread_policies();
    assert!(policies.contains(&("memory-server".to_string(), 3)), "{policies:?}");
    assert_eq!(policies.iter().filter(|(n, p)| n.starts_with("memmo-refine") && *p == 0).count(), 2, "{policies:?}");
    assert!(!policies.iter().any(|(n, _)| n.starts_with("memmo-io")), "{policies:?}");
    // --pin-workers on: each worker on one CPU of the server's, distinct ones while they last
    let cpus = server.thread_cpus();
    let process = cpus.iter().find(|(n, _)| n == "memory-server").map(|(_, c)| c.clone()).expect("main thread");
    let workers: Vec<&String> = cpus.iter().filter(|(n, _)| n.starts_with("memmo-refine")).map(|(_, c)| c).collect();
    assert_eq!(workers.len(), 2, "{cpus:?}");
    assert!(workers.iter().all(|c| c.parse::<usize>().is_ok()), "{cpus:?}");
    if process.contains(',') || process.contains('-') {
        assert_ne!(workers[0], workers[1], "{cpus:?}");
    }
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn reload_under_load_drops_nothing_and_refuses_bad_files() {
    let _ = corrupt_library();
    let swap = scratch().join("swap.parquet");
    std::fs::copy(library_a(), &swap).expect("copy");
    let server = Server::start(&[lib_arg("arm", &swap), lib_arg("other", library_b())], &["--workers", "2", "--queue", "16"]);
    let memory_b = Memory::open(library_b(), &MemoryOptions::default()).expect("memory b");
    let (errors, by_generation) = rt().block_on(async {
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut load = Vec::new();
        for c in 0..4usize {
            let addr = server.grpc.clone();
            let stop = stop.clone();
            load.push(tokio::spawn(async move {
                let mut client = MemoryClient::connect(&addr).await.expect("connect");
                let mut seen = Vec::new();
                let mut errors = Vec::new();
                let mut i = 0usize;
                while !stop.load(Ordering::SeqCst) && i < 400 {
                    let t = targets()[(c + i) % 5].clone();
                    match client.query(&RemoteQuery { library: Some("arm".into()), ..RemoteQuery::new(&t) }).await {
                        Ok(r) => seen.push((r.generation, t, r.neighbour, r.cost)),
                        Err(e) => errors.push(e.to_string()),
                    }
                    i += 1;
                }
                (seen, errors)
            }));
        }
        let mut admin = MemoryClient::connect(&server.grpc).await.expect("connect");
        let wait_some = || tokio::time::sleep(Duration::from_millis(60));
        wait_some().await;
        // same file twice, then the other library's file, then bad files: refused, still gen 4
        let r = admin.reload(Some("arm"), None).await.expect("reload 1");
        assert_eq!(r.generation, 2);
        wait_some().await;
        let r = admin.reload(None, None).await.expect("reload default");
        assert_eq!((r.library.as_str(), r.generation), ("arm", 3));
        wait_some().await;
        let r = admin.reload(Some("arm"), Some(library_b().to_str().unwrap())).await.expect("reload to b");
        assert_eq!((r.generation, r.trajectories), (4, 12));
        wait_some().await;
        for (bad, code) in [
            (corrupt_library().clone(), Code::InvalidArgument),
            (scratch().join("truncated.parquet"), Code::InvalidArgument),
            (scratch().join("does-not-exist.parquet"), Code::NotFound),
        ] {
            let e = admin.reload(Some("arm"), Some(bad.to_str().unwrap())).await.expect_err("bad file refused");
            assert_eq!(e.code(), code, "{e}");
            assert!(e.to_string().contains("keeps serving generation 4"), "{e}");
        }
        let e = admin.reload(Some("nope"), None).await.expect_err("unknown library");
        assert_eq!(e.code(), Code::NotFound);
        // the corrupt file replaced the swapped path on disk: reloading it is refused too
        std::fs::copy(corrupt_library(), &swap).expect("overwrite");
        let e = admin.reload(Some("arm"), Some(swap.to_str().unwrap())).await.expect_err("corrupt in place");
        assert_eq!(e.code(), Code::InvalidArgument);
        wait_some().await;
        stop.store(true, Ordering::SeqCst);
        let info = admin.info().await.expect("info");
        assert_eq!(info.libraries.iter().map(|l| (l.name.as_str(), l.generation)).collect::<Vec<_>>(), vec![("arm", 4), ("other", 1)]);
        let mut errors = Vec::new();
        let mut seen = Vec::new();
        for t in load {
            let (s, e) = t.await.expect("task");
            seen.extend(s);
            errors.extend(e);
        }
        (errors, seen)
    });
    assert!(errors.is_empty(), "failed in-flight/under-load requests: {errors:?}");
    // answers of generation 4 come from library b, earlier ones from a; generations only grow per client
    let mut gens = std::collections::BTreeSet::new();
    for (generation, t, neighbour, cost) in &by_generation {
        gens.insert(*generation);
        let m = if *generation >= 4 { &memory_b } else { memory_a() };
        let local = m.query(&Query::new(t)).expect("local");
        assert_eq!((local.neighbour, local.refined.cost.to_bits()), (*neighbour, cost.to_bits()), "generation {generation}");
    }
    assert!(gens.contains(&1) && gens.contains(&4), "load spanned the reloads: {gens:?}");
    let text = server.scrape();
    assert_eq!(metric(&text, "memmo_reloads_total{library=\"arm\",result=\"ok\"}"), 3.0);
    assert_eq!(metric(&text, "memmo_reloads_total{library=\"arm\",result=\"refused\"}"), 4.0);
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn sigterm_drains_in_flight_requests() {
    // a multi-threaded front end under the normal policy drains the same way
    let server = Server::start(
        &[lib_arg("arm", library_a())],
        &["--workers", "1", "--queue", "8", "--io-threads", "2", "--io-policy", "normal", "--pin-workers", "off"],
    );
    let policies = server.thread_policies();
    // two runtime workers (and the runtime's blocking threads, named alike)
    assert!(policies.iter().filter(|(n, _)| n.starts_with("memmo-io")).count() >= 2, "{policies:?}");
    assert!(policies.iter().all(|(_, p)| *p == 0), "{policies:?}");
    // --pin-workers off: the worker may run wherever the process may
    let cpus = server.thread_cpus();
    let process = cpus.iter().find(|(n, _)| n == "memory-server").map(|(_, c)| c.clone()).expect("main thread");
    assert!(cpus.iter().filter(|(n, _)| n.starts_with("memmo-refine")).all(|(_, c)| *c == process), "{cpus:?}");
    let results = rt().block_on(async {
        let mut tasks = Vec::new();
        for i in 0..5usize {
            let addr = server.grpc.clone();
            tasks.push(tokio::spawn(async move {
                let mut c = MemoryClient::connect(&addr).await.expect("connect");
                let q = Query { target: targets()[i].clone(), x0: None, k: 1, refine_iters: 40 };
                (q.clone(), c.query(&remote_query(&q)).await)
            }));
        }
        // wait (bounded) until all five are admitted: one running, four queued
        let mut probe = MemoryClient::connect(&server.grpc).await.expect("connect");
        for _ in 0..500 {
            let h = probe.health().await.expect("health");
            if h.busy_workers + h.queue_depth >= 5 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        drop(probe);
        server.signal("TERM");
        let mut results = Vec::new();
        for t in tasks {
            results.push(t.await.expect("task"));
        }
        results
    });
    for (q, r) in &results {
        match r {
            Ok(r) => assert_same(r, q),
            Err(e) => panic!("in-flight request failed during shutdown: {e}\nserver log:\n{}", server.stderr()),
        }
    }
    let mut server = server;
    let status = server.child.wait().expect("wait");
    assert_eq!(status.code(), Some(0), "{}", server.stderr());
    assert!(server.stderr().contains("draining"), "{}", server.stderr());
    // nothing listens any more
    let after = rt().block_on(MemoryClient::connect(&server.grpc));
    assert_eq!(code_of(&after), Code::Unavailable);
}

#[test]
fn overload_is_answered_at_once_with_resource_exhausted() {
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "1", "--queue", "2"]);
    let (codes, probe) = rt().block_on(async {
        let c = MemoryClient::connect(&server.grpc).await.expect("connect");
        // a burst of slow queries against 1 worker + 2 queue slots
        let mut tasks = Vec::new();
        for i in 0..24usize {
            let mut c = c.clone();
            tasks.push(tokio::spawn(async move {
                let q = RemoteQuery { refine_iters: 60, ..RemoteQuery::new(&targets()[i % 5]) };
                code_of(&c.query(&q).await)
            }));
        }
        // deterministic probe: once the pool is known to be full, one more is refused
        let mut h = c.clone();
        let mut probe = None;
        for _ in 0..500 {
            let s = h.health().await.expect("health");
            if s.busy_workers + s.queue_depth >= 3 {
                let mut p = c.clone();
                probe = Some(code_of(&p.query(&RemoteQuery::new(&targets()[0])).await));
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let mut codes = Vec::new();
        for t in tasks {
            codes.push(t.await.expect("task"));
        }
        (codes, probe)
    });
    let ok = codes.iter().filter(|c| **c == Code::Ok).count();
    let exhausted = codes.iter().filter(|c| **c == Code::ResourceExhausted).count();
    assert_eq!(ok + exhausted, codes.len(), "only OK and RESOURCE_EXHAUSTED: {codes:?}");
    assert!(ok >= 3 && exhausted >= 1, "{ok} ok, {exhausted} exhausted");
    if let Some(p) = probe {
        assert_eq!(p, Code::ResourceExhausted);
    }
    let text = server.scrape();
    let expected = exhausted + usize::from(probe == Some(Code::ResourceExhausted));
    assert_eq!(metric(&text, "memmo_rejections_total{reason=\"queue_full\"}"), expected as f64);
    assert_eq!(metric(&text, "memmo_requests_total{method=\"Query\",code=\"RESOURCE_EXHAUSTED\"}"), expected as f64);
    // and it still answers correctly
    rt().block_on(async {
        let mut c = MemoryClient::connect(&server.grpc).await.expect("connect");
        let q = Query::new(&targets()[2]);
        assert_same(&c.query(&remote_query(&q)).await.expect("after overload"), &q);
    });
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn deadlines_are_honoured() {
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "1", "--queue", "8"]);
    rt().block_on(async {
        let c = MemoryClient::connect(&server.grpc).await.expect("connect");
        // occupy the worker, then a short-deadline query behind it expires in the queue
        let mut slow = c.clone();
        let blocker = tokio::spawn(async move { slow.query(&RemoteQuery { refine_iters: 80, ..RemoteQuery::new(&targets()[1]) }).await });
        let mut h = c.clone();
        for _ in 0..500 {
            if h.health().await.expect("health").busy_workers >= 1 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let mut q = c.clone();
        let r = q.query(&RemoteQuery { deadline: Some(Duration::from_millis(1)), ..RemoteQuery::new(&targets()[0]) }).await;
        assert_eq!(code_of(&r), Code::DeadlineExceeded, "{r:?}");
        assert!(blocker.await.expect("task").is_ok());
        // a generous deadline is met
        let r = q.query(&RemoteQuery { deadline: Some(Duration::from_secs(30)), ..RemoteQuery::new(&targets()[0]) }).await;
        assert!(r.is_ok(), "{r:?}");
    });
    assert!(metric(&server.scrape(), "memmo_rejections_total{reason=\"deadline\"}") >= 1.0);
    assert_eq!(server.terminate(), Some(0));
}

/// Raw bytes in and out, to send what a well-behaved client never would.
#[derive(Clone, Default)]
struct RawCodec;

struct RawEncoder;
struct RawDecoder;

impl tonic::codec::Encoder for RawEncoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut tonic::codec::EncodeBuf<'_>) -> Result<(), Self::Error> {
        use bytes::BufMut;
        dst.put_slice(&item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawDecoder {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(&mut self, src: &mut tonic::codec::DecodeBuf<'_>) -> Result<Option<Vec<u8>>, Self::Error> {
        use bytes::Buf;
        let mut v = vec![0u8; src.remaining()];
        src.copy_to_slice(&mut v);
        Ok(Some(v))
    }
}

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawEncoder;
    type Decoder = RawDecoder;
    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }
    fn decoder(&mut self) -> RawDecoder {
        RawDecoder
    }
}

async fn raw_call(channel: tonic::transport::Channel, path: &'static str, body: Vec<u8>) -> Code {
    let mut grpc = tonic::client::Grpc::new(channel).max_decoding_message_size(64 << 20);
    if grpc.ready().await.is_err() {
        return Code::Unavailable;
    }
    match grpc.unary(tonic::Request::new(body), tonic::codegen::http::uri::PathAndQuery::from_static(path), RawCodec).await {
        Ok(_) => Code::Ok,
        Err(s) => s.code(),
    }
}

fn arb_values() -> impl Strategy<Value = Vec<f64>> {
    let value = prop_oneof![
        4 => -1.0f64..1.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-0.0),
        1 => any::<f64>(),
    ];
    prop::collection::vec(value, 0..16)
}

/// A request the server must answer with OK: known library, finite 3-D target, no x0, sane k.
fn arb_valid_request() -> impl Strategy<Value = pb::QueryRequest> {
    (prop_oneof![Just(String::new()), Just("arm".to_string())], prop::collection::vec(-1.0f64..1.0, 3), 1u32..4, (0u32..3).prop_map(Some), any::<bool>())
        .prop_map(|(library, target, k, refine_iters, diagnostics)| pb::QueryRequest {
            library,
            target,
            x0: Vec::new(),
            k,
            refine_iters,
            deadline_ms: 0.0,
            diagnostics,
        })
}

fn arb_request() -> impl Strategy<Value = pb::QueryRequest> {
    prop_oneof![4 => arb_any_request(), 1 => arb_valid_request()]
}

fn arb_any_request() -> impl Strategy<Value = pb::QueryRequest> {
    (
        prop_oneof![Just(String::new()), Just("arm".to_string()), "[a-z\\-]{0,12}", ".{0,40}"],
        prop_oneof![3 => arb_values(), 1 => Just(vec![0.65, 0.3, 0.0])],
        prop_oneof![2 => Just(Vec::new()), 2 => arb_values(), 1 => Just(vec![0.0; 12])],
        prop_oneof![Just(0u32), 1u32..70, any::<u32>()],
        prop_oneof![Just(None), (0u32..6).prop_map(Some), any::<u32>().prop_map(Some)],
        prop_oneof![Just(0.0f64), Just(-1.0), Just(f64::NAN), Just(f64::INFINITY), 0.0f64..5.0, Just(1e12)],
        any::<bool>(),
    )
        .prop_map(|(library, target, x0, k, refine_iters, deadline_ms, diagnostics)| pb::QueryRequest {
            library,
            target,
            x0,
            k,
            refine_iters,
            deadline_ms,
            diagnostics,
        })
}

#[test]
fn random_and_malformed_requests_never_break_the_server() {
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "2", "--queue", "32", "--max-message-bytes", "65536"]);
    let runtime = rt();
    let client = runtime.block_on(MemoryClient::connect(&server.grpc)).expect("connect");
    let seen = Arc::new(std::sync::Mutex::new(std::collections::BTreeMap::<&'static str, usize>::new()));
    let allowed = [Code::Ok, Code::InvalidArgument, Code::NotFound, Code::DeadlineExceeded, Code::Aborted];
    // a fixed seed: the same 160 requests on every run, so a failure reproduces
    let config = ProptestConfig { cases: 160, failure_persistence: None, ..ProptestConfig::default() };
    let mut runner =
        proptest::test_runner::TestRunner::new_with_rng(config, proptest::test_runner::TestRng::deterministic_rng(proptest::test_runner::RngAlgorithm::ChaCha));
    runner
        .run(&arb_request(), |req| {
            let mut c = client.clone();
            let r = runtime.block_on(c.query_raw(req.clone()));
            let code = code_of(&r);
            *seen.lock().unwrap().entry(memmo_memory_server::metrics::code_name(code)).or_insert(0) += 1;
            prop_assert!(allowed.contains(&code), "{req:?} -> {r:?}");
            let well_formed = matches!(req.library.as_str(), "" | "arm")
                && req.target.len() == 3
                && req.target.iter().all(|v| v.is_finite())
                && req.x0.is_empty()
                && (1..4).contains(&req.k)
                && req.refine_iters.is_some_and(|n| n < 3)
                && req.deadline_ms == 0.0;
            prop_assert!(!well_formed || code == Code::Ok, "{req:?} -> {r:?}");
            if let Err(e) = &r {
                prop_assert!(!e.to_string().is_empty());
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}\nserver log:\n{}", server.stderr()));
    eprintln!("codes over random requests: {:?}", seen.lock().unwrap());
    let counts = seen.lock().unwrap().clone();
    assert!(counts.get("INVALID_ARGUMENT").copied().unwrap_or(0) > 10 && counts.get("OK").copied().unwrap_or(0) > 0, "{counts:?}");

    // bytes that are not a QueryRequest, an empty body, an oversized one, an unknown method
    let cases: Vec<(&'static str, Vec<u8>, Code)> = vec![
        ("/memmo.memory.v1.MemoryService/Query", vec![0xff; 64], Code::InvalidArgument),
        ("/memmo.memory.v1.MemoryService/Query", vec![0x12, 0x80, 0x80, 0x80, 0x80, 0x10], Code::InvalidArgument),
        ("/memmo.memory.v1.MemoryService/Query", vec![0x0a, 0x05, b'a'], Code::InvalidArgument),
        ("/memmo.memory.v1.MemoryService/Query", vec![0u8; 200_000], Code::InvalidArgument),
        ("/memmo.memory.v1.MemoryService/Reload", vec![0x0a, 0xff, 0xff], Code::InvalidArgument),
        ("/memmo.memory.v1.MemoryService/Nope", vec![], Code::Unimplemented),
        // an empty message is a valid QueryRequest with an empty target
        ("/memmo.memory.v1.MemoryService/Query", vec![], Code::InvalidArgument),
        ("/memmo.memory.v1.MemoryService/Health", vec![], Code::Ok),
    ];
    runtime.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{}", server.grpc)).unwrap().connect().await.expect("channel");
        for (path, body, expected) in cases {
            let n = body.len();
            let code = raw_call(channel.clone(), path, body).await;
            assert_eq!(code, expected, "{path} with {n} bytes");
        }
        // a raw TCP peer that speaks garbage, then hangs up
        let mut s = tokio::net::TcpStream::connect(&server.grpc).await.expect("tcp");
        use tokio::io::AsyncWriteExt;
        let _ = s.write_all(b"GET / HTTP/1.1\r\n\r\nthis is not http/2").await;
        drop(s);
        // still correct afterwards
        let mut c = client.clone();
        for t in targets() {
            let q = Query::new(&t);
            assert_same(&c.query(&remote_query(&q)).await.expect("after abuse"), &q);
        }
    });
    let text = server.scrape();
    assert!(metric(&text, "memmo_rejections_total{reason=\"malformed\"}") >= 5.0, "{text}");
    assert_eq!(metric(&text, "memmo_requests_total{method=\"Query\",code=\"INTERNAL\"}"), 0.0);
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn corrupt_or_missing_library_at_start_up_is_refused() {
    for bad in [corrupt_library().clone(), scratch().join("truncated.parquet"), scratch().join("missing.parquet")] {
        let Err((code, err)) = Server::try_start(&[lib_arg("arm", library_a()), lib_arg("bad", &bad)], &[]) else { panic!("started with {}", bad.display()) };
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains("library 'bad'") && err.contains(bad.file_name().unwrap().to_str().unwrap()), "{err}");
    }
    // configuration errors: exit 2 with one line
    let Err((code, err)) = Server::try_start(&[], &[]) else { panic!("started without a library") };
    assert_eq!(code, Some(2), "{err}");
    let Err((code, _)) = Server::try_start(&[lib_arg("arm", library_a())], &["--workers", "0"]) else { panic!("started with 0 workers") };
    assert_eq!(code, Some(2));
}

#[test]
fn config_file_and_environment() {
    let dir = scratch().join("config");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(library_a(), dir.join("lib.parquet")).unwrap();
    let f = dir.join("server.toml");
    std::fs::write(&f, "library = [\"arm=lib.parquet\"]\nworkers = 3\nqueue = 5\nmetrics = \"off\"\n").unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_memory-server"));
    cmd.args(["--config", f.to_str().unwrap()])
        .env("MEMMO_SERVER_LISTEN", "127.0.0.1:0")
        .env("MEMMO_SERVER_QUEUE", "7")
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    let mut child = cmd.spawn().expect("spawn");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).expect("line");
    let v: serde_json::Value = serde_json::from_str(&line).expect("json");
    // file: workers 3, metrics off; environment beats the file for the queue
    assert_eq!((v["workers"].as_u64(), v["queue"].as_u64(), v["metrics"].is_null()), (Some(3), Some(7), true));
    let addr = v["grpc"].as_str().unwrap().to_string();
    let info = rt().block_on(async { MemoryClient::connect(&addr).await.unwrap().info().await.unwrap() });
    assert_eq!((info.workers, info.queue_capacity, info.default_library.as_str()), (3, 7, "arm"));
    let _ = Command::new("kill").arg("-INT").arg(child.id().to_string()).status();
    assert_eq!(child.wait().unwrap().code(), Some(0));
}

#[test]
fn alg3_acceptance_against_the_served_proposal() {
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "1"]);
    let spec = memory_a().spec().clone();
    let mut mpc = Refiner::new(&spec).expect("mpc ocp");
    let mut accept = MemoryAcceptance::new();
    let runtime = rt();
    let mut client = runtime.block_on(MemoryClient::connect(&server.grpc)).expect("connect");
    let mut accepted = 0;
    for t in targets() {
        // the MPC's current solution: a few iterations from the static warm start (Alg. 3 line 9
        // cut short, as when the target just jumped behind the pole)
        let world = spec.world_target(&t);
        mpc.solve_static(world, None, 3).expect("static");
        let proposal = runtime.block_on(client.query(&RemoteQuery::new(&t))).expect("proposal");
        let (proposal_xs, proposal_us) = (proposal.xs_vectors(), proposal.us_vectors());
        let (cur_xs, cur_us) = (mpc.solver_mut().xs.clone(), mpc.solver_mut().us.clone());
        let d = accept.decide_solver(mpc.solver_mut(), &proposal_xs, &proposal_us).expect("decide");
        // independent evaluation of both costs under the MPC's problem
        let x0 = mpc.solver_mut().problem.x0().clone();
        let (mut sx, mut su) = (Vec::new(), Vec::new());
        MemoryAcceptance::shift_into(&cur_xs, &cur_us, &x0, &mut sx, &mut su);
        let current = mpc.solver_mut().problem.calc(&sx, &su).expect("calc");
        let mut px = proposal_xs.clone();
        px[0] = x0.clone();
        let memory = mpc.solver_mut().problem.calc(&px, &proposal_us).expect("calc");
        assert_eq!((d.current_cost.to_bits(), d.memory_cost.to_bits()), (current.to_bits(), memory.to_bits()));
        assert_eq!(d.accepted, memory < current);
        // the proposal's cost under the current OCP is the memory's own (same OCP, same x0)
        assert_eq!(memory.to_bits(), proposal.cost.to_bits());
        let (wx, wu) = accept.warm_start();
        assert_eq!(wx, if d.accepted { &px[..] } else { &sx[..] });
        assert_eq!(wu, if d.accepted { &proposal_us[..] } else { &su[..] });
        accepted += usize::from(d.accepted);
        // and the MPC iterates from it
        let (wx, wu) = (wx.to_vec(), wu.to_vec());
        mpc.solver_mut().solve(Some(&wx), Some(&wu), 1, false, None).expect("one MPC iteration");
    }
    assert!(accepted >= 1, "the memory's refined warm start beats a 3-iteration static solve somewhere");
    // a converged current solution for the same target is kept over an unrefined proposal
    let t = targets()[0].clone();
    let first = runtime.block_on(client.query(&RemoteQuery { refine_iters: 40, ..RemoteQuery::new(&t) })).expect("q");
    let world = spec.world_target(&t);
    let polished = mpc.refine(world, None, &first.xs_vectors(), &first.us_vectors(), 60).expect("polish");
    mpc.solver_mut().xs = polished.xs.clone();
    mpc.solver_mut().us = polished.us.clone();
    let raw = runtime.block_on(client.query(&RemoteQuery { refine_iters: 0, ..RemoteQuery::new(&t) })).expect("raw");
    let d = accept.decide_solver(mpc.solver_mut(), &raw.xs_vectors(), &raw.us_vectors()).expect("decide");
    eprintln!("converged current {:.4} vs unrefined proposal {:.4}", d.current_cost, d.memory_cost);
    assert_eq!(d.accepted, d.memory_cost < d.current_cost);
    assert!(!d.accepted, "a converged solution beats the unrefined neighbour");
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn in_process_start_and_shutdown() {
    // The library API used by embedders: start on the current runtime, query, shut down.
    let runtime = rt();
    runtime.block_on(async {
        let lib = memmo_memory_server::config::LibrarySpec { name: "arm".into(), path: library_a().clone() };
        let handle = memmo_memory_server::start(memmo_memory_server::config::ServerConfig::loopback(vec![lib], 2, 4)).await.expect("start");
        let mut c = MemoryClient::connect(&handle.grpc.to_string()).await.expect("connect");
        let q = Query::new(&targets()[3]);
        assert_same(&c.query(&remote_query(&q)).await.expect("query"), &q);
        handle.shutdown().await.expect("shutdown");
        let bad = memmo_memory_server::config::LibrarySpec { name: "bad".into(), path: corrupt_library().clone() };
        let e = memmo_memory_server::start(memmo_memory_server::config::ServerConfig::loopback(vec![bad], 1, 1)).await.expect_err("corrupt");
        assert!(e.to_string().contains("library 'bad'"), "{e}");
    });
}

// ---------------------------------------------------------------------------------------------
// reload confinement, tokens, probes, deadlines (issue 16 section 2)

/// library a's trajectories under another obstacle: a library of another kind.
fn library_other_pole(path: &Path) {
    let lib = memmo_datasets::Library::open(library_a(), None).expect("open a");
    let mut meta = lib.meta.clone();
    meta.obstacle = serde_json::json!({"type": "pole", "x": 0.55, "y": 0.3, "radius": 0.02, "length": 2.0});
    write_library(path, &meta, &lib.records).expect("write other-pole library");
}

#[test]
fn reload_is_confined_to_regular_files_of_the_library_dir() {
    let dir = scratch().join("confined");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(library_a(), dir.join("arm.parquet")).unwrap();
    std::fs::copy(library_b(), dir.join("next.parquet")).unwrap();
    library_other_pole(&dir.join("other-pole.parquet"));
    let fifo = dir.join("fifo.parquet");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
    let server = Server::start(&[lib_arg("arm", &dir.join("arm.parquet"))], &["--workers", "1", "--library-dir", dir.to_str().unwrap()]);
    rt().block_on(async {
        let mut c = MemoryClient::connect(&server.grpc).await.expect("connect");
        // outside the directory: refused, whatever the file
        for outside in [library_a().to_str().unwrap().to_string(), "../arm-a.parquet".into(), "/etc/passwd".into()] {
            let e = c.reload(Some("arm"), Some(&outside)).await.expect_err("outside");
            assert_eq!(e.code(), Code::PermissionDenied, "{outside}: {e}");
            assert!(e.to_string().contains("outside the library directory") && e.to_string().contains("keeps serving generation 1"), "{e}");
        }
        // a FIFO nobody writes to: refused at once, nothing left blocked
        let e = c.reload(Some("arm"), Some(fifo.to_str().unwrap())).await.expect_err("fifo");
        assert_eq!(e.code(), Code::InvalidArgument, "{e}");
        assert!(e.to_string().contains("not a regular file"), "{e}");
        // a relative path is taken in the directory
        let r = c.reload(Some("arm"), Some("next.parquet")).await.expect("relative reload");
        assert_eq!((r.generation, r.trajectories), (2, 12));
        assert_eq!(Path::new(&r.path), std::fs::canonicalize(dir.join("next.parquet")).unwrap());
        // another obstacle under the same name: refused unless forced
        let e = c.reload(Some("arm"), Some("other-pole.parquet")).await.expect_err("mismatch");
        assert_eq!(e.code(), Code::FailedPrecondition, "{e}");
        assert!(e.to_string().contains("obstacle") && e.to_string().contains("force"), "{e}");
        assert_eq!(c.info().await.unwrap().libraries[0].generation, 2);
        let forced = pb::ReloadRequest { library: "arm".into(), path: "other-pole.parquet".into(), force: true };
        assert_eq!(c.reload_with(forced).await.expect("forced").generation, 3);
        let meta: serde_json::Value = serde_json::from_str(&c.info().await.unwrap().libraries[0].meta_json).unwrap();
        assert_eq!(meta["obstacle"]["x"], 0.55);
    });
    let text = server.scrape();
    assert_eq!(metric(&text, "memmo_reloads_total{library=\"arm\",result=\"refused\"}"), 5.0);
    // the FIFO did not hold the process at shutdown
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn default_library_dir_is_the_served_librarys_directory() {
    let dir = scratch().join("default-dir");
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::copy(library_a(), dir.join("arm.parquet")).unwrap();
    std::fs::copy(library_b(), dir.join("sub/b.parquet")).unwrap();
    let server = Server::start(&[lib_arg("arm", &dir.join("arm.parquet"))], &["--workers", "1"]);
    rt().block_on(async {
        let mut c = MemoryClient::connect(&server.grpc).await.expect("connect");
        assert_eq!(c.reload(Some("arm"), Some(dir.join("sub/b.parquet").to_str().unwrap())).await.expect("below").generation, 2);
        let e = c.reload(Some("arm"), Some(library_a().to_str().unwrap())).await.expect_err("beside the directory");
        assert_eq!(e.code(), Code::PermissionDenied, "{e}");
        // a file of the served directory is still allowed after a reload from below it
        assert_eq!(c.reload(Some("arm"), Some("arm.parquet")).await.expect("back").generation, 3);
    });
    assert_eq!(server.terminate(), Some(0));
}

fn token_file(name: &str, token: &str) -> PathBuf {
    let p = scratch().join(name);
    std::fs::write(&p, format!("{token}\n")).unwrap();
    p
}

#[test]
fn token_is_required_for_query_info_and_reload() {
    let file = token_file("token", "memmo-test-secret-0123456789");
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "1", "--token-file", file.to_str().unwrap()]);
    rt().block_on(async {
        let t = targets()[0].clone();
        let with = |tok: &str| ClientOptions { token: Some(Token::new(tok).unwrap()), ..ClientOptions::default() };
        for (who, options) in [("no token", ClientOptions::default()), ("wrong token", with("memmo-test-secret-0123456780")), ("short token", with("memmo"))] {
            let mut c = MemoryClient::connect_with(&server.grpc, &options).await.expect("connect");
            assert_eq!(code_of(&c.query(&RemoteQuery::new(&t)).await), Code::Unauthenticated, "{who}");
            assert_eq!(code_of(&c.info().await), Code::Unauthenticated, "{who}");
            assert_eq!(code_of(&c.reload(None, None).await), Code::Unauthenticated, "{who}");
            // the liveness probe stays open
            assert!(c.health().await.is_ok(), "{who}");
        }
        let mut c = MemoryClient::connect_with(&server.grpc, &with("memmo-test-secret-0123456789")).await.expect("connect");
        let q = Query::new(&t);
        assert_same(&c.query(&remote_query(&q)).await.expect("query with the token"), &q);
        assert_eq!(c.info().await.expect("info").libraries.len(), 1);
        assert_eq!(c.reload(None, None).await.expect("reload").generation, 2);
    });
    let text = server.scrape();
    assert_eq!(metric(&text, "memmo_requests_total{method=\"Query\",code=\"UNAUTHENTICATED\"}"), 3.0);
    assert_eq!(server.terminate(), Some(0));
    // an empty token file does not start a server
    let empty = token_file("empty-token", "");
    let Err((code, err)) = Server::try_start(&[lib_arg("arm", library_a())], &["--token-file", empty.to_str().unwrap()]) else {
        panic!("started with an empty token")
    };
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("token"), "{err}");
}

#[test]
fn standard_health_and_reflection_beside_the_service() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::{health_client::HealthClient, HealthCheckRequest};
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    // with a token: the probes need none
    let file = token_file("probe-token", "probe-secret-abcdef");
    let server = Server::start(&[lib_arg("arm", library_a())], &["--workers", "1", "--token-file", file.to_str().unwrap()]);
    rt().block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{}", server.grpc)).unwrap().connect().await.expect("channel");
        let mut health = HealthClient::new(channel.clone());
        for service in ["", "memmo.memory.v1.MemoryService"] {
            let r = health.check(HealthCheckRequest { service: service.into() }).await.expect("health check").into_inner();
            assert_eq!(r.status(), ServingStatus::Serving, "'{service}'");
        }
        let e = health.check(HealthCheckRequest { service: "nope".into() }).await.expect_err("unknown service");
        assert_eq!(e.code(), Code::NotFound);
        let mut reflection = ServerReflectionClient::new(channel);
        let ask = |m: MessageRequest| tokio_stream::iter([ServerReflectionRequest { host: String::new(), message_request: Some(m) }]);
        let mut answers = reflection.server_reflection_info(ask(MessageRequest::ListServices(String::new()))).await.expect("reflection").into_inner();
        let Some(MessageResponse::ListServicesResponse(list)) = answers.message().await.expect("answer").and_then(|r| r.message_response) else {
            panic!("no service list")
        };
        let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
        for expected in ["memmo.memory.v1.MemoryService", "grpc.health.v1.Health"] {
            assert!(names.iter().any(|n| n == expected), "{expected} missing from {names:?}");
        }
        let mut answers = reflection
            .server_reflection_info(ask(MessageRequest::FileContainingSymbol("memmo.memory.v1.QueryRequest".into())))
            .await
            .expect("reflection")
            .into_inner();
        let Some(MessageResponse::FileDescriptorResponse(files)) = answers.message().await.expect("answer").and_then(|r| r.message_response) else {
            panic!("no descriptor")
        };
        assert!(!files.file_descriptor_proto.is_empty());
    });
    assert_eq!(server.terminate(), Some(0));
}

#[test]
fn a_client_call_without_a_deadline_gets_the_default_one() {
    // A peer that accepts the connection and reads, but never answers.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let st = stop.clone();
    let silent = std::thread::spawn(move || {
        listener.set_nonblocking(true).unwrap();
        let mut held = Vec::new();
        while !st.load(Ordering::SeqCst) {
            match listener.accept() {
                Ok((mut s, _)) => {
                    s.set_nonblocking(true).unwrap();
                    let mut buf = [0u8; 4096];
                    let _ = s.read(&mut buf);
                    held.push(s);
                }
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
            for s in &mut held {
                let mut buf = [0u8; 4096];
                let _ = s.read(&mut buf);
            }
        }
    });
    assert_eq!(ClientOptions::default().timeout, memmo_memory_server::client::DEFAULT_TIMEOUT);
    let options = ClientOptions { timeout: Duration::from_millis(300), ..ClientOptions::default() };
    rt().block_on(async {
        let mut c = MemoryClient::connect_with(&addr, &options).await.expect("the TCP connection opens");
        assert_eq!(code_of(&c.health().await), Code::DeadlineExceeded);
        assert_eq!(code_of(&c.query(&RemoteQuery::new(&targets()[0])).await), Code::DeadlineExceeded);
    });
    stop.store(true, Ordering::SeqCst);
    silent.join().unwrap();
}
