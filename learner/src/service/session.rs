//! One worker's session after it registered: a dispatcher task hands it episodes
//! (one per free slot, with each weight version's message encoded once for all),
//! the session task reads its messages (trajectories, checked before they reach the
//! scheduler; heartbeats; failures), sends heartbeats, and says goodbye when the
//! learner stops. However it ends, its episodes go back to the
//! scheduler and its slot is freed.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use metapolicy_proto::learner_message::Body as Out;
use metapolicy_proto::wire::{
    TrajectoryShape, heartbeat_now, trajectory_from_message, weights_to_message,
};
use metapolicy_proto::worker_message::Body as In;
use metapolicy_proto::{LearnerMessage, WorkerMessage};
use tokio::sync::{mpsc, watch};
use tonic::{Status, Streaming};
use tracing::{info, warn};

use super::{Goodbye, MAX_EPISODES_PER_ASSIGNMENT, MAX_IN_FLIGHT_PER_WORKER, ServiceLimits};
use crate::scheduler::{EpisodeAssignment, EpisodeScheduler, Submission, WorkerId};

/// A worker as failures count it: its address and the name it registered with.
pub(super) type WorkerIdentity = (std::net::IpAddr, String);

/// Episodes that workers reported they could not simulate: which workers did, and
/// in how many sessions.
pub(super) type Failures =
    Arc<Mutex<HashMap<(u64, u64), (std::collections::HashSet<WorkerIdentity>, u32)>>>;

/// Sessions that may fail one episode before the run stops, whoever they are (so a
/// lone worker with an episode it cannot simulate does not loop forever).
const FAILED_SESSIONS_LIMIT: u32 = 3;

/// Hands a worker's episodes back and frees its slot when its session ends, however
/// it ends.
pub(super) struct SessionGuard {
    pub(super) id: WorkerId,
    pub(super) scheduler: Arc<EpisodeScheduler>,
    pub(super) _slot: Slot,
}

impl Drop for SessionGuard {
    fn drop(&mut self) {
        self.scheduler.worker_lost(self.id);
    }
}

/// One counted session (of `max_workers`), released on drop.
pub(super) struct Slot(pub(super) Arc<AtomicU64>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

type Outgoing = mpsc::Sender<Result<LearnerMessage, Status>>;

pub(super) type Outstanding = Arc<Mutex<HashMap<(u64, u64), EpisodeAssignment>>>;

/// Each weight version's message, encoded once for every session (a clone shares
/// its bytes): a thousand sessions must not encode a thousand copies.
#[derive(Default)]
pub(super) struct EncodedWeights(Mutex<Option<metapolicy_proto::Weights>>);

impl EncodedWeights {
    fn message(&self, a: &EpisodeAssignment) -> metapolicy_proto::Weights {
        let mut newest = self.0.lock().expect("weights lock");
        match &*newest {
            Some(w) if w.version == a.version => w.clone(),
            // A session still on an older version (a straggler) encodes its own.
            Some(w) if w.version > a.version => weights_to_message(a.version, &a.params),
            _ => newest
                .insert(weights_to_message(a.version, &a.params))
                .clone(),
        }
    }
}

/// Free slots of a worker, one token each (sent by its session as its results come
/// back).
pub(super) type FreeSlots = mpsc::UnboundedReceiver<()>;

/// Hands this worker one assignment per free slot, as a task on the runtime (it
/// waits for the scheduler between iterations without a thread). Ends when the
/// worker is reported lost or its stream closes.
pub(super) async fn dispatch(
    id: WorkerId,
    scheduler: Arc<EpisodeScheduler>,
    outstanding: Outstanding,
    weights: Arc<EncodedWeights>,
    tx: Outgoing,
    mut free_rx: FreeSlots,
) {
    let mut sent_version = None;
    // Slots of this worker that are free and not yet filled.
    let mut free = 0usize;
    loop {
        if free == 0 {
            match free_rx.recv().await {
                Some(()) => free = 1,
                None => return,
            }
        }
        while free_rx.try_recv().is_ok() {
            free += 1;
        }
        let Some(first) = scheduler.next_assignment(id).await else {
            return;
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
            messages.push(Out::Weights(weights.message(a)));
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
            if tx.send(Ok(LearnerMessage { body: Some(m) })).await.is_err() {
                // The worker is gone; its episodes go to others.
                scheduler.worker_lost(id);
                return;
            }
        }
    }
}

/// One worker's session after registration: reads its messages, sends heartbeats,
/// and says goodbye when the learner stops.
pub(super) struct Session {
    pub(super) id: WorkerId,
    pub(super) guard: SessionGuard,
    pub(super) inbound: Streaming<WorkerMessage>,
    pub(super) tx: Outgoing,
    pub(super) free_tx: mpsc::UnboundedSender<()>,
    pub(super) outstanding: Outstanding,
    pub(super) scheduler: Arc<EpisodeScheduler>,
    pub(super) shape: TrajectoryShape,
    pub(super) limits: ServiceLimits,
    pub(super) shutdown: watch::Receiver<Option<Goodbye>>,
    pub(super) failures: Failures,
    /// Who this worker is across its sessions (for counting its failures once).
    pub(super) identity: WorkerIdentity,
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

impl Session {
    pub(super) async fn run(mut self) {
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
                    let beat = LearnerMessage { body: Some(Out::Heartbeat(heartbeat_now())) };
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
        if t.version != a.version {
            return Err(Ending::Refused(Status::invalid_argument(format!(
                "episode {} was assigned with weights version {}, the trajectory claims version {}",
                t.episode, a.version, t.version
            ))));
        }
        let trajectory = trajectory_from_message(t, &self.shape)
            .map_err(|why| Ending::Refused(Status::invalid_argument(why.to_string())))?;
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
                let message = metapolicy_proto::peer_text(&f.message, 1000);
                tracing::error!(worker = self.id, episode = f.episode, %message, "a worker could not simulate an episode");
                // One worker's failure may be its own fault; two workers failing
                // the same episode means the experiment cannot run.
                // Counted per worker (address and name), not per session: one worker
                // reconnecting and failing again is still one worker.
                let (distinct, sessions) = {
                    let mut failures = self.failures.lock().expect("failures lock");
                    let (who, sessions) = failures.entry(key).or_default();
                    who.insert(self.identity.clone());
                    *sessions += 1;
                    (who.len(), *sessions)
                };
                if distinct >= 2 || sessions >= FAILED_SESSIONS_LIMIT {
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
