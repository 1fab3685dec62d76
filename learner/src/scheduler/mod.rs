//! Episode assignment: the one scheduling path for every rollout worker, local or
//! remote.
//!
//! An iteration asks for a batch of at least `batch_size` steps of whole episodes.
//! Workers take episode indices 0, 1, 2, ... (each with the weights of the
//! iteration's version); the batch is the shortest prefix of episodes, *in index
//! order*, whose steps reach `batch_size`. Episodes finished beyond that prefix are
//! dropped. So the batch depends only on (weights, run seed, iteration), never on how
//! many workers ran, which one ran what, or in which order results arrived.
//!
//! Faults: an episode handed out and not back within `timeout`, or held by a worker
//! reported lost, goes to the next worker that asks (lowest index first). If the
//! first holder answers after all, the first result in wins; both are the same
//! trajectory anyway, since an episode is a function of its seed and the weights.
//!
//! Remote workers get new episodes only while the batch may still need them (an
//! estimate from the mean episode length, with some to spare): a thousand workers
//! with four slots each would otherwise simulate twice a 2,000-episode batch, and
//! the learner decode every result only to drop half. The estimate decides how
//! many episodes go out, never which ones are in the batch.

use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use metapolicy_common::rollout::Trajectory;

mod iteration;
use iteration::Iteration;

/// Who asks for work: local workers and remote sessions each have an id.
pub type WorkerId = u64;

/// One episode to simulate.
#[derive(Clone, Debug)]
pub struct EpisodeAssignment {
    pub iteration: u64,
    pub version: u64,
    pub episode: u64,
    pub params: Arc<Vec<f64>>,
}

/// What became of a submitted trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Submission {
    Accepted,
    /// Of another iteration or weight version, or after the batch was complete:
    /// dropped.
    Stale,
    /// The episode was already in (a straggler's duplicate): the first result wins.
    Duplicate,
}

/// The batch will never come: an episode could not be simulated (the message says
/// which, by whom, and why).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct BatchFailed(pub String);

/// Whether an assignment may be a new episode beyond the batch's estimated need.
#[derive(Clone, Copy, PartialEq, Eq)]
enum NewEpisodes {
    /// Local workers: as many threads as cores, so they can overshoot by a few only.
    Unlimited,
    /// Remote workers: only while [`Iteration::room_for_new`] says so.
    WhileNeeded,
}

#[derive(Default)]
struct State {
    current: Option<Iteration>,
    closed: bool,
    /// Workers reported lost: they get no more assignments (ids are never reused).
    departed: std::collections::HashSet<WorkerId>,
    /// Set when a worker could not simulate an episode: the batch will never come.
    failure: Option<String>,
    /// Episodes handed out again after their holder timed out or was lost.
    reassigned: u64,
    /// The mean episode length of the last complete batch: the estimate of the next
    /// iteration's need until its own results come in.
    last_mean_steps: Option<f64>,
}

/// What the scheduler holds now, for the metrics endpoint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EpisodeCounts {
    /// Episodes of the current iteration out with a worker.
    pub in_flight: u64,
    /// Episodes handed out again since the run started (their holder timed out or
    /// was lost).
    pub reassigned: u64,
}

/// Hands out episodes and assembles batches; shared by the learner and its workers.
pub struct EpisodeScheduler {
    state: Mutex<State>,
    /// Wakes the training loop's `wait_for_batch` (a thread).
    changed: Condvar,
    /// Counts the same changes for remote sessions waiting between iterations, which
    /// are tasks on the runtime: a thousand of them must not be a thousand threads.
    generation: tokio::sync::watch::Sender<u64>,
    /// Wakes one remote session waiting for room for a new episode (each result
    /// makes room for about one).
    room: tokio::sync::Notify,
    timeout: Duration,
}

impl EpisodeScheduler {
    /// A scheduler that reassigns an episode not back within `timeout`.
    pub fn new(timeout: Duration) -> Arc<Self> {
        Arc::new(EpisodeScheduler {
            state: Mutex::default(),
            changed: Condvar::new(),
            generation: tokio::sync::watch::Sender::new(0),
            room: tokio::sync::Notify::new(),
            timeout,
        })
    }

    /// Tells every waiter that the state changed (called with the state locked, so a
    /// waiter that saw the old generation finds the new state when it looks).
    fn announce(&self) {
        self.changed.notify_all();
        self.generation.send_modify(|g| *g = g.wrapping_add(1));
    }

    /// Starts collecting the batch of `iteration` with weights `version`.
    pub fn begin_iteration(
        &self,
        iteration: u64,
        version: u64,
        params: Arc<Vec<f64>>,
        batch_size: usize,
    ) {
        let mut s = self.state.lock().expect("scheduler lock");
        s.current = Some(Iteration {
            iteration,
            version,
            params,
            batch_size,
            ..Default::default()
        });
        self.announce();
    }

