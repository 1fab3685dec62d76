//! Episode assignment: the one scheduling path for every rollout worker, local or
//! remote.
//!
//! An iteration asks for a batch of at least `batch_size` steps of whole episodes.
//! Workers take episode indices 0, 1, 2, ... (each with the weights of the
//! iteration's version); the batch is the shortest prefix of episodes, *in index
//! order*, whose steps reach `batch_size`. Episodes finished beyond that prefix are
//! dropped. So the batch depends only on (weights, run seed, iteration), never on how
//! many workers ran, which one ran what, or in which order results arrived.

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex};

use common::rollout::Trajectory;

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
    /// Of another iteration or weight version: dropped.
    Stale,
    /// The episode was already in (a straggler's duplicate): the first result wins.
    Duplicate,
}

#[derive(Default)]
struct Iteration {
    iteration: u64,
    version: u64,
    params: Arc<Vec<f64>>,
    batch_size: usize,
    next_episode: u64,
    results: BTreeMap<u64, Trajectory>,
    complete: bool,
}

#[derive(Default)]
struct State {
    current: Option<Iteration>,
    closed: bool,
    /// Set when a worker could not simulate an episode: the batch will never come.
    failure: Option<String>,
}

/// Hands out episodes and assembles batches; shared by the learner and its workers.
#[derive(Default)]
pub struct EpisodeScheduler {
    state: Mutex<State>,
    changed: Condvar,
}

impl EpisodeScheduler {
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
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
        self.changed.notify_all();
    }

    /// The next episode to simulate; waits while there is none; `None` once closed.
    pub fn next_assignment(&self) -> Option<EpisodeAssignment> {
        let mut s = self.state.lock().expect("scheduler lock");
        loop {
            if s.closed {
                return None;
            }
            if let Some(it) = s.current.as_mut().filter(|it| !it.complete) {
                let episode = it.next_episode;
                it.next_episode += 1;
                return Some(EpisodeAssignment {
                    iteration: it.iteration,
                    version: it.version,
                    episode,
                    params: it.params.clone(),
                });
            }
            s = self.changed.wait(s).expect("scheduler lock");
        }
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
        it.results.insert(assignment.episode, trajectory);
        // Complete once the contiguous prefix 0..m holds batch_size steps.
        let mut steps = 0;
        for (i, (&e, t)) in it.results.iter().enumerate() {
            if e != i as u64 {
                break;
            }
            steps += t.len();
            if steps >= it.batch_size {
                it.complete = true;
                break;
            }
        }
        if it.complete {
            self.changed.notify_all();
        }
        Submission::Accepted
    }

    /// Reports that an episode could not be simulated (a bug or a bad experiment).
    pub fn fail(&self, message: String) {
        let mut s = self.state.lock().expect("scheduler lock");
        s.failure.get_or_insert(message);
        self.changed.notify_all();
    }

    /// Waits for the current iteration's batch and returns it in episode order.
    pub fn wait_for_batch(&self) -> Result<Vec<Trajectory>, String> {
        let mut s = self.state.lock().expect("scheduler lock");
        while !s.current.as_ref().is_some_and(|it| it.complete) {
            if let Some(f) = &s.failure {
                return Err(f.clone());
            }
            s = self.changed.wait(s).expect("scheduler lock");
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
        Ok(batch)
    }

    /// Stops every worker waiting for an assignment.
    pub fn close(&self) {
        let mut s = self.state.lock().expect("scheduler lock");
        s.closed = true;
        self.changed.notify_all();
    }
}
