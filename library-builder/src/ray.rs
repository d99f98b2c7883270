//! Generation on Ray (`memmo build-library --ray [ADDRESS]`): the builder keeps its schedule,
//! journal, shards, resume and merge, and spawns one bridge worker (`python -m
//! memmo.ray_bridge`) speaking the worker protocol; the bridge submits each task it is sent as
//! a Ray task (the worker's own per-task code, `memmo._core._LibraryTask`), at most as many at
//! once as the cluster has CPUs, Ray retrying a task whose worker died.

use crate::build::BuildOptions;
use crate::error::{BuildError, Result};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

/// Exit code of a worker that cannot run any task (the bridge could not join its cluster):
/// the build stops with an error instead of blaming a task and respawning.
pub const FATAL_EXIT: i32 = 3;
/// The bridge's module.
pub const BRIDGE_MODULE: &str = "memmo.ray_bridge";
/// The cluster address the bridge joins (empty: it starts a local Ray instance).
pub const ADDRESS_ENV: &str = "MEMMO_RAY_ADDRESS";
/// Most Ray tasks at once (`--workers`; empty: the cluster's CPUs).
pub const MAX_TASKS_ENV: &str = "MEMMO_RAY_MAX_TASKS";
/// Tasks the builder hands the bridge ahead: the bridge queues them and submits only as many
/// as the cluster has CPUs, so this bounds its queue, not the work in flight.
pub const BRIDGE_INFLIGHT: usize = 4096;
/// How long joining an address may take to answer a TCP connect.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

/// The host and port of a cluster address: `HOST:PORT` (the head's GCS port, 6379 by
/// default) or `ray://HOST:PORT` (Ray Client, port 10001 by default); `None` for `auto`,
/// which Ray resolves itself (a cluster `ray start` left on this machine).
pub fn host_port(address: &str) -> Result<Option<(String, u16)>> {
    let a = address.trim();
    if a == "auto" {
        return Ok(None);
    }
    let (rest, default_port) = match a.strip_prefix("ray://") {
        Some(r) => (r, 10001),
        None => (a, 6379),
    };
    let bad = || {
        BuildError::InvalidArgument(format!(
            "--ray '{address}': expected HOST:PORT, ray://HOST:PORT or auto"
        ))
    };
    if rest.is_empty() || rest.contains('/') || rest.chars().any(char::is_whitespace) {
        return Err(bad());
    }
    // [v6]:port, host:port or host
    let (host, port) = if let Some(r) = rest.strip_prefix('[') {
        let (h, p) = r.split_once(']').ok_or_else(bad)?;
        (h.to_string(), p.strip_prefix(':'))
    } else {
        match rest.rsplit_once(':') {
            Some((h, p)) if !h.contains(':') => (h.to_string(), Some(p)),
            Some(_) => return Err(bad()),
            None => (rest.to_string(), None),
        }
    };
    let port = match port {
        Some(p) => p.parse::<u16>().ok().filter(|p| *p > 0).ok_or_else(bad)?,
        None => default_port,
    };
    if host.is_empty() {
        return Err(bad());
    }
    Ok(Some((host, port)))
}

/// Fails at once (within [`CONNECT_TIMEOUT`] per resolved address) when nothing answers at
/// `address`: Ray itself would retry for a minute before giving up.
pub fn check_reachable(address: &str) -> Result<()> {
    let Some((host, port)) = host_port(address)? else {
        return Ok(());
    };
    let addrs: Vec<_> = (host.as_str(), port)
        .to_socket_addrs()
        .map_err(|e| BuildError::Ray(format!("cannot resolve '{host}': {e}")))?
        .collect();
    let mut last = String::from("no address");
    for a in &addrs {
        match TcpStream::connect_timeout(a, CONNECT_TIMEOUT) {
            Ok(_) => return Ok(()),
            Err(e) => last = e.to_string(),
        }
    }
    Err(BuildError::Ray(format!(
        "cannot reach a Ray cluster at {address} ({last}); start one with `ray start --head` or leave ADDRESS out for a local instance"
    )))
}

/// Makes `opts` build on Ray: a local instance (`address` `None`) or the cluster at
/// `address`; `max_tasks` bounds the Ray tasks at once (a local instance's CPUs), default
/// the cluster's CPUs.
pub fn use_ray(
    opts: &mut BuildOptions,
    address: Option<&str>,
    max_tasks: Option<usize>,
) -> Result<()> {
    if max_tasks == Some(0) {
        return Err(BuildError::InvalidArgument("--workers must be >= 1".into()));
    }
    if let Some(a) = address {
        check_reachable(a)?;
    }
    opts.worker_module = BRIDGE_MODULE.into();
    opts.workers = 1;
    opts.inflight = BRIDGE_INFLIGHT;
    opts.worker_env = vec![
        (ADDRESS_ENV.into(), address.unwrap_or("").trim().into()),
        (
            MAX_TASKS_ENV.into(),
            max_tasks.map(|k| k.to_string()).unwrap_or_default(),
        ),
    ];
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses() {
        assert_eq!(host_port("auto").unwrap(), None);
        assert_eq!(
            host_port("head-node:6380").unwrap(),
            Some(("head-node".into(), 6380))
        );
        assert_eq!(host_port("head").unwrap(), Some(("head".into(), 6379)));
        assert_eq!(
            host_port("ray://head").unwrap(),
            Some(("head".into(), 10001))
        );
        assert_eq!(host_port("[::1]:7000").unwrap(), Some(("::1".into(), 7000)));
        for bad in [
            "",
            ":6379",
            "head:0",
            "head:x",
            "http://head:1",
            "a b:1",
            "::1:5",
        ] {
            assert!(host_port(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn nothing_listening_fails_fast() {
        // a port just released on loopback: connection refused, at once
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let t = std::time::Instant::now();
        let e = check_reachable(&format!("127.0.0.1:{port}")).unwrap_err();
        assert!(t.elapsed() < CONNECT_TIMEOUT + Duration::from_secs(1));
        assert!(e.to_string().contains("cannot reach a Ray cluster"), "{e}");
    }
}