    /// The next episode for a remote `worker`: an overdue one first, else the next
    /// index while the batch may need it. Waits while there is none (between
    /// iterations, or for a result or a deadline to make room); `None` once the
    /// scheduler is closed or `worker` was reported lost.
    pub async fn next_assignment(&self, worker: WorkerId) -> Option<EpisodeAssignment> {
        let mut changes = self.generation.subscribe();
        loop {
            // Seen before looking, so a change made after the look wakes the wait.
            changes.borrow_and_update();
            let waiting_for_room = {
                let mut s = self.state.lock().expect("scheduler lock");
                if s.closed || s.departed.contains(&worker) {
                    // The wake-up that brought it here may have been meant for room:
                    // a session that leaves passes it on.
                    if self.room_for_new(&s) {
                        self.room.notify_one();
                    }
                    return None;
                }
                if let Some(a) = self.take(&mut s, worker, NewEpisodes::WhileNeeded) {
                    // Room for more than this one: pass the wake-up on.
                    if self.room_for_new(&s) {
                        self.room.notify_one();
                    }
                    return Some(a);
                }
                // In an iteration that needs no new episode now: until a result makes
                // room, or the earliest deadline could make one overdue.
                s.current
                    .as_ref()
                    .filter(|it| !it.complete)
                    .map(|it| it.earliest_deadline)
            };
            // The sender lives as long as `self`.
            match waiting_for_room {
                None => {
                    let _ = changes.changed().await;
                }
                Some(deadline) => {
                    let overdue = async {
                        match deadline {
                            Some(at) => tokio::time::sleep_until(at.into()).await,
                            None => std::future::pending().await,
                        }
                    };
                    tokio::select! {
                        _ = self.room.notified() => {}
                        _ = changes.changed() => {}
                        _ = overdue => {}
                    }
                }
            }
        }
    }

    /// Whether the current iteration has room for a new remote episode.
    fn room_for_new(&self, s: &State) -> bool {
        s.current
            .as_ref()
            .is_some_and(|it| it.room_for_new(s.last_mean_steps))
    }

    /// The next episode of the current iteration for an in-process `worker`, never
    /// waiting: `None` once the batch is complete or has failed, the scheduler is
    /// closed, `worker` was reported lost, or `stop` says so. (Until the batch is
    /// complete there is always an episode to hand out: an overdue one or the next.)
    pub fn next_assignment_for_batch(
        &self,
        worker: WorkerId,
        stop: &dyn Fn() -> bool,
    ) -> Option<EpisodeAssignment> {
        let mut s = self.state.lock().expect("scheduler lock");
        if s.closed || s.departed.contains(&worker) || s.failure.is_some() || stop() {
            return None;
        }
        self.take(&mut s, worker, NewEpisodes::Unlimited)
    }

    /// Another episode of the same iteration as `like` for a remote `worker`, without
    /// waiting: `None` when that iteration needs no more now.
    pub fn try_next_assignment(
        &self,
        worker: WorkerId,
        like: &EpisodeAssignment,
    ) -> Option<EpisodeAssignment> {
        let mut s = self.state.lock().expect("scheduler lock");
        if s.closed || s.departed.contains(&worker) {
            return None;
        }
        let same = s
            .current
            .as_ref()
            .is_some_and(|it| (it.iteration, it.version) == (like.iteration, like.version));
        if same {
            self.take(&mut s, worker, NewEpisodes::WhileNeeded)
        } else {
            None
        }
    }

    /// Hands `worker` an episode of the current iteration, if it needs more.
    fn take(&self, s: &mut State, worker: WorkerId, new: NewEpisodes) -> Option<EpisodeAssignment> {
        let State {
            current,
            reassigned,
            last_mean_steps,
            ..
        } = s;
        let it = current.as_mut().filter(|it| !it.complete)?;
        let now = Instant::now();
        let overdue = it.overdue(now);
        if overdue.is_none()
            && new == NewEpisodes::WhileNeeded
            && !it.room_for_new(*last_mean_steps)
        {
            return None;
        }
        let episode = overdue.unwrap_or_else(|| {
            it.next_episode += 1;
            it.next_episode - 1
        });
        if overdue.is_some() {
            *reassigned += 1;
        }
        it.hand_out(episode, worker, now + self.timeout);
        Some(EpisodeAssignment {
            iteration: it.iteration,
            version: it.version,
            episode,
            params: it.params.clone(),
        })
    }

    /// Hands in the trajectory of an assignment.
    pub fn submit(&self, assignment: &EpisodeAssignment, trajectory: Trajectory) -> Submission {
        let mut s = self.state.lock().expect("scheduler lock");
        let Some(it) = s.current.as_mut() else {
            return Submission::Stale;
        };
        if it.iteration != assignment.iteration || it.version != assignment.version || it.complete {
            return Submission::Stale;
        }
        if it.results.contains_key(&assignment.episode) {
            return Submission::Duplicate;
        }
        it.record(assignment.episode, trajectory);
        if it.complete {
            s.last_mean_steps = it.mean_steps();
            self.announce();
        } else {
            self.room.notify_one();
        }
        Submission::Accepted
    }

