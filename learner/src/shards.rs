//! A batch's fixed split into shards, the unit of work of the parallel TRPO update:
//! every mean over the batch is a sum per shard (on any thread) and the shards' sums
//! added in shard order. The split depends on the batch alone, never on the number
//! of threads, so neither do the update's bits.

use metapolicy_common::networks::EpisodeBatch;

/// Values per step of a batch's continuous actions (0 for discrete ones).
pub fn action_dim(batch: &EpisodeBatch) -> usize {
    batch.continuous_actions.len() / batch.steps().max(1)
}

/// Steps per shard (a recurrent network's shards end at the next episode end).
pub const SHARD_STEPS: usize = 128;

/// A batch cut into shards, each with its advantages, in batch order.
pub struct Shards {
    pub parts: Vec<(EpisodeBatch, Vec<f64>)>,
    /// Steps in the whole batch: every mean divides by this.
    pub steps: usize,
}

impl Shards {
    /// The fixed split of `batch`: runs of `SHARD_STEPS` steps, or for a recurrent
    /// network whole episodes gathered until a shard has at least that many.
    pub fn split(batch: &EpisodeBatch, advantages: &[f64], recurrent: bool) -> Shards {
        let steps = batch.steps();
        let mut cuts = vec![0];
        if recurrent {
            for ep in batch.episodes() {
                if ep.end - cuts.last().unwrap() >= SHARD_STEPS || ep.end == steps {
                    cuts.push(ep.end);
                }
            }
        } else {
            cuts.extend((SHARD_STEPS..steps).step_by(SHARD_STEPS));
            cuts.push(steps);
        }
        cuts.dedup();
        let parts = cuts
            .windows(2)
            .map(|w| (slice(batch, w[0]..w[1]), advantages[w[0]..w[1]].to_vec()))
            .collect();
        Shards { parts, steps }
    }

    /// Which shards the Fisher-vector products average over for `fraction` of the
    /// batch: round(fraction x shards), at least one, evenly spaced from the first.
    pub fn fisher_subset(&self, fraction: f64) -> Vec<usize> {
        let count = self.parts.len();
        if fraction >= 1.0 || count == 0 {
            return (0..count).collect();
        }
        let chosen = ((fraction * count as f64).round() as usize).clamp(1, count);
        (0..chosen).map(|i| i * count / chosen).collect()
    }

    /// The whole batch as one shard (for the per-batch formulas of `trpo`).
    pub fn whole(batch: &EpisodeBatch, advantages: &[f64]) -> Shards {
        Shards {
            parts: vec![(batch.clone(), advantages.to_vec())],
            steps: batch.steps(),
        }
    }
}

/// Steps `range` of `batch` as a batch of its own; an episode cut at the range's start
/// starts there (only a feed-forward network's batches are cut mid-episode).
fn slice(batch: &EpisodeBatch, range: std::ops::Range<usize>) -> EpisodeBatch {
    let (d, dim) = (batch.obs_dim, action_dim(batch));
    let mut episode_starts = vec![0];
    episode_starts.extend(
        batch
            .episode_starts
            .iter()
            .filter(|&&s| s > range.start && s < range.end)
            .map(|&s| s - range.start),
    );
    EpisodeBatch {
        obs_dim: d,
        observations: batch.observations[range.start * d..range.end * d].to_vec(),
        discrete_actions: batch
            .discrete_actions
            .get(range.clone())
            .map_or_else(Vec::new, <[usize]>::to_vec),
        continuous_actions: if batch.continuous_actions.is_empty() {
            Vec::new()
        } else {
            batch.continuous_actions[range.start * dim..range.end * dim].to_vec()
        },
        episode_starts,
    }
}
