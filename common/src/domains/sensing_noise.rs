//! Sensing noise: wraps any domain and corrupts what the policy observes.
//!
//! With probability `probability` per observation, `gaussian` adds N(0, std^2) per
//! dimension, `uniform` adds U(-std, std), and `dropout` repeats the previous
//! observation (the first observation of an episode is never dropped: there is
//! nothing to repeat). Rewards and dynamics keep using the true state. The noise is
//! drawn from a stream derived from the episode seed, so it is reproducible.

use serde::{Deserialize, Serialize};

use super::{Action, ActionSpace, Domain, ObservationBounds, StepOutcome, ValueRanges};
use crate::seed::{self, SimRng, stream};
use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    Gaussian,
    Uniform,
    Dropout,
}

/// A scalar for every dimension, or one value per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum NoiseStd {
    Scalar(f64),
    PerDimension(Vec<f64>),
}

impl NoiseStd {
    fn get(&self, dim: usize) -> f64 {
        match self {
            NoiseStd::Scalar(s) => *s,
            NoiseStd::PerDimension(v) => v[dim],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    pub kind: NoiseKind,
    pub probability: f64,
    #[serde(default = "zero_std")]
    pub std: NoiseStd,
}

fn zero_std() -> NoiseStd {
    NoiseStd::Scalar(0.0)
}

impl NoiseConfig {
    pub fn validate(&self, key: &str, obs_dim: usize) -> Result<()> {
        super::check::probability(key, "probability", self.probability)?;
        let values = match &self.std {
            NoiseStd::Scalar(s) => vec![*s],
            NoiseStd::PerDimension(v) => {
                if v.len() != obs_dim {
                    return Err(Error::invalid(
                        format!("{key}.std"),
                        format!(
                            "has {} values, but the observation has {obs_dim} dimensions",
                            v.len()
                        ),
                    ));
                }
                v.clone()
            }
        };
        for (i, s) in values.iter().enumerate() {
            super::check::non_negative(key, &format!("std[{i}]"), *s)?;
        }
        Ok(())
    }
}

/// A domain whose observations are corrupted by sensing noise.
#[derive(Clone)]
pub struct SensingNoise {
    inner: Box<dyn Domain>,
    cfg: NoiseConfig,
    rng: SimRng,
    observation: Vec<f64>,
}

impl SensingNoise {
    pub fn new(inner: Box<dyn Domain>, cfg: NoiseConfig) -> Self {
        let observation = inner.observation().to_vec();
        SensingNoise {
            inner,
            cfg,
            rng: seed::rng(0),
            observation,
        }
    }

    /// Replaces the observation by a corrupted copy of the inner (true) one.
    fn observe(&mut self, first: bool) {
        let truth = self.inner.observation();
        let corrupt = seed::uniform(&mut self.rng, 0.0, 1.0) < self.cfg.probability;
        if !corrupt {
            self.observation.copy_from_slice(truth);
            return;
        }
        match self.cfg.kind {
            NoiseKind::Dropout if first => self.observation.copy_from_slice(truth),
            NoiseKind::Dropout => {}
            NoiseKind::Gaussian => {
                for (d, (o, t)) in self.observation.iter_mut().zip(truth).enumerate() {
                    *o = t + self.cfg.std.get(d) * seed::standard_normal(&mut self.rng);
                }
            }
            NoiseKind::Uniform => {
                for (d, (o, t)) in self.observation.iter_mut().zip(truth).enumerate() {
                    let s = self.cfg.std.get(d);
                    *o = t + seed::uniform(&mut self.rng, -s, s);
                }
            }
        }
    }
}

impl Domain for SensingNoise {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }

    fn horizon(&self) -> usize {
        self.inner.horizon()
    }

    fn observation_bounds(&self) -> ObservationBounds {
        self.inner.observation_bounds()
    }

    fn value_ranges(&self) -> ValueRanges {
        let mut ranges = self.inner.value_ranges();
        for d in 0..ranges.observation_low.len() {
            // `standard_normal` draws from 1 - u >= 2^-53, so |z| <= sqrt(106 ln 2) < 8.6.
            let margin = match self.cfg.kind {
                NoiseKind::Gaussian => 8.6 * self.cfg.std.get(d),
                NoiseKind::Uniform => self.cfg.std.get(d),
                NoiseKind::Dropout => 0.0,
            };
            ranges.observation_low[d] -= margin;
            ranges.observation_high[d] += margin;
        }
        ranges
    }

    fn reset(&mut self, seed: u64) -> &[f64] {
        self.inner.reset(seed);
        self.rng = seed::rng(seed::derive(seed, &[stream::NOISE]));
        self.observe(true);
        &self.observation
    }

    fn reset_anywhere(&mut self, seed: u64) -> &[f64] {
        self.inner.reset_anywhere(seed);
        self.rng = seed::rng(seed::derive(seed, &[stream::NOISE]));
        self.observe(true);
        &self.observation
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        let outcome = self.inner.step(action)?;
        self.observe(false);
        Ok(outcome)
    }

    fn observation(&self) -> &[f64] {
        &self.observation
    }

    fn state(&self) -> &[f64] {
        self.inner.state()
    }

    fn elapsed(&self) -> usize {
        self.inner.elapsed()
    }

    fn succeeded(&self) -> bool {
        self.inner.succeeded()
    }

    fn region(&self) -> usize {
        self.inner.region()
    }

    fn region_count(&self) -> usize {
        self.inner.region_count()
    }

    fn offered_actions(&self) -> &[Action] {
        self.inner.offered_actions()
    }

    fn offered_policies(&self) -> &[String] {
        self.inner.offered_policies()
    }

    fn measure_names(&self) -> &[String] {
        self.inner.measure_names()
    }

    fn measures(&self) -> &[f64] {
        self.inner.measures()
    }

    fn box_clone(&self) -> Box<dyn Domain> {
        Box::new(self.clone())
    }
}