    /// `worker` is gone (its connection dropped, or it sent bad data): its episodes
    /// become overdue at once and it gets no more.
    pub fn worker_lost(&self, worker: WorkerId) {
        let mut s = self.state.lock().expect("scheduler lock");
        s.departed.insert(worker);
        if let Some(it) = s.current.as_mut().filter(|it| !it.complete) {
            let now = Instant::now();
            let mut held = 0;
            for f in it.in_flight.values_mut().filter(|f| f.worker == worker) {
                f.deadline = now;
                held += 1;
            }
            if held > 0 {
                it.earliest_deadline = Some(now);
                tracing::info!(
                    worker,
                    episodes = held,
                    iteration = it.iteration,
                    "a lost worker's episodes in flight go to others"
                );
            }
        }
        self.announce();
    }

    /// Reports that an episode could not be simulated (a bug or a bad experiment).
    pub fn fail(&self, message: String) {
        let mut s = self.state.lock().expect("scheduler lock");
        s.failure.get_or_insert(message);
        self.announce();
    }

    /// Waits for the current iteration's batch and returns it in episode order, or
    /// `None` as soon as `stop` says so (checked every 100 ms: a signal is honoured
    /// mid-iteration, however long the rollouts take).
    pub fn wait_for_batch(
        &self,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<Vec<Trajectory>>, BatchFailed> {
        let mut s = self.state.lock().expect("scheduler lock");
        while !s.current.as_ref().is_some_and(|it| it.complete) {
            if let Some(f) = &s.failure {
                return Err(BatchFailed(f.clone()));
            }
            if stop() {
                return Ok(None);
            }
            s = self
                .changed
                .wait_timeout(s, Duration::from_millis(100))
                .expect("scheduler lock")
                .0;
        }
        let it = s.current.as_mut().expect("an iteration");
        // The prefix 0..m that first reaches batch_size steps (complete, so present).
        let mut batch = Vec::new();
        let mut total = 0;
        let mut e = 0u64;
        while total < it.batch_size {
            let t = it.results.remove(&e).expect("the prefix is complete");
            total += t.len();
            batch.push(t);
            e += 1;
        }
        Ok(Some(batch))
    }

    /// Episodes in flight now, and reassigned so far.
    pub fn counts(&self) -> EpisodeCounts {
        let s = self.state.lock().expect("scheduler lock");
        EpisodeCounts {
            in_flight: s
                .current
                .as_ref()
                .filter(|it| !it.complete)
                .map_or(0, |it| it.in_flight.len() as u64),
            reassigned: s.reassigned,
        }
    }

    /// Stops every worker waiting for an assignment.
    pub fn close(&self) {
        let mut s = self.state.lock().expect("scheduler lock");
        s.closed = true;
        self.announce();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory() -> Trajectory {
        Trajectory {
            obs_dim: 1,
            observations: vec![0.0],
            choices: vec![0],
            continuous_actions: vec![],
            rewards: vec![1.0],
            positions: vec![[0.0, 0.0]],
            terminated: true,
            success: false,
            ..Default::default()
        }
    }

    #[test]
    fn counts_episodes_in_flight_and_those_a_lost_worker_held() {
        let scheduler = EpisodeScheduler::new(Duration::from_secs(60));
        scheduler.begin_iteration(0, 0, Arc::new(vec![]), 2);
        let a = scheduler.next_assignment_for_batch(1, &|| false).unwrap();
        let _b = scheduler.next_assignment_for_batch(1, &|| false).unwrap();
        let _c = scheduler.next_assignment_for_batch(2, &|| false).unwrap();
        assert_eq!(
            scheduler.counts(),
            EpisodeCounts {
                in_flight: 3,
                reassigned: 0
            }
        );
        scheduler.worker_lost(1);
        // Worker 2 gets the lost worker's two episodes back before a new one.
        let again = scheduler.next_assignment_for_batch(2, &|| false).unwrap();
        assert_eq!(again.episode, a.episode);
        let _ = scheduler.next_assignment_for_batch(2, &|| false).unwrap();
        assert_eq!(
            scheduler.counts(),
            EpisodeCounts {
                in_flight: 3,
                reassigned: 2
            }
        );
        for e in [0, 1] {
            let assignment = EpisodeAssignment {
                episode: e,
                ..again.clone()
            };
            assert_eq!(
                scheduler.submit(&assignment, trajectory()),
                Submission::Accepted
            );
        }
        // The batch is complete: nothing is in flight for it any more.
        assert_eq!(scheduler.counts().in_flight, 0);
        assert_eq!(scheduler.counts().reassigned, 2);
    }
}
