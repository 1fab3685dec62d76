//! One port for every run of a report going at the same time (`learner report
//! --listen`): each run mounts its rollout service on the port while it trains and
//! unmounts when it ends, and each new worker session goes to the mounted run with
//! the fewest remote workers (ties: the one mounted first), so remote workers help
//! all the runs at once. A worker whose run ends is told the run finished and
//! reconnects, to whichever run needs it then. Between runs, a worker is asked to
//! try again.
//!
//! The port is one server (one admission, one TLS identity); each run's service
//! keeps its own token check, limits, sessions and goodbye, exactly as when it
//! serves a port of its own, so what a worker computes does not depend on which
//! port it came through.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use metapolicy_proto::rollout_server::Rollout;
use metapolicy_proto::{LearnerMessage, WorkerMessage};
use tokio::sync::watch;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};
use tracing::Instrument;

use super::admission::{self, Authenticated};
use super::server::{self, Lifecycle};
use super::{RolloutService, RunningServer};
use crate::error::Result;

/// The runs mounted now, in the order they were mounted.
type Mounted = Arc<Mutex<Vec<(u64, Arc<RolloutService>)>>>;

/// A port the runs of a report share; dropping it closes it.
pub struct SharedPort {
    addr: SocketAddr,
    runs: Mounted,
    authenticated: Authenticated,
    next_mount: AtomicU64,
    /// Held to keep the server up; its drop says goodbye and joins it.
    _server: RunningServer,
}

impl std::fmt::Debug for SharedPort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SharedPort")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl SharedPort {
    /// Serves `addr` (over TLS when `tls` is given) for at most `max_workers`
    /// workers at once.
    pub fn bind(
        addr: SocketAddr,
        tls: Option<tonic::transport::ServerTlsConfig>,
        max_workers: usize,
    ) -> Result<SharedPort> {
        let runs: Mounted = Arc::default();
        let authenticated = Authenticated::default();
        let (shutdown, _) = watch::channel(None);
        let lifecycle = Lifecycle {
            authenticated: authenticated.clone(),
            shutdown: Arc::new(shutdown),
        };
        let router = Router { runs: runs.clone() };
        let limit = admission::connection_limit(max_workers);
        let server = server::spawn(router, lifecycle, addr, tls, limit)?;
        Ok(SharedPort {
            addr: server.addr,
            runs,
            authenticated,
            next_mount: AtomicU64::new(0),
            _server: server,
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Takes new sessions for `service` until the returned mount is dropped; its
    /// sessions end with its own goodbye, and are logged in the caller's span.
    pub(super) fn mount(&self, service: RolloutService) -> Mount {
        let service =
            Arc::new(service.on_shared_port(self.authenticated.clone(), tracing::Span::current()));
        let id = self.next_mount.fetch_add(1, Ordering::SeqCst);
        self.runs
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push((id, service.clone()));
        Mount {
            id,
            runs: self.runs.clone(),
            service,
        }
    }
}

/// A run's service on a shared port; dropped, the port stops sending it workers.
pub(super) struct Mount {
    id: u64,
    runs: Mounted,
    service: Arc<RolloutService>,
}

impl Mount {
    pub(super) fn service(&self) -> &RolloutService {
        &self.service
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        self.runs
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|(id, _)| *id != self.id);
    }
}

/// The port's protocol: each session handed to one mounted run.
struct Router {
    runs: Mounted,
}

impl Router {
    /// The mounted run with the fewest remote workers (the first mounted of those).
    fn pick(&self) -> Option<Arc<RolloutService>> {
        let runs = self.runs.lock().unwrap_or_else(|p| p.into_inner());
        runs.iter()
            .min_by_key(|(id, s)| (s.connected.load(Ordering::SeqCst), *id))
            .map(|(_, s)| s.clone())
    }
}

#[tonic::async_trait]
impl Rollout for Router {
    type SessionStream = ReceiverStream<Result<LearnerMessage, Status>>;

    async fn session(
        &self,
        request: Request<Streaming<WorkerMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        match self.pick() {
            Some(run) => {
                let span = run.span.clone();
                run.session(request).instrument(span).await
            }
            None => Err(Status::unavailable(
                "no run of this report is taking workers right now (between runs): try again",
            )),
        }
    }
}
