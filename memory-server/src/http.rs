//! The metrics endpoint: Prometheus scrapes (`GET /metrics`) and liveness probes
//! (`GET /healthz`) over HTTP/1.1, served by hyper. A slow or hostile peer holds at most its own
//! connection, for a bounded time: one request per connection, its headers must arrive within
//! [`READ_TIMEOUT`], a whole connection lasts at most [`CONNECTION_TIMEOUT`], and at most
//! `max_connections` are served at once (the next ones wait in the listen backlog).

use super::state::AppState;
use bytes::Bytes;
use http_body_util::Full;
use hyper::body::Incoming;
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

/// Time for a request's headers to arrive.
pub const READ_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest a connection is kept (keep-alive included).
pub const CONNECTION_TIMEOUT: Duration = Duration::from_secs(30);
/// Largest request head.
const MAX_HEAD_BYTES: usize = 8192;

fn reply(status: StatusCode, content_type: &'static str, body: impl Into<Bytes>) -> Response<Full<Bytes>> {
    let mut r = Response::new(Full::new(body.into()));
    *r.status_mut() = status;
    r.headers_mut().insert(hyper::header::CONTENT_TYPE, hyper::header::HeaderValue::from_static(content_type));
    r
}

/// The answer to one request.
pub fn route(state: &AppState, method: &Method, path: &str) -> Response<Full<Bytes>> {
    if *method != Method::GET && *method != Method::HEAD {
        let mut r = reply(StatusCode::METHOD_NOT_ALLOWED, "text/plain", "only GET\n");
        r.headers_mut().insert(hyper::header::ALLOW, hyper::header::HeaderValue::from_static("GET, HEAD"));
        return r;
    }
    match path {
        "/metrics" | "/" => reply(StatusCode::OK, "text/plain; version=0.0.4; charset=utf-8", state.metrics.render(&state.gauges())),
        "/healthz" if state.serving() => reply(StatusCode::OK, "text/plain", "ok\n"),
        "/healthz" => reply(StatusCode::SERVICE_UNAVAILABLE, "text/plain", "draining\n"),
        _ => reply(StatusCode::NOT_FOUND, "text/plain", "not found; try /metrics\n"),
    }
}

/// Serves metrics until the task is aborted, at most `max_connections` connections at once.
pub async fn serve_metrics(listener: TcpListener, state: Arc<AppState>, max_connections: usize) {
    let slots = Arc::new(Semaphore::new(max_connections.max(1)));
    let mut http = hyper::server::conn::http1::Builder::new();
    // One request per connection, as scrapers and probes use it: nothing idles in a slot.
    http.timer(TokioTimer::new()).header_read_timeout(READ_TIMEOUT).max_buf_size(MAX_HEAD_BYTES).keep_alive(false);
    loop {
        // A slot first: past the cap, connections wait in the kernel's backlog.
        let Ok(slot) = slots.clone().acquire_owned().await else { return };
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            Err(e) => {
                // Out of file descriptors and the like: back off instead of spinning.
                tracing::warn!("metrics endpoint: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let state = state.clone();
        let conn = http.serve_connection(
            TokioIo::new(stream),
            hyper::service::service_fn(move |req: Request<Incoming>| {
                let r = route(&state, req.method(), req.uri().path());
                async move { Ok::<_, Infallible>(r) }
            }),
        );
        tokio::spawn(async move {
            let _slot = slot;
            let _ = tokio::time::timeout(CONNECTION_TIMEOUT, conn).await;
        });
    }
}
