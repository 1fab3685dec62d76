//! The rollout service: remote workers connect over gRPC and take episodes from the
//! same `EpisodeScheduler` the local workers use.
//!
//! One bidirectional stream per worker (`Rollout.Session`): the worker's first
//! message registers it; the learner answers with the experiment (config and basis
//! policy files: a worker needs no files of its own), then, for each of the worker's
//! threads, sends the weights (when their version changed) and an episode
//! assignment; each trajectory that comes back is validated before it can reach the
//! scheduler. Both sides send heartbeats; a worker whose stream ends, that stays
//! silent too long, or that sends bad data is dropped and its episodes go to others.
//!
//! Bounds: at most `max_workers` sessions, at most `MAX_THREADS_PER_WORKER`
//! assignments out per session, bounded send queues, `MAX_MESSAGE_BYTES` per message.
//!
//! - [`session`]: one worker's session after it registered (its dispatcher, its
//!   messages, its goodbye);
//! - [`server`]: the tonic server on a runtime of its own, plaintext or TLS;
//! - [`admission`]: which TCP connections it takes before any authenticates;
//! - [`shared_port`]: one port for the runs of a report going at once.

mod admission;
mod server;
mod session;
pub mod shared_port;
mod wrong_tokens;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::policies::file::PolicyFile;
use metapolicy_common::simulation::Simulation;
use metapolicy_proto::learner_message::Body as Out;
use metapolicy_proto::rollout_server::Rollout;
use metapolicy_proto::wire::{PROTOCOL_VERSION, TrajectoryShape};
use metapolicy_proto::worker_message::Body as In;
use metapolicy_proto::{Experiment, LearnerMessage, WorkerMessage};
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};
use tracing::{info, warn};

pub use server::RunningServer;
use session::{EncodedWeights, Outstanding, Session, SessionGuard, Slot};
pub use shared_port::SharedPort;

use crate::error::{Error, Result};
use crate::scheduler::EpisodeScheduler;
use crate::stop::Stop;

/// Most threads a worker may ask to be fed for.
const MAX_THREADS_PER_WORKER: u32 = 64;
/// Episodes out with a worker per thread: one running, the rest queued, so a thread
/// never waits a network round trip for its next episode.
const IN_FLIGHT_PER_THREAD: u32 = 4;
/// Most episodes in one assignment message.
const MAX_EPISODES_PER_ASSIGNMENT: usize = 16;
/// Most episodes out with one worker (and so in one of its batches).
const MAX_IN_FLIGHT_PER_WORKER: u32 = MAX_THREADS_PER_WORKER * IN_FLIGHT_PER_THREAD;

/// What the service enforces, from the `[service]` config.
#[derive(Clone, Debug)]
pub struct ServiceLimits {
    /// The shared token workers must send as `authorization: Bearer <token>`.
    pub token: Option<String>,
    /// Most sessions at once.
    pub max_workers: usize,
    /// How often the learner sends a heartbeat; a worker silent for
    /// `HEARTBEATS_MISSED_LIMIT` of these is dropped.
    pub heartbeat: Duration,
}

impl ServiceLimits {
    fn silence_limit(&self) -> Duration {
        self.heartbeat * metapolicy_common::config::HEARTBEATS_MISSED_LIMIT
    }
}

/// The gRPC service.
pub struct RolloutService {
    limits: ServiceLimits,
    scheduler: Arc<EpisodeScheduler>,
    experiment: Experiment,
    shape: TrajectoryShape,
    /// Ids above the local workers'.
    next_worker: AtomicU64,
    connected: Arc<AtomicU64>,
    /// Set when the learner stops: every session says goodbye.
    shutdown: watch::Receiver<Option<Goodbye>>,
    shutdown_tx: Arc<watch::Sender<Option<Goodbye>>>,
    /// Episodes a worker reported it could not simulate, and by whom.
    failures: session::Failures,
    /// The newest weights' message, shared by the sessions.
    weights: Arc<EncodedWeights>,
    /// Wrong-token attempts by address.
    wrong_tokens: wrong_tokens::WrongTokens,
    /// Connections with an authenticated session (the others are closed at their
    /// admission deadline).
    authenticated: admission::Authenticated,
    /// What its sessions are logged in (on a shared port: the run's span).
    span: tracing::Span,
}

