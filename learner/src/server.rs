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

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::rollout::Trajectory;
use metapolicy_proto::learner_message::Body as Out;
use metapolicy_proto::rollout_server::{Rollout, RolloutServer};
use metapolicy_proto::worker_message::Body as In;
use metapolicy_proto::{Experiment, LearnerMessage, WorkerMessage};
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};
use tracing::{info, warn};

use crate::scheduler::{EpisodeAssignment, EpisodeScheduler, Submission, WorkerId};

/// The protocol version this learner speaks.
pub const PROTOCOL_VERSION: u32 = 1;
/// Most threads a worker may ask to be fed for.
const MAX_THREADS_PER_WORKER: u32 = 64;
/// Episodes out with a worker per thread: one running, the rest queued, so a thread
/// never waits a network round trip for its next episode.
const IN_FLIGHT_PER_THREAD: u32 = 4;
/// Most episodes in one assignment message.
const MAX_EPISODES_PER_ASSIGNMENT: usize = 16;
/// Most episodes out with one worker (and so in one of its batches).
const MAX_IN_FLIGHT_PER_WORKER: u32 = MAX_THREADS_PER_WORKER * IN_FLIGHT_PER_THREAD;
/// Largest message accepted or sent (a 500-step trajectory is ~30 KiB).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// What a trajectory must look like to enter a batch.
#[derive(Clone, Debug)]
pub struct TrajectoryShape {
    pub obs_dim: usize,
    /// Number of discrete choices, or `None` for continuous actions of `action_dim`.
    pub choices: Option<usize>,
    pub action_dim: usize,
    pub horizon: usize,
}

/// Checks a received trajectory against its assignment and the experiment's shape;
/// the error says what is wrong.
pub fn validate(
    t: metapolicy_proto::Trajectory,
    a: &EpisodeAssignment,
    shape: &TrajectoryShape,
) -> Result<Trajectory, String> {
    if (t.iteration, t.episode) != (a.iteration, a.episode) {
        return Err(format!(
            "episode {} of iteration {} was not assigned to this worker",
            t.episode, t.iteration
        ));
    }
    if t.version != a.version {
        return Err(format!(
            "episode {} was assigned with weights version {}, the trajectory claims version {}",
            t.episode, a.version, t.version
        ));
    }
    let steps = t.rewards.len();
    if steps == 0 || steps > shape.horizon {
        return Err(format!(
            "episode {} has {steps} steps; 1..={} allowed",
            t.episode, shape.horizon
        ));
    }
    if t.obs_dim as usize != shape.obs_dim || t.observations.len() != steps * shape.obs_dim {
        return Err(format!(
            "episode {}: {} observation values for {steps} steps of dimension {}",
            t.episode,
            t.observations.len(),
            shape.obs_dim
        ));
    }
    if t.observations
        .iter()
        .chain(&t.rewards)
        .chain(&t.continuous_actions)
        .any(|x| !x.is_finite())
    {
        return Err(format!("episode {}: non-finite numbers", t.episode));
    }
    match shape.choices {
        Some(k) => {
            if t.actions.len() != steps || !t.continuous_actions.is_empty() {
                return Err(format!(
                    "episode {}: {} actions for {steps} steps",
                    t.episode,
                    t.actions.len()
                ));
            }
            if let Some(bad) = t.actions.iter().find(|&&c| c as usize >= k) {
                return Err(format!(
                    "episode {}: action {bad} out of range 0..{k}",
                    t.episode
                ));
            }
        }
        None => {
            if t.continuous_actions.len() != steps * shape.action_dim || !t.actions.is_empty() {
                return Err(format!(
                    "episode {}: {} action values for {steps} steps",
                    t.episode,
                    t.continuous_actions.len()
                ));
            }
        }
    }
    Ok(Trajectory {
        obs_dim: shape.obs_dim,
        choices: t.actions.iter().map(|&c| c as usize).collect(),
        observations: t.observations,
        continuous_actions: t.continuous_actions,
        rewards: t.rewards,
        positions: Vec::new(),
        terminated: t.terminated,
        success: t.success,
    })
}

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
        self.heartbeat * common::config::HEARTBEATS_MISSED_LIMIT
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
    failures: Arc<Mutex<HashMap<(u64, u64), WorkerId>>>,
}

