//! Transport limits of the gRPC server: what one connection may hold, and how a dead peer is
//! found. The per-query limits (message size, `refine_iters`, the default deadline) are
//! applied by the handlers; the metrics endpoint caps its own connections (`http`).

use super::config::{ServerConfig, KEEPALIVE_TIMEOUT};
use tonic::transport::Server;

/// The server builder with the configured limits: at most `max_streams` concurrent streams per
/// connection (HTTP/2 SETTINGS; one client cannot open thousands of calls that each hold a
/// handler), HTTP/2 keepalive pings after `keepalive` of silence (a peer gone without a FIN is
/// dropped once a ping goes unanswered), and no Nagle delay.
pub fn server_builder(config: &ServerConfig) -> Server {
    Server::builder()
        .tcp_nodelay(true)
        .max_concurrent_streams(config.max_streams)
        .http2_keepalive_interval(config.keepalive)
        .http2_keepalive_timeout(config.keepalive.map(|_| KEEPALIVE_TIMEOUT))
}