impl RolloutService {
    pub fn new(
        scheduler: Arc<EpisodeScheduler>,
        experiment: Experiment,
        shape: TrajectoryShape,
        first_id: u64,
        limits: ServiceLimits,
        connected: Arc<AtomicU64>,
    ) -> Self {
        let (shutdown_tx, shutdown) = watch::channel(None);
        RolloutService {
            limits,
            scheduler,
            experiment,
            shape,
            next_worker: AtomicU64::new(first_id),
            connected,
            shutdown,
            shutdown_tx: Arc::new(shutdown_tx),
            failures: Arc::default(),
            weights: Arc::default(),
            wrong_tokens: wrong_tokens::WrongTokens::default(),
            authenticated: admission::Authenticated::default(),
            span: tracing::Span::none(),
        }
    }

    /// The service on a shared port: admitting its authenticated connections into
    /// the port's `authenticated` (whose admission closes the connections not in
    /// it), its sessions logged in `span` (the run's, as the port serves many).
    fn on_shared_port(
        mut self,
        authenticated: admission::Authenticated,
        span: tracing::Span,
    ) -> Self {
        self.authenticated = authenticated;
        self.span = span;
        self
    }

    /// How many remote workers are connected now.
    pub fn connected(&self) -> Arc<AtomicU64> {
        self.connected.clone()
    }

    /// Checks the worker's token. A wrong one from an address that sent too many
    /// lately is refused after `THROTTLE_DELAY` and not logged, so a flood costs
    /// the flooder time and the learner neither log nor CPU; the right token is
    /// always let in at once (honest workers may share an address with a flood).
    async fn check_token<T>(&self, request: &Request<T>) -> Result<(), Status> {
        let admit = || {
            if let Some(peer) = request.remote_addr() {
                self.authenticated.admit(peer);
            }
        };
        let Some(token) = &self.limits.token else {
            admit();
            return Ok(());
        };
        let presented = request
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        if presented.is_some_and(|p| constant_time_eq(p.as_bytes(), token.as_bytes())) {
            admit();
            return Ok(());
        }
        let ip = request
            .remote_addr()
            .map_or(std::net::IpAddr::from([0, 0, 0, 0]), |a| a.ip());
        let (verdict, log, attempts) = self.wrong_tokens.record(ip);
        if verdict == wrong_tokens::Verdict::Throttle {
            tokio::time::sleep(THROTTLE_DELAY).await;
            return Err(Status::resource_exhausted(
                "too many wrong tokens from this address: wait and try again",
            ));
        }
        if log {
            warn!(
                peer = %ip,
                "refused a worker without the right token (further ones from this address are not logged for {:?}; after {} they are slowed down)",
                wrong_tokens::WINDOW,
                wrong_tokens::ALLOWED
            );
        }
        tracing::debug!(peer = %ip, attempts, "wrong token");
        Err(Status::unauthenticated(
            "missing or wrong token (worker --token, METAPOLICY_TOKEN or METAPOLICY_TOKEN_FILE)",
        ))
    }
}

/// How long a throttled address waits for each refusal.
const THROTTLE_DELAY: Duration = Duration::from_secs(1);

/// Compares without an early exit, so timing does not reveal the token.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[tonic::async_trait]
impl Rollout for RolloutService {
    type SessionStream = ReceiverStream<Result<LearnerMessage, Status>>;

