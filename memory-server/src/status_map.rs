//! Maps the transport's answers to undecodable requests onto INVALID_ARGUMENT.
//!
//! tonic rejects a request it cannot decode before any handler runs: a message over the size
//! limit is OUT_OF_RANGE, bytes that are not the protobuf message (or no message at all) are
//! INTERNAL. Both are the caller's fault, and a client must be able to tell them from a server
//! failure, so this layer rewrites those trailers-only responses (the handlers never produce
//! OUT_OF_RANGE, and their INTERNAL messages never start with the decoder's prefixes).

use super::metrics::{Metrics, Rejection};
use super::state::AppState;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use tonic::codegen::{http, Service};
use tonic::{Code, Status};

/// The layer (see the module docs).
#[derive(Clone, Debug)]
pub struct StatusMapLayer {
    state: Arc<AppState>,
}

impl StatusMapLayer {
    /// A layer counting its rewrites as malformed-request rejections.
    pub fn new(state: Arc<AppState>) -> Self {
        Self { state }
    }
}

impl<S> tower_layer::Layer<S> for StatusMapLayer {
    type Service = StatusMap<S>;
    fn layer(&self, inner: S) -> Self::Service {
        StatusMap { inner, state: self.state.clone() }
    }
}

/// The service of [`StatusMapLayer`].
#[derive(Clone, Debug)]
pub struct StatusMap<S> {
    inner: S,
    state: Arc<AppState>,
}

const DECODER_PREFIXES: [&str; 2] = ["failed to decode Protobuf message", "Missing request message"];

fn remap<B>(resp: &mut http::Response<B>, metrics: &Metrics) {
    let Some(status) = Status::from_header_map(resp.headers()) else { return };
    let msg = status.message();
    let new = match status.code() {
        Code::OutOfRange => Status::invalid_argument(format!("request too large: {msg}")),
        Code::Internal if DECODER_PREFIXES.iter().any(|p| msg.starts_with(p)) => Status::invalid_argument(format!("malformed request: {msg}")),
        _ => return,
    };
    let headers = resp.headers_mut();
    headers.remove("grpc-message");
    headers.remove("grpc-status-details-bin");
    if new.add_header(headers).is_ok() {
        metrics.reject(Rejection::Malformed);
    }
}

impl<S, Req, B> Service<Req> for StatusMap<S>
where
    S: Service<Req, Response = http::Response<B>>,
    S::Future: Send + 'static,
{
    type Response = http::Response<B>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, Self::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: Req) -> Self::Future {
        let fut = self.inner.call(req);
        let state = self.state.clone();
        Box::pin(async move {
            let mut resp = fut.await?;
            remap(&mut resp, &state.metrics);
            Ok(resp)
        })
    }
}
