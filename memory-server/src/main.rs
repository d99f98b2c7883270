//! `memory-server`: the memory of motion as a gRPC service. See `memory-server --help` and
//! the crate docs of `memmo_memory_server`.

use clap::Parser;
use memmo_memory_server::{self as server, config::Args};
use std::io::Write;
use std::process::ExitCode;
use std::time::Duration;

/// How long the exit waits for blocking threads: a reload past its time limit may still be
/// loading, and a stuck read must not hold the process after the drain.
const BLOCKING_SHUTDOWN: Duration = Duration::from_secs(2);

/// Logs to stderr, filtered by `RUST_LOG` (default `info`; e.g. `RUST_LOG=debug`,
/// `RUST_LOG=memmo_memory_server=info,h2=debug`).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).with_target(false).init();
}

fn main() -> ExitCode {
    init_logging();
    let config = match Args::parse().resolve() {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(2);
        }
    };
    // The front end only decodes, validates and routes; the refinements run on their own
    // worker threads. One front-end thread (the default) needs no hand-offs between threads.
    let policy = config.io_policy;
    let set_policy = move || {
        if let Err(e) = server::sched::set_current_thread(policy) {
            tracing::warn!("cannot give the front end the {policy} scheduling policy: {e}");
        }
    };
    let runtime = match config.io_threads {
        1 => tokio::runtime::Builder::new_current_thread().enable_all().build(),
        n => tokio::runtime::Builder::new_multi_thread().worker_threads(n).thread_name("memmo-io").on_thread_start(set_policy).enable_all().build(),
    };
    let rt = match runtime {
        Ok(rt) => rt,
        Err(e) => {
            tracing::error!("cannot start the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let names: Vec<String> = config.libraries.iter().map(|l| format!("{}={}", l.name, l.path.display())).collect();
    let (workers, queue, io_threads) = (config.workers, config.queue, config.io_threads);
    tracing::info!("loading {}", names.join(", "));
    let result = rt.block_on(server::serve(config, server::termination_signal(), move |b| {
        // the libraries are loaded and the workers started: the front end (this thread, and
        // the runtime's threads) takes its policy now
        set_policy();
        let metrics = b.metrics.map(|m| m.to_string());
        let placement = match &b.worker_cpus {
            Some(c) => format!("bound to CPUs {}", c.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(",")),
            None => "unbound".to_string(),
        };
        // One JSON line on stdout, for scripts and tests that start the server on port 0.
        let line = serde_json::json!({"event": "listening", "grpc": b.grpc.to_string(), "metrics": metrics, "libraries": names, "workers": workers, "queue": queue, "pinned": b.worker_cpus});
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{line}");
        let _ = out.flush();
        tracing::info!(
            "listening on {} (metrics {}), {workers} workers ({placement}), queue {queue}, front end {io_threads} thread(s) ({policy} policy)",
            b.grpc,
            metrics.as_deref().unwrap_or("off")
        );
    }));
    rt.shutdown_timeout(BLOCKING_SHUTDOWN);
    match result {
        Ok(()) => {
            tracing::info!("stopped");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(1)
        }
    }
}