    async fn session(
        &self,
        request: Request<Streaming<WorkerMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        self.check_token(&request).await?;
        // Reserve a slot first, so a burst of connections cannot overshoot the limit.
        let slot = Slot(self.connected.clone());
        if self.connected.fetch_add(1, Ordering::SeqCst) as usize >= self.limits.max_workers {
            return Err(Status::resource_exhausted(format!(
                "the learner already has its maximum of {} workers (service.max_workers)",
                self.limits.max_workers
            )));
        }
        let peer = request
            .remote_addr()
            .map_or(std::net::IpAddr::from([0, 0, 0, 0]), |a| a.ip());
        let mut inbound = request.into_inner();
        let first = tokio::time::timeout(self.limits.silence_limit(), inbound.message())
            .await
            .map_err(|_| Status::deadline_exceeded("no Register message in time"))??;
        let register = match first {
            Some(WorkerMessage {
                body: Some(In::Register(r)),
            }) => r,
            _ => {
                return Err(Status::invalid_argument(
                    "the first message of a session must be Register",
                ));
            }
        };
        if register.protocol_version != PROTOCOL_VERSION {
            return Err(Status::failed_precondition(format!(
                "this worker speaks protocol version {}, the learner speaks {PROTOCOL_VERSION}: \
                 run the same metapolicy release on both",
                register.protocol_version
            )));
        }
        let threads = register.threads.clamp(1, MAX_THREADS_PER_WORKER);
        let id = self.next_worker.fetch_add(1, Ordering::SeqCst);
        let name = metapolicy_proto::peer_text(&register.name, 64);
        info!(worker = id, name = %name, threads, "worker connected");
        let guard = SessionGuard {
            id,
            scheduler: self.scheduler.clone(),
            _slot: slot,
        };

        let max_in_flight = threads * IN_FLIGHT_PER_THREAD;
        let (tx, rx) =
            mpsc::channel::<Result<LearnerMessage, Status>>(2 * max_in_flight as usize + 4);
        let experiment = Experiment {
            worker_id: id,
            max_in_flight,
            ..self.experiment.clone()
        };
        tx.send(Ok(LearnerMessage {
            body: Some(Out::Experiment(experiment)),
        }))
        .await
        .map_err(|_| Status::cancelled("worker left"))?;

        // Assignments out with this worker, by (iteration, episode).
        let outstanding: Outstanding = Arc::default();
        // A token per free slot: the dispatcher hands out one assignment per token.
        let (free_tx, free_rx) = mpsc::unbounded_channel::<()>();
        for _ in 0..max_in_flight {
            let _ = free_tx.send(());
        }
        tokio::spawn(session::dispatch(
            id,
            self.scheduler.clone(),
            outstanding.clone(),
            self.weights.clone(),
            tx.clone(),
            free_rx,
        ));
        let session = Session {
            id,
            guard,
            inbound,
            tx,
            free_tx,
            outstanding,
            scheduler: self.scheduler.clone(),
            shape: self.shape.clone(),
            limits: self.limits.clone(),
            shutdown: self.shutdown.clone(),
            failures: self.failures.clone(),
            identity: (peer, metapolicy_proto::peer_text(&register.name, 64)),
        };
        tokio::spawn(session.run());
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

/// What the learner tells its workers when it stops.
#[derive(Clone, Debug)]
pub struct Goodbye {
    pub reason: String,
    /// The run is over (rather than this learner process stopping).
    pub finished: bool,
}

/// The token workers must present: METAPOLICY_TOKEN (or the file
/// METAPOLICY_TOKEN_FILE names), else `[service] token`; an empty or blank one is
/// no token. An unreadable token file is an error, never "no token".
fn effective_token(cfg: &ExperimentConfig) -> Result<Option<String>> {
    let from_env =
        metapolicy_proto::token::token_from_env().map_err(|e| Error::invalid("the token", e))?;
    Ok(from_env
        .or_else(|| cfg.service.token.clone())
        .filter(|t| !t.trim().is_empty()))
}

/// The address the service would listen on, if it runs at all.
fn listen_address(cfg: &ExperimentConfig) -> Option<String> {
    match (&cfg.service.listen, cfg.train.local_workers) {
        (Some(a), _) => Some(a.clone()),
        (None, 0) => Some("0.0.0.0:50051".to_string()),
        (None, _) => None,
    }
}

/// Refuses to serve beyond loopback without a token (unless `service.insecure`):
/// checked at the edge, before any basis policy is made or any file written.
pub fn check_exposure(cfg: &ExperimentConfig) -> Result<()> {
    let Some(listen) = listen_address(cfg) else {
        return Ok(());
    };
    let Ok(addr) = listen.parse::<std::net::SocketAddr>() else {
        return Ok(());
    };
    if effective_token(cfg)?.is_none() && !addr.ip().is_loopback() && !cfg.service.insecure {
        return Err(Error::invalid(
            "service.listen",
            format!(
                "serving {addr} without a token would let anyone who reaches it feed the run: set [service] token (or METAPOLICY_TOKEN), listen on 127.0.0.1, or set service.insecure = true"
            ),
        ));
    }
    Ok(())
}

/// The TLS identity a config serves with, read from its files.
pub fn tls_of(cfg: &ExperimentConfig) -> Result<Option<tonic::transport::ServerTlsConfig>> {
    cfg.service.tls.as_ref().map(server::tls_config).transpose()
}

/// What a worker must present to a run of `cfg`: its token and TLS files. Runs that
/// share a port must agree on it.
pub fn credentials(
    cfg: &ExperimentConfig,
) -> Result<(Option<String>, Option<metapolicy_common::config::TlsConfig>)> {
    Ok((effective_token(cfg)?, cfg.service.tls.clone()))
}

/// Where a run's rollout service takes workers.
pub enum Serve<'a> {
    /// Its config's own address, if it has one (or the default one, without local
    /// workers).
    OwnAddress,
    /// The port the runs of a report share.
    Shared(&'a SharedPort),
}

/// Starts the rollout service when the config asks for one (or has no local
/// workers), or mounts it on a shared port, and waits for `service.min_workers`
/// when there are no local workers. Workers get the resolved config and `basis`
/// (the policy files) from it; the service counts its connected workers in
/// `connected` (the run's metrics read it).
pub fn start(
    cfg: &ExperimentConfig,
    scheduler: &Arc<EpisodeScheduler>,
    simulation: &Simulation,
    basis: &[PolicyFile],
    connected: &Arc<AtomicU64>,
    serve: Serve<'_>,
    stop: &Stop,
) -> Result<Option<RunningServer>> {
    // Where, resolved once: the shared port, or the config's own address parsed.
    enum Place<'a> {
        Shared(&'a SharedPort),
        Own(std::net::SocketAddr),
    }
    let place = match (serve, listen_address(cfg)) {
        (Serve::Shared(port), _) => Place::Shared(port),
        (Serve::OwnAddress, None) => return Ok(None),
        (Serve::OwnAddress, Some(listen)) => Place::Own(listen.parse().map_err(|_| {
            Error::invalid("service.listen", format!("`{listen}` is not an address"))
        })?),
    };
    let experiment = Experiment {
        config_toml: cfg.to_toml(),
        basis_policies: basis.iter().map(PolicyFile::to_bytes).collect(),
        run_seed: cfg.seed,
        worker_id: 0,
        max_in_flight: 0,
    };
    let shape = TrajectoryShape {
        obs_dim: simulation.domain().obs_dim(),
        actions: simulation.architecture().action_space(),
        horizon: simulation.domain().horizon(),
        ranges: simulation.domain().value_ranges(),
    };
    let token = effective_token(cfg)?;
    check_exposure(cfg)?;
    let limits = ServiceLimits {
        token,
        max_workers: cfg.service.max_workers,
        heartbeat: Duration::from_secs_f64(cfg.service.heartbeat_seconds),
    };
    let service = RolloutService::new(
        scheduler.clone(),
        experiment,
        shape,
        cfg.train.local_workers as u64,
        limits,
        connected.clone(),
    );
    let server = match place {
        Place::Shared(port) => {
            let server = RunningServer::mounted(port.mount(service), port.addr());
            info!(addr = %server.addr, "taking rollout workers on the report's shared port");
            server
        }
        Place::Own(addr) => {
            let tls = tls_of(cfg)?;
            let scheme = if tls.is_some() { "https" } else { "http" };
            let limit = admission::connection_limit(cfg.service.max_workers);
            let server = server::spawn_server(service, addr, tls, limit)?;
            info!(addr = %server.addr, "serving rollout workers ({scheme}://)");
            server
        }
    };
    if cfg.train.local_workers == 0 {
        info!(
            min_workers = cfg.service.min_workers,
            "no local workers: waiting for remote workers to connect"
        );
        while (connected.load(Ordering::SeqCst) as usize) < cfg.service.min_workers {
            if stop.requested() {
                server.stop(Goodbye {
                    reason: "the learner was stopped by a signal".into(),
                    finished: false,
                });
                return Err(Error::StoppedWhileWaiting);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    Ok(Some(server))
}
