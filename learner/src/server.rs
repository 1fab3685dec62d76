//! The rollout service: remote workers connect over gRPC and take episodes from the
//! same `EpisodeScheduler` the local workers use.
//!
//! One bidirectional stream per worker (`Rollout.Session`): the worker's first
//! message registers it; the learner answers with the experiment (config and basis
//! policy files: a worker needs no files of its own), then, for each of the worker's
//! threads, sends the weights (when their version changed) and an episode
//! assignment; each trajectory that comes back is validated before it can reach the
//! scheduler. A worker whose stream ends, or that sends bad data, is dropped and its
//! episodes go to others.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use common::rollout::Trajectory;
use metapolicy_proto::learner_message::Body as Out;
use metapolicy_proto::rollout_server::{Rollout, RolloutServer};
use metapolicy_proto::worker_message::Body as In;
use metapolicy_proto::{Experiment, LearnerMessage, WorkerMessage};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};
use tracing::{info, warn};

use crate::scheduler::{EpisodeAssignment, EpisodeScheduler, Submission, WorkerId};

/// The protocol version this learner speaks.
pub const PROTOCOL_VERSION: u32 = 1;
/// Most assignments one worker may hold at once.
const MAX_THREADS_PER_WORKER: u32 = 64;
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
    t: &metapolicy_proto::Trajectory,
    a: &EpisodeAssignment,
    shape: &TrajectoryShape,
) -> Result<Trajectory, String> {
    if (t.iteration, t.version, t.episode) != (a.iteration, a.version, a.episode) {
        return Err(format!(
            "trajectory for iteration {} version {} episode {} was not assigned",
            t.iteration, t.version, t.episode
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
        observations: t.observations.clone(),
        choices: t.actions.iter().map(|&c| c as usize).collect(),
        continuous_actions: t.continuous_actions.clone(),
        rewards: t.rewards.clone(),
        positions: Vec::new(),
        terminated: t.terminated,
        success: t.success,
    })
}

/// The gRPC service.
pub struct RolloutService {
    /// The shared token workers must send as `authorization: Bearer <token>`.
    token: Option<String>,
    scheduler: Arc<EpisodeScheduler>,
    experiment: Experiment,
    shape: TrajectoryShape,
    /// Ids above the local workers'.
    next_worker: AtomicU64,
    connected: Arc<AtomicU64>,
}

impl RolloutService {
    pub fn new(
        scheduler: Arc<EpisodeScheduler>,
        experiment: Experiment,
        shape: TrajectoryShape,
        first_id: u64,
        token: Option<String>,
    ) -> Self {
        RolloutService {
            token,
            scheduler,
            experiment,
            shape,
            next_worker: AtomicU64::new(first_id),
            connected: Arc::new(AtomicU64::new(0)),
        }
    }

    /// How many remote workers are connected now.
    pub fn connected(&self) -> Arc<AtomicU64> {
        self.connected.clone()
    }
}

/// Compares without an early exit, so timing does not reveal the token.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Decrements the connected count and hands a worker's episodes back when its
/// session ends, however it ends.
struct SessionGuard {
    id: WorkerId,
    scheduler: Arc<EpisodeScheduler>,
    connected: Arc<AtomicU64>,
}

impl Drop for SessionGuard {
    fn drop(&mut self) {
        self.scheduler.worker_lost(self.id);
        self.connected.fetch_sub(1, Ordering::SeqCst);
    }
}

#[tonic::async_trait]
impl Rollout for RolloutService {
    type SessionStream = ReceiverStream<Result<LearnerMessage, Status>>;

    async fn session(
        &self,
        request: Request<Streaming<WorkerMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        if let Some(token) = &self.token {
            let presented = request
                .metadata()
                .get("authorization")
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.strip_prefix("Bearer "));
            if !presented.is_some_and(|p| constant_time_eq(p.as_bytes(), token.as_bytes())) {
                warn!(peer = ?request.remote_addr(), "refused a worker without the right token");
                return Err(Status::unauthenticated(
                    "missing or wrong token (worker --token or METAPOLICY_TOKEN)",
                ));
            }
        }
        let mut inbound = request.into_inner();
        let register = match inbound.message().await? {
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
                "protocol version {} is not {PROTOCOL_VERSION}",
                register.protocol_version
            )));
        }
        let threads = register.threads.clamp(1, MAX_THREADS_PER_WORKER);
        let id = self.next_worker.fetch_add(1, Ordering::SeqCst);
        self.connected.fetch_add(1, Ordering::SeqCst);
        info!(worker = id, name = %register.name, threads, "worker connected");
        let guard = SessionGuard {
            id,
            scheduler: self.scheduler.clone(),
            connected: self.connected.clone(),
        };

        let (tx, rx) = mpsc::channel::<Result<LearnerMessage, Status>>(4 * threads as usize + 4);
        let experiment = Experiment {
            worker_id: id,
            ..self.experiment.clone()
        };
        tx.send(Ok(LearnerMessage {
            body: Some(Out::Experiment(experiment)),
        }))
        .await
        .map_err(|_| Status::cancelled("worker left"))?;

        // Assignments out with this worker, by (iteration, episode).
        let outstanding: Arc<Mutex<HashMap<(u64, u64), EpisodeAssignment>>> = Arc::default();
        // A token per free worker thread: the dispatcher hands out one assignment per token.
        let (free_tx, free_rx) = std::sync::mpsc::channel::<()>();
        for _ in 0..threads {
            let _ = free_tx.send(());
        }
        let dispatcher = {
            let (scheduler, outstanding, tx) =
                (self.scheduler.clone(), outstanding.clone(), tx.clone());
            std::thread::Builder::new()
                .name(format!("dispatch-{id}"))
                .spawn(move || {
                    let mut sent_version = None;
                    while free_rx.recv().is_ok() {
                        let Some(a) = scheduler.next_assignment(id) else {
                            break;
                        };
                        let mut messages = Vec::new();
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
                            episodes: vec![a.episode],
                        }));
                        outstanding
                            .lock()
                            .expect("outstanding lock")
                            .insert((a.iteration, a.episode), a);
                        for m in messages {
                            if tx
                                .blocking_send(Ok(LearnerMessage { body: Some(m) }))
                                .is_err()
                            {
                                // The worker is gone; the guard hands its episodes back.
                                scheduler.worker_lost(id);
                                return;
                            }
                        }
                    }
                })
        };
        if dispatcher.is_err() {
            return Err(Status::resource_exhausted(
                "could not start a dispatcher thread",
            ));
        }

        let (scheduler, shape) = (self.scheduler.clone(), self.shape.clone());
        tokio::spawn(async move {
            let _guard = guard;
            loop {
                let msg = match inbound.message().await {
                    Ok(Some(m)) => m,
                    Ok(None) => break,
                    Err(e) => {
                        warn!(worker = id, error = %e, "worker stream failed");
                        break;
                    }
                };
                match msg.body {
                    Some(In::Trajectory(t)) => {
                        let assignment = outstanding
                            .lock()
                            .expect("outstanding lock")
                            .remove(&(t.iteration, t.episode));
                        let checked = match &assignment {
                            Some(a) => validate(&t, a, &shape),
                            None => Err(format!(
                                "episode {} of iteration {} was not assigned to this worker",
                                t.episode, t.iteration
                            )),
                        };
                        match checked {
                            Ok(traj) => {
                                let a = assignment.expect("validated against it");
                                if scheduler.submit(&a, traj) == Submission::Stale {
                                    tracing::debug!(
                                        worker = id,
                                        episode = a.episode,
                                        "stale result dropped"
                                    );
                                }
                                let _ = free_tx.send(());
                            }
                            Err(why) => {
                                warn!(worker = id, %why, "bad trajectory: dropping the worker");
                                let _ = tx.send(Err(Status::invalid_argument(why))).await;
                                break;
                            }
                        }
                    }
                    Some(In::Heartbeat(_)) => {}
                    Some(In::Register(_)) | None => {
                        let _ = tx
                            .send(Err(Status::invalid_argument(
                                "unexpected message after Register",
                            )))
                            .await;
                        break;
                    }
                }
            }
            info!(worker = id, "worker disconnected");
            // Dropping free_tx stops the dispatcher at its next token wait.
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

/// A running rollout server; `stop` shuts it down.
pub struct RunningServer {
    pub addr: SocketAddr,
    stop: tokio::sync::oneshot::Sender<()>,
    thread: std::thread::JoinHandle<()>,
}

/// How long a stopping server waits for workers to end their sessions.
const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

impl RunningServer {
    /// Stops accepting work, lets sessions end for a short grace period, then closes.
    pub fn stop(self) {
        let _ = self.stop.send(());
        let _ = self.thread.join();
    }
}

/// Serves `service` on `addr` on a runtime of its own.
pub fn spawn_server(service: RolloutService, addr: SocketAddr) -> std::io::Result<RunningServer> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let listener = runtime.block_on(tokio::net::TcpListener::bind(addr))?;
    let local = listener.local_addr()?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("rollout-server".into())
        .spawn(move || {
            runtime.block_on(async move {
                let server = RolloutServer::new(service)
                    .max_decoding_message_size(MAX_MESSAGE_BYTES)
                    .max_encoding_message_size(MAX_MESSAGE_BYTES);
                let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
                let (graceful_tx, graceful_rx) = tokio::sync::oneshot::channel::<()>();
                let serve = tonic::transport::Server::builder()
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
                // Sessions normally end at once (workers get Shutdown); a stuck one does
                // not hold the learner.
                let _ = tokio::time::timeout(SHUTDOWN_GRACE, serve).await;
            });
            runtime.shutdown_background();
        })?;
    Ok(RunningServer {
        addr: local,
        stop: stop_tx,
        thread,
    })
}
