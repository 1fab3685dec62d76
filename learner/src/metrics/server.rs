//! `GET /metrics` over HTTP/1.1 on a tokio runtime of its own (one thread: a scrape
//! is a few microseconds of formatting). Bounded: at most `MAX_CONNECTIONS` at once
//! (more wait in the kernel's backlog), a request's headers within
//! `HEADER_TIMEOUT`, a connection closed after `CONNECTION_LIFETIME`. Stopped
//! (and joined) when the run ends, by `stop` or on drop.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use http_body_util::Full;
use hyper::body::Bytes;
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::sync::{Semaphore, watch};
use tracing::{debug, info};

use super::RunMetrics;
use crate::error::{Error, Result};

const MAX_CONNECTIONS: usize = 16;
const HEADER_TIMEOUT: Duration = Duration::from_secs(5);
const CONNECTION_LIFETIME: Duration = Duration::from_secs(60);
/// Prometheus's text exposition format.
const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// The endpoint while it runs.
pub struct RunningMetricsServer {
    pub addr: SocketAddr,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl RunningMetricsServer {
    /// Serves `metrics` at `http://<addr>/metrics`.
    pub fn spawn(addr: SocketAddr, metrics: Arc<RunMetrics>) -> Result<RunningMetricsServer> {
        let crate::listen::Bound {
            runtime,
            listener,
            addr: local,
        } = crate::listen::bind(addr, tokio::runtime::Builder::new_current_thread())?;
        let serving = |e: std::io::Error| Error::Serve {
            addr: addr.to_string(),
            source: Box::new(e),
        };
        let (stop, stopped) = watch::channel(false);
        let thread = std::thread::Builder::new()
            .name("metrics-server".into())
            .spawn(move || runtime.block_on(serve(listener, metrics, stopped)))
            .map_err(serving)?;
        info!(addr = %local, "serving Prometheus metrics at /metrics");
        Ok(RunningMetricsServer {
            addr: local,
            stop,
            thread: Some(thread),
        })
    }

    pub fn stop(self) {
        drop(self);
    }
}

impl Drop for RunningMetricsServer {
    fn drop(&mut self) {
        let _ = self.stop.send(true);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

async fn serve(
    listener: tokio::net::TcpListener,
    metrics: Arc<RunMetrics>,
    mut stopped: watch::Receiver<bool>,
) {
    let permits = Arc::new(Semaphore::new(MAX_CONNECTIONS));
    loop {
        // A permit before accepting: at the limit, new connections queue.
        let permit = tokio::select! {
            p = permits.clone().acquire_owned() => p,
            _ = stopped.wait_for(|s| *s) => return,
        };
        let Ok(permit) = permit else { return };
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = stopped.wait_for(|s| *s) => return,
        };
        let (stream, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of descriptors, say: back off instead of spinning.
                debug!(error = %e, "metrics: accept failed");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let metrics = metrics.clone();
        let mut stopped = stopped.clone();
        tokio::spawn(async move {
            let _permit = permit;
            let service = hyper::service::service_fn(move |request| {
                let metrics = metrics.clone();
                async move { Ok::<_, Infallible>(respond(&request, &metrics)) }
            });
            let connection = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(HEADER_TIMEOUT)
                .serve_connection(TokioIo::new(stream), service);
            tokio::select! {
                r = tokio::time::timeout(CONNECTION_LIFETIME, connection) => {
                    if let Ok(Err(e)) = r {
                        debug!(%peer, error = %e, "metrics: connection ended");
                    }
                }
                _ = stopped.wait_for(|s| *s) => {}
            }
        });
    }
}

fn respond<B>(request: &Request<B>, metrics: &RunMetrics) -> Response<Full<Bytes>> {
    let (status, content_type, body) = match (request.method(), request.uri().path()) {
        (&Method::GET | &Method::HEAD, "/metrics") => {
            (StatusCode::OK, CONTENT_TYPE, metrics.render())
        }
        (_, "/metrics") => (
            StatusCode::METHOD_NOT_ALLOWED,
            "text/plain",
            "only GET /metrics\n".into(),
        ),
        _ => (
            StatusCode::NOT_FOUND,
            "text/plain",
            "metrics are at /metrics\n".into(),
        ),
    };
    let mut response = Response::new(Full::new(Bytes::from(body)));
    *response.status_mut() = status;
    if let Ok(v) = hyper::header::HeaderValue::from_str(content_type) {
        response
            .headers_mut()
            .insert(hyper::header::CONTENT_TYPE, v);
    }
    response
}
