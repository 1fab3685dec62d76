//! The machine's speed in a fixed unit, so that reports made on a fast day and on a
//! slow one compare (this 2-core machine has run the same binary 1.13-1.34x slower
//! from one day to the next). The probe is one TRPO update of the meta-policy's MLP
//! (2 x 32 tanh) and one of its GRU (32) on the same synthetic batch of 4,000 steps,
//! on every core: the work that dominates a report's training. `learner report`
//! reads it at its start and its end and writes both into report.json beside its
//! wall time, and the wall time in probe units; the TRPO update bench runs the same
//! batch.

use std::time::Instant;

use metapolicy_common::networks::categorical_gru::CategoricalGru;
use metapolicy_common::networks::categorical_mlp::CategoricalMlp;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_common::seed;
use serde::{Deserialize, Serialize};

use crate::compute_pool::ComputePool;
use crate::error::{Error, Result};
use crate::trpo::{self, TrpoConfig};

/// Timed repeats of each update after one untimed; the reading is their median.
const REPEATS: usize = 9;

/// One reading of the probe: seconds per update, the median of [`REPEATS`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeReading {
    pub mlp_update_seconds: f64,
    pub gru_update_seconds: f64,
    pub threads: usize,
}

impl ProbeReading {
    /// The probe unit: one MLP update and one GRU update.
    pub fn seconds(&self) -> f64 {
        self.mlp_update_seconds + self.gru_update_seconds
    }
}

/// `episodes` x `length` steps of Car-SD-like observations (4 dimensions, uniform
/// in [-2, 2]), 2 choices and standard-normal advantages, from a fixed seed.
pub fn synthetic_batch(episodes: usize, length: usize) -> (EpisodeBatch, Vec<f64>) {
    let mut rng = seed::rng(1);
    let steps = episodes * length;
    let batch = EpisodeBatch {
        obs_dim: 4,
        observations: (0..steps * 4)
            .map(|_| seed::uniform(&mut rng, -2.0, 2.0))
            .collect(),
        discrete_actions: (0..steps)
            .map(|_| usize::from(seed::uniform(&mut rng, 0.0, 1.0) < 0.5))
            .collect(),
        continuous_actions: Vec::new(),
        episode_starts: (0..episodes).map(|e| e * length).collect(),
    };
    let advantages = (0..steps)
        .map(|_| seed::standard_normal(&mut rng))
        .collect();
    (batch, advantages)
}

/// Reads the probe on `threads` threads (about 1 s on this 2-core machine; one reading
/// swings by ~20% here, two of them at a report's ends less).
pub fn measure(threads: usize) -> Result<ProbeReading> {
    let pool = ComputePool::new(threads.max(1))
        .map_err(|e| Error::io("starting the speed probe's threads", e))?;
    let (batch, advantages) = synthetic_batch(40, 100);
    let time = |net: &dyn PolicyNetwork| {
        let params = net.initial_parameters(3);
        let mut seconds: Vec<f64> = (0..=REPEATS)
            .map(|_| {
                let mut p = params.clone();
                let started = Instant::now();
                let _ = trpo::update(
                    net,
                    &mut p,
                    &batch,
                    &advantages,
                    &TrpoConfig::default(),
                    &pool,
                    &|| false,
                );
                started.elapsed().as_secs_f64()
            })
            .skip(1)
            .collect();
        seconds.sort_by(f64::total_cmp);
        seconds[REPEATS / 2]
    };
    Ok(ProbeReading {
        mlp_update_seconds: time(&CategoricalMlp::new(4, &[32, 32], 2)),
        gru_update_seconds: time(&CategoricalGru::new(4, 32, 2)),
        threads: threads.max(1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reading_is_positive_on_the_threads_asked() {
        let r = measure(1).unwrap();
        assert!(
            r.mlp_update_seconds > 0.0 && r.gru_update_seconds > 0.0,
            "{r:?}"
        );
        assert_eq!(r.threads, 1);
    }

    #[test]
    fn the_batch_is_the_same_every_time() {
        let (a, adv_a) = synthetic_batch(3, 7);
        let (b, adv_b) = synthetic_batch(3, 7);
        assert_eq!(a.observations, b.observations);
        assert_eq!(adv_a, adv_b);
        assert_eq!(a.episode_starts, vec![0, 7, 14]);
    }
}
