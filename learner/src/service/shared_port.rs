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

/// A mounted run: its mount's id and its service.
type MountedRun = (u64, Arc<RolloutService>);

/// The runs mounted now, in the order they were mounted; clones share them.
#[derive(Clone, Default)]
struct MountedRuns {
    runs: Arc<Mutex<Vec<MountedRun>>>,
    next_id: Arc<AtomicU64>,
}

impl MountedRuns {
    fn mount(&self, service: RolloutService) -> Mount {
        let service = Arc::new(service);
        let id = self.next_id.fetch_add(1, Ordering::SeqCst);
        self.runs
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push((id, service.clone()));
        Mount {
            id,
            runs: self.clone(),
            service,
        }
    }

    /// The mounted run with the fewest remote workers (the first mounted of those).
    fn pick(&self) -> Option<Arc<RolloutService>> {
        let runs = self.runs.lock().unwrap_or_else(|p| p.into_inner());
        runs.iter()
            .min_by_key(|(id, s)| (s.connected.load(Ordering::SeqCst), *id))
            .map(|(_, s)| s.clone())
    }
}

/// A port the runs of a report share; dropping it closes it.
pub struct SharedPort {
    addr: SocketAddr,
    runs: MountedRuns,
    authenticated: Authenticated,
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
        let runs = MountedRuns::default();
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
            _server: server,
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Takes new sessions for `service` until the returned mount is dropped; its
    /// sessions end with its own goodbye, and are logged in the caller's span.
    pub(super) fn mount(&self, service: RolloutService) -> Mount {
        self.runs
            .mount(service.on_shared_port(self.authenticated.clone(), tracing::Span::current()))
    }
}

/// A run's service on a shared port; dropped, the port stops sending it workers.
pub(super) struct Mount {
    id: u64,
    runs: MountedRuns,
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
            .runs
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|(id, _)| *id != self.id);
    }
}

/// The port's protocol: each session handed to one mounted run.
struct Router {
    runs: MountedRuns,
}

#[tonic::async_trait]
impl Rollout for Router {
    type SessionStream = ReceiverStream<Result<LearnerMessage, Status>>;

    async fn session(
        &self,
        request: Request<Streaming<WorkerMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        match self.runs.pick() {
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

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::time::Duration;

    use metapolicy_common::domains::{ActionSpace, ValueRanges};
    use metapolicy_proto::wire::TrajectoryShape;

    use super::MountedRuns;
    use crate::scheduler::EpisodeScheduler;
    use crate::service::{RolloutService, ServiceLimits};

    /// A run's service whose remote-worker count is `connected`.
    fn service(connected: &Arc<AtomicU64>) -> RolloutService {
        RolloutService::new(
            EpisodeScheduler::new(Duration::from_secs(1)),
            metapolicy_proto::Experiment::default(),
            TrajectoryShape {
                obs_dim: 1,
                actions: ActionSpace::Discrete { n: 2 },
                horizon: 10,
                ranges: ValueRanges {
                    observation_low: vec![-1.0],
                    observation_high: vec![1.0],
                    reward: 1.0,
                },
            },
            1,
            ServiceLimits {
                token: None,
                max_workers: 4,
                heartbeat: Duration::from_secs(1),
            },
            connected.clone(),
        )
    }

    #[test]
    fn a_session_goes_to_the_run_with_the_fewest_workers_first_mounted_first() {
        let runs = MountedRuns::default();
        assert!(runs.pick().is_none(), "nothing mounted");
        let (a, b) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let first = runs.mount(service(&a));
        let second = runs.mount(service(&b));
        let picked = |runs: &MountedRuns| {
            let p = runs.pick().expect("a run");
            if Arc::ptr_eq(&p.connected, &a) {
                "first"
            } else {
                "second"
            }
        };
        assert_eq!(picked(&runs), "first", "a tie goes to the first mounted");
        a.store(1, Ordering::SeqCst);
        assert_eq!(picked(&runs), "second");
        b.store(3, Ordering::SeqCst);
        assert_eq!(picked(&runs), "first");
        // Unmounted, a run gets no more sessions.
        drop(first);
        assert_eq!(picked(&runs), "second");
        drop(second);
        assert!(runs.pick().is_none());
    }
}
