//! The metrics endpoint: a minimal HTTP/1.1 responder for Prometheus scrapes (`GET /metrics`)
//! and liveness probes (`GET /healthz`). One request per connection, bounded in size and time,
//! so a slow or hostile peer cannot hold more than its own connection.

use super::state::AppState;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

const MAX_REQUEST_BYTES: usize = 8192;
const READ_TIMEOUT: Duration = Duration::from_secs(5);

fn response(status: &str, content_type: &str, body: &str) -> Vec<u8> {
    format!("HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len()).into_bytes()
}

async fn handle(mut stream: TcpStream, state: Arc<AppState>) {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    let read = tokio::time::timeout(READ_TIMEOUT, async {
        loop {
            match stream.read(&mut chunk).await {
                Ok(0) | Err(_) => return false,
                Ok(n) => {
                    buf.extend_from_slice(&chunk[..n]);
                    if buf.windows(4).any(|w| w == b"\r\n\r\n") {
                        return true;
                    }
                    if buf.len() > MAX_REQUEST_BYTES {
                        return false;
                    }
                }
            }
        }
    })
    .await;
    let reply = if read != Ok(true) {
        response("400 Bad Request", "text/plain", "bad request\n")
    } else {
        let line = buf.split(|&b| b == b'\r').next().map(String::from_utf8_lossy).unwrap_or_default().to_string();
        let mut parts = line.split_whitespace();
        let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
        let path = path.split('?').next().unwrap_or("");
        match (method, path) {
            ("GET", "/metrics" | "/") => response("200 OK", "text/plain; version=0.0.4; charset=utf-8", &state.metrics.render(&state.gauges())),
            ("GET", "/healthz") if state.serving() => response("200 OK", "text/plain", "ok\n"),
            ("GET", "/healthz") => response("503 Service Unavailable", "text/plain", "draining\n"),
            ("GET", _) => response("404 Not Found", "text/plain", "not found; try /metrics\n"),
            _ => response("405 Method Not Allowed", "text/plain", "only GET\n"),
        }
    };
    let _ = tokio::time::timeout(READ_TIMEOUT, async {
        let _ = stream.write_all(&reply).await;
        let _ = stream.shutdown().await;
    })
    .await;
}

/// Serves metrics until the task is aborted.
pub async fn serve_metrics(listener: TcpListener, state: Arc<AppState>) {
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                tokio::spawn(handle(stream, state.clone()));
            }
            // Out of file descriptors and the like: back off instead of spinning.
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}