impl RolloutService {
    pub fn new(
        scheduler: Arc<EpisodeScheduler>,
        experiment: Experiment,
        shape: TrajectoryShape,
        first_id: u64,
        limits: ServiceLimits,
    ) -> Self {
        let (shutdown_tx, shutdown) = watch::channel(None);
        RolloutService {
            limits,
            scheduler,
            experiment,
            shape,
            next_worker: AtomicU64::new(first_id),
            connected: Arc::new(AtomicU64::new(0)),
            shutdown,
            shutdown_tx: Arc::new(shutdown_tx),
            failures: Arc::default(),
        }
    }

    /// How many remote workers are connected now.
    pub fn connected(&self) -> Arc<AtomicU64> {
        self.connected.clone()
    }

    fn check_token<T>(&self, request: &Request<T>) -> Result<(), Status> {
        let Some(token) = &self.limits.token else {
            return Ok(());
        };
        let presented = request
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        if presented.is_some_and(|p| constant_time_eq(p.as_bytes(), token.as_bytes())) {
            Ok(())
        } else {
            warn!(peer = ?request.remote_addr(), "refused a worker without the right token");
            Err(Status::unauthenticated(
                "missing or wrong token (worker --token or METAPOLICY_TOKEN)",
            ))
        }
    }
}

/// Compares without an early exit, so timing does not reveal the token.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Hands a worker's episodes back and frees its slot when its session ends, however
/// it ends.
struct SessionGuard {
    id: WorkerId,
    scheduler: Arc<EpisodeScheduler>,
    _slot: Slot,
}

impl Drop for SessionGuard {
    fn drop(&mut self) {
        self.scheduler.worker_lost(self.id);
    }
}

