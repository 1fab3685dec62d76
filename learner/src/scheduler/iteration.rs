//! One iteration's bookkeeping for the episode scheduler: the episodes out with
//! workers and their deadlines, the results back, the complete prefix of results
//! that becomes the batch, and the estimate of how many more episodes the batch may
//! need (which limits what remote workers are handed).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use metapolicy_common::rollout::Trajectory;

use super::WorkerId;

/// New episodes a remote worker may get beyond the batch's estimated need: a
/// quarter more, and these, so the batch's tail does not wait on its last few.
const SPARE_EPISODES: u64 = 8;

/// An episode out with a worker.
pub(super) struct InFlight {
    pub(super) worker: WorkerId,
    pub(super) deadline: Instant,
}

/// One iteration's episodes: those out with workers, the results back, and the
/// complete prefix of them that is the batch once it holds enough steps.
#[derive(Default)]
pub(super) struct Iteration {
    pub(super) iteration: u64,
    pub(super) version: u64,
    pub(super) params: Arc<Vec<f64>>,
    pub(super) batch_size: usize,
    pub(super) next_episode: u64,
    pub(super) in_flight: BTreeMap<u64, InFlight>,
    /// No deadline in `in_flight` is earlier (a lower bound: each scan makes it the
    /// minimum, each hand-out may lower it): until it passes nothing can be overdue,
    /// so handing out an episode does not scan the episodes in flight (thousands,
    /// with a thousand workers).
    pub(super) earliest_deadline: Option<Instant>,
    pub(super) results: BTreeMap<u64, Trajectory>,
    /// Episodes 0..prefix_len are all in `results`, with `prefix_steps` steps.
    pub(super) prefix_len: u64,
    pub(super) prefix_steps: usize,
    /// Steps of every result in `results` (for the mean episode length).
    pub(super) result_steps: usize,
    pub(super) complete: bool,
}

impl Iteration {
    /// The lowest episode whose holder timed out or was lost, if any.
    pub(super) fn overdue(&mut self, now: Instant) -> Option<u64> {
        if self.earliest_deadline.is_none_or(|earliest| now < earliest) {
            return None;
        }
        self.earliest_deadline = self.in_flight.values().map(|f| f.deadline).min();
        self.in_flight
            .iter()
            .find(|(_, f)| f.deadline <= now)
            .map(|(&e, _)| e)
    }

    /// Records that `episode` is out with `worker` until `deadline`.
    pub(super) fn hand_out(&mut self, episode: u64, worker: WorkerId, deadline: Instant) {
        self.in_flight
            .insert(episode, InFlight { worker, deadline });
        self.earliest_deadline = Some(self.earliest_deadline.map_or(deadline, |e| e.min(deadline)));
    }

    /// Takes in the result of `episode` and extends the contiguous prefix of results;
    /// the batch is complete once that prefix holds `batch_size` steps.
    pub(super) fn record(&mut self, episode: u64, trajectory: Trajectory) {
        self.in_flight.remove(&episode);
        self.result_steps += trajectory.len();
        self.results.insert(episode, trajectory);
        while self.prefix_steps < self.batch_size {
            let Some(t) = self.results.get(&self.prefix_len) else {
                break;
            };
            self.prefix_steps += t.len();
            self.prefix_len += 1;
        }
        self.complete = self.prefix_steps >= self.batch_size;
    }

    /// The mean steps of this iteration's results so far, if any are in.
    pub(super) fn mean_steps(&self) -> Option<f64> {
        (!self.results.is_empty()).then(|| self.result_steps as f64 / self.results.len() as f64)
    }

    /// Whether a new episode may go to a remote worker: the batch is incomplete and
    /// the episodes handed out beyond the complete prefix (in flight or back) are
    /// fewer than the steps still missing need at the mean episode length (this
    /// iteration's, else `last_mean_steps`), plus a quarter and [`SPARE_EPISODES`].
    /// Without a mean there is no limit.
    pub(super) fn room_for_new(&self, last_mean_steps: Option<f64>) -> bool {
        if self.complete {
            return false;
        }
        let mean_steps = self.mean_steps().or(last_mean_steps);
        let Some(mean) = mean_steps.filter(|m| *m >= 1.0) else {
            return true;
        };
        let missing = self.batch_size.saturating_sub(self.prefix_steps) as f64;
        let needed = (missing / mean).ceil() as u64;
        // Saturating: only a result of an episode never handed out (which the service
        // refuses) could take the prefix past it.
        let beyond_prefix = self.next_episode.saturating_sub(self.prefix_len);
        beyond_prefix < needed + needed / 4 + SPARE_EPISODES
    }
}