/// One counted session (of `max_workers`), released on drop.
struct Slot(Arc<AtomicU64>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

type Outgoing = mpsc::Sender<Result<LearnerMessage, Status>>;

#[tonic::async_trait]
impl Rollout for RolloutService {
    type SessionStream = ReceiverStream<Result<LearnerMessage, Status>>;

    async fn session(
        &self,
        request: Request<Streaming<WorkerMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        self.check_token(&request)?;
        // Reserve a slot first, so a burst of connections cannot overshoot the limit.
        let slot = Slot(self.connected.clone());
        if self.connected.fetch_add(1, Ordering::SeqCst) as usize >= self.limits.max_workers {
            return Err(Status::resource_exhausted(format!(
                "the learner already has its maximum of {} workers (service.max_workers)",
                self.limits.max_workers
            )));
        }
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
        info!(worker = id, name = %register.name, threads, "worker connected");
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
        let (free_tx, free_rx) = std::sync::mpsc::channel::<()>();
        for _ in 0..max_in_flight {
            let _ = free_tx.send(());
        }
        spawn_dispatcher(
            id,
            self.scheduler.clone(),
            outstanding.clone(),
            tx.clone(),
            free_rx,
        )?;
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
        };
        tokio::spawn(session.run());
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

type Outstanding = Arc<Mutex<HashMap<(u64, u64), EpisodeAssignment>>>;

/// Hands this worker one assignment per free thread, on a thread of its own (the
/// scheduler blocks). Ends when the worker is reported lost or its stream closes.
fn spawn_dispatcher(
    id: WorkerId,
    scheduler: Arc<EpisodeScheduler>,
    outstanding: Outstanding,
    tx: Outgoing,
    free_rx: std::sync::mpsc::Receiver<()>,
) -> Result<(), Status> {
    std::thread::Builder::new()
        .name(format!("dispatch-{id}"))
        .spawn(move || {
            let mut sent_version = None;
            // Slots of this worker that are free and not yet filled.
            let mut free = 0usize;
            loop {
                if free == 0 {
                    match free_rx.recv() {
                        Ok(()) => free = 1,
                        Err(_) => break,
                    }
                }
                while free_rx.try_recv().is_ok() {
                    free += 1;
                }
                let Some(first) = scheduler.next_assignment(id) else {
                    break;
                };
                free -= 1;
                // Fill the other free slots in the same message, if there is work.
                let mut batch = vec![first];
                while free > 0 && batch.len() < MAX_EPISODES_PER_ASSIGNMENT {
                    let Some(a) = scheduler.try_next_assignment(id, &batch[0]) else {
                        break;
                    };
                    batch.push(a);
                    free -= 1;
                }
                let a = &batch[0];
                let mut messages = Vec::with_capacity(2);
                if sent_version != Some(a.version) {
                    messages.push(Out::Weights(metapolicy_proto::Weights {
                        version: a.version,
                        parameters: a.params.to_vec(),
                    }));
                    sent_version = Some(a.version);
                }
                messages.push(Out::Assignment(metapolicy_proto::EpisodeAssignment {
                    version: a.version,
                    iteration: a.iteration,
                    episodes: batch.iter().map(|a| a.episode).collect(),
                }));
                {
                    let mut outstanding = outstanding.lock().expect("outstanding lock");
                    for a in batch {
                        outstanding.insert((a.iteration, a.episode), a);
                    }
                }
                for m in messages {
                    if tx
                        .blocking_send(Ok(LearnerMessage { body: Some(m) }))
                        .is_err()
                    {
                        // The worker is gone; its episodes go to others.
                        scheduler.worker_lost(id);
                        return;
                    }
                }
            }
        })
        .map(|_| ())
        .map_err(|_| Status::resource_exhausted("could not start a dispatcher thread"))
}

/// One worker's session after registration: reads its messages, sends heartbeats,
/// and says goodbye when the learner stops.
struct Session {
    id: WorkerId,
    guard: SessionGuard,
    inbound: Streaming<WorkerMessage>,
    tx: Outgoing,
    free_tx: std::sync::mpsc::Sender<()>,
    outstanding: Outstanding,
    scheduler: Arc<EpisodeScheduler>,
    shape: TrajectoryShape,
    limits: ServiceLimits,
    shutdown: watch::Receiver<Option<Goodbye>>,
    failures: Arc<Mutex<HashMap<(u64, u64), WorkerId>>>,
}

/// Why a session ended.
enum Ending {
    /// The worker closed its stream or the connection broke.
    Left(String),
    /// The worker broke the protocol: it is told why.
    Refused(Status),
    /// The learner is stopping.
    Shutdown(Goodbye),
}

/// What the learner tells its workers when it stops.
#[derive(Clone, Debug)]
pub struct Goodbye {
    pub reason: String,
    /// The run is over (rather than this learner process stopping).
    pub finished: bool,
}

impl Session {
    async fn run(mut self) {
        let id = self.id;
        let mut heartbeat = tokio::time::interval(self.limits.heartbeat);
        heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let silence = self.limits.silence_limit();
        let mut last_heard = tokio::time::Instant::now();
        let ending = loop {
            if let Some(reason) = self.shutdown.borrow().clone() {
                break Ending::Shutdown(reason);
            }
            tokio::select! {
                msg = self.inbound.message() => {
                    last_heard = tokio::time::Instant::now();
                    match msg {
                        Ok(Some(m)) => {
                            if let Err(ending) = self.handle(m) {
                                break ending;
                            }
                        }
                        Ok(None) => break Ending::Left("the worker closed its stream".into()),
                        // A broken connection, or a message over the size limit.
                        Err(e) => break Ending::Refused(Status::new(
                            e.code(),
                            format!("the worker's stream failed: {}", e.message()),
                        )),
                    }
                }
                _ = heartbeat.tick() => {
                    if last_heard.elapsed() > silence {
                        break Ending::Refused(Status::deadline_exceeded(format!(
                            "no message from the worker for {silence:?}"
                        )));
                    }
                    let beat = LearnerMessage { body: Some(Out::Heartbeat(unix_now())) };
                    // A full queue means the worker is not reading: the silence check catches it.
                    let _ = self.tx.try_send(Ok(beat));
                }
                changed = self.shutdown.changed() => {
                    if changed.is_err() {
                        break Ending::Shutdown(Goodbye {
                            reason: "the learner stopped".into(),
                            finished: false,
                        });
                    }
                }
            }
        };
        match ending {
            Ending::Left(why) => info!(worker = id, %why, "worker disconnected"),
            Ending::Refused(status) => {
                warn!(worker = id, why = %status.message(), "dropping the worker");
                let _ = self.tx.send(Err(status)).await;
            }
            Ending::Shutdown(Goodbye { reason, finished }) => {
                let bye = LearnerMessage {
                    body: Some(Out::Shutdown(metapolicy_proto::Shutdown {
                        reason,
                        finished,
                    })),
                };
                let _ = self.tx.send(Ok(bye)).await;
            }
        }
        // Dropping the guard hands the worker's episodes back and stops its
        // dispatcher; dropping free_tx and tx ends the stream.
        drop(self.guard);
    }

    /// Validates one trajectory against its assignment and hands it to the scheduler.
    fn accept(&mut self, t: metapolicy_proto::Trajectory) -> Result<(), Ending> {
        let assignment = self
            .outstanding
            .lock()
            .expect("outstanding lock")
            .remove(&(t.iteration, t.episode));
        let Some(a) = assignment else {
            return Err(Ending::Refused(Status::invalid_argument(format!(
                "episode {} of iteration {} was not assigned to this worker",
                t.episode, t.iteration
            ))));
        };
        let trajectory = validate(t, &a, &self.shape)
            .map_err(|why| Ending::Refused(Status::invalid_argument(why)))?;
        if self.scheduler.submit(&a, trajectory) == Submission::Stale {
            tracing::debug!(
                worker = self.id,
                episode = a.episode,
                "stale result dropped"
            );
        }
        let _ = self.free_tx.send(());
        Ok(())
    }

    /// Handles one message from the worker.
    fn handle(&mut self, msg: WorkerMessage) -> Result<(), Ending> {
        match msg.body {
            Some(In::Trajectories(batch)) => {
                if batch.trajectories.len() > MAX_IN_FLIGHT_PER_WORKER as usize {
                    return Err(Ending::Refused(Status::invalid_argument(format!(
                        "a batch of {} trajectories; at most {MAX_IN_FLIGHT_PER_WORKER}",
                        batch.trajectories.len()
                    ))));
                }
                for t in batch.trajectories {
                    self.accept(t)?;
                }
                Ok(())
            }
            Some(In::Heartbeat(_)) => Ok(()),
            Some(In::Failure(f)) => {
                let key = (f.iteration, f.episode);
                let assigned = self
                    .outstanding
                    .lock()
                    .expect("outstanding lock")
                    .contains_key(&key);
                if !assigned {
                    return Err(Ending::Refused(Status::invalid_argument(format!(
                        "reported a failure of episode {} of iteration {}, which was not assigned to it",
                        f.episode, f.iteration
                    ))));
                }
                let message: String = f.message.chars().take(1000).collect();
                tracing::error!(worker = self.id, episode = f.episode, %message, "a worker could not simulate an episode");
                // One worker's failure may be its own fault; two workers failing
                // the same episode means the experiment cannot run.
                let earlier = self
                    .failures
                    .lock()
                    .expect("failures lock")
                    .insert(key, self.id);
                if earlier.is_some_and(|w| w != self.id) {
                    self.scheduler.fail(format!(
                        "two workers could not simulate episode {} of iteration {}: {message}",
                        f.episode, f.iteration
                    ));
                }
                Err(Ending::Left("it could not simulate an episode".into()))
            }
            Some(In::Register(_)) | None => Err(Ending::Refused(Status::invalid_argument(
                "unexpected message after Register",
            ))),
        }
    }
}

fn unix_now() -> metapolicy_proto::Heartbeat {
    metapolicy_proto::Heartbeat {
        unix_millis: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
    }
}

/// A running rollout server; `stop` shuts it down.
pub struct RunningServer {
    pub addr: SocketAddr,
    stop: tokio::sync::oneshot::Sender<()>,
    shutdown: Arc<watch::Sender<Option<Goodbye>>>,
    thread: std::thread::JoinHandle<()>,
}

/// How long a stopping server waits for workers to end their sessions.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

impl RunningServer {
    /// Tells every worker why the learner stops, lets sessions end for a short grace
    /// period, then closes.
    pub fn stop(self, goodbye: Goodbye) {
        let _ = self.shutdown.send(Some(goodbye));
        let _ = self.stop.send(());
        let _ = self.thread.join();
    }
}

/// The server's TLS identity and optional client CA, read from PEM files.
pub fn tls_config(
    tls: &common::config::TlsConfig,
    base: &std::path::Path,
) -> anyhow::Result<tonic::transport::ServerTlsConfig> {
    use anyhow::Context;
    let read = |p: &std::path::Path, what: &str| {
        let path = base.join(p);
        std::fs::read(&path)
            .with_context(|| format!("service.tls.{what}: reading {}", path.display()))
    };
    let identity =
        tonic::transport::Identity::from_pem(read(&tls.cert, "cert")?, read(&tls.key, "key")?);
    let mut config = tonic::transport::ServerTlsConfig::new().identity(identity);
    if let Some(ca) = &tls.client_ca {
        config = config.client_ca_root(tonic::transport::Certificate::from_pem(read(
            ca,
            "client_ca",
        )?));
    }
    Ok(config)
}

/// Serves `service` on `addr` on a runtime of its own, over TLS when `tls` is given.
pub fn spawn_server(
    service: RolloutService,
    addr: SocketAddr,
    tls: Option<tonic::transport::ServerTlsConfig>,
) -> anyhow::Result<RunningServer> {
    use anyhow::Context;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let listener = runtime.block_on(tokio::net::TcpListener::bind(addr))?;
    let local = listener.local_addr()?;
    let mut builder = tonic::transport::Server::builder()
        // Workers behind NAT or a dead peer: probe the connection too.
        .http2_keepalive_interval(Some(Duration::from_secs(10)))
        .http2_keepalive_timeout(Some(Duration::from_secs(20)));
    if let Some(tls) = tls {
        builder = builder
            .tls_config(tls)
            .context("the service.tls certificate or key is not valid PEM")?;
    }
    let shutdown = service.shutdown_tx.clone();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("rollout-server".into())
        .spawn(move || {
            runtime.block_on(async move {
                let server = RolloutServer::new(service)
                    .max_decoding_message_size(MAX_MESSAGE_BYTES)
                    .max_encoding_message_size(MAX_MESSAGE_BYTES);
                // Small messages both ways: Nagle's algorithm would hold them back.
                let incoming = tokio_stream::StreamExt::map(
                    tokio_stream::wrappers::TcpListenerStream::new(listener),
                    |stream| {
                        let stream = stream?;
                        stream.set_nodelay(true)?;
                        Ok::<_, std::io::Error>(stream)
                    },
                );
                let (graceful_tx, graceful_rx) = tokio::sync::oneshot::channel::<()>();
                let serve =
                    builder
                        .add_service(server)
                        .serve_with_incoming_shutdown(incoming, async {
                            let _ = graceful_rx.await;
                        });
                tokio::pin!(serve);
                tokio::select! {
                    result = &mut serve => {
                        if let Err(e) = result {
                            warn!(error = %e, "rollout server stopped");
                        }
                        return;
                    }
                    _ = stop_rx => {}
                }
                let _ = graceful_tx.send(());
                // Sessions end at once (workers get Shutdown); a stuck one does not
                // hold the learner.
                let _ = tokio::time::timeout(SHUTDOWN_GRACE, serve).await;
            });
            runtime.shutdown_background();
        })?;
    Ok(RunningServer {
        addr: local,
        stop: stop_tx,
        shutdown,
        thread,
    })
}
