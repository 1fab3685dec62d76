//! Observation scaling in front of a network: rllab's `normalize_obs` idea with fixed
//! scales, taken from the domain's box bounds instead of running statistics.
//!
//! Each dimension is mapped affinely from `[low, high]` to `[-1, 1]` before the first
//! layer, so a wide observation (Hybrid Control's error reaches ~13) does not saturate
//! the tanh units at initialisation. Fixed scales keep a rollout a pure function of
//! (weights, seed): nothing is learned from the data, so no worker can drift from
//! another. The scaling is part of the policy: it is stored in the policy file
//! ([`NetworkParameters`](crate::policies::network::NetworkParameters)) and every
//! worker builds the same [`ScaledInput`] network from the run's config.

use serde::{Deserialize, Serialize};

use super::{Cache, Distribution, EpisodeBatch, PolicyNetwork};

/// `x' = (x - offset) * scale`, per observation dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputScaling {
    pub offset: Vec<f64>,
    pub scale: Vec<f64>,
}

impl InputScaling {
    /// The map of the box `[low, high]` onto `[-1, 1]`; a dimension whose width is
    /// zero or not finite passes through unchanged.
    pub fn from_bounds(low: &[f64], high: &[f64]) -> InputScaling {
        let (offset, scale) = low
            .iter()
            .zip(high)
            .map(|(&lo, &hi)| {
                let width = hi - lo;
                if width.is_finite() && width > 0.0 {
                    (0.5 * (lo + hi), 2.0 / width)
                } else {
                    (0.0, 1.0)
                }
            })
            .unzip();
        InputScaling { offset, scale }
    }

    /// Checks the scaling fits `obs_dim` observations and is finite (a policy file's
    /// scaling is untrusted input).
    pub fn check(&self, obs_dim: usize) -> Result<(), String> {
        if self.offset.len() != obs_dim || self.scale.len() != obs_dim {
            return Err(format!(
                "input scaling has {} offsets and {} scales for {obs_dim} observation dimensions",
                self.offset.len(),
                self.scale.len()
            ));
        }
        let usable = |x: &f64| x.is_finite() && x.abs() <= crate::policies::MAX_PARAMETER;
        if !self.offset.iter().all(usable) || !self.scale.iter().all(usable) {
            return Err(format!(
                "input scaling must be finite and at most {:e} in magnitude",
                crate::policies::MAX_PARAMETER
            ));
        }
        Ok(())
    }

    /// Scales observation rows (`offset.len()` values each) in place.
    fn apply(&self, observations: &mut [f64]) {
        let dim = self.offset.len().max(1);
        for row in observations.chunks_exact_mut(dim) {
            for ((x, &o), &s) in row.iter_mut().zip(&self.offset).zip(&self.scale) {
                *x = (*x - o) * s;
            }
        }
    }
}

/// A network whose observations are scaled first. It has no parameters of its own:
/// the inner network's parameters, gradients and Fisher products are its own.
pub struct ScaledInput {
    inner: Box<dyn PolicyNetwork>,
    scaling: InputScaling,
}

impl ScaledInput {
    pub fn new(inner: Box<dyn PolicyNetwork>, scaling: InputScaling) -> Self {
        ScaledInput { inner, scaling }
    }

    fn scaled(&self, batch: &EpisodeBatch) -> EpisodeBatch {
        let mut scaled = batch.clone();
        self.scaling.apply(&mut scaled.observations);
        scaled
    }
}

impl PolicyNetwork for ScaledInput {
    fn parameter_count(&self) -> usize {
        self.inner.parameter_count()
    }

    fn distribution(&self) -> Distribution {
        self.inner.distribution()
    }

    fn forward(&self, params: &[f64], batch: &EpisodeBatch) -> (Vec<f64>, Cache) {
        self.inner.forward(params, &self.scaled(batch))
    }

    fn jvp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        direction: &[f64],
    ) -> Vec<f64> {
        self.inner
            .jvp(params, &self.scaled(batch), cache, direction)
    }

    fn vjp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        output_grad: &[f64],
    ) -> Vec<f64> {
        self.inner
            .vjp(params, &self.scaled(batch), cache, output_grad)
    }

    fn initial_parameters(&self, seed: u64) -> Vec<f64> {
        self.inner.initial_parameters(seed)
    }

    fn is_recurrent(&self) -> bool {
        self.inner.is_recurrent()
    }

    fn acting_parameters(&self, params: &[f64]) -> Vec<f64> {
        self.inner.acting_parameters(params)
    }

    fn initial_memory(&self, acting: &[f64]) -> Vec<f64> {
        self.inner.initial_memory(acting)
    }

    fn step(&self, acting: &[f64], memory: &mut Vec<f64>, obs: &[f64]) -> Vec<f64> {
        let mut scaled = obs.to_vec();
        self.scaling.apply(&mut scaled);
        self.inner.step(acting, memory, &scaled)
    }

    fn record_action(&self, memory: &mut [f64], action: usize) {
        self.inner.record_action(memory, action)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::networks::categorical_mlp::CategoricalMlp;

    #[test]
    fn bounds_map_to_the_unit_box_and_degenerate_dimensions_pass_through() {
        let s = InputScaling::from_bounds(&[-2.0, 0.0, 1.0], &[6.0, f64::INFINITY, 1.0]);
        let mut rows = vec![-2.0, 5.0, 3.0, 6.0, -1.0, 1.0];
        s.apply(&mut rows);
        assert_eq!(rows, vec![-1.0, 5.0, 3.0, 1.0, -1.0, 1.0]);
        assert!(s.check(3).is_ok());
        assert!(s.check(2).unwrap_err().contains("3 offsets"));
        let bad = InputScaling {
            offset: vec![0.0],
            scale: vec![f64::NAN],
        };
        assert!(bad.check(1).unwrap_err().contains("finite"));
    }

    #[test]
    fn a_scaled_network_is_the_inner_one_on_scaled_observations() {
        let scaling = InputScaling::from_bounds(&[-10.0, 0.0], &[10.0, 4.0]);
        let inner = CategoricalMlp::new(2, &[8], 3);
        let params = inner.initial_parameters(7);
        let batch = EpisodeBatch {
            obs_dim: 2,
            observations: vec![9.0, 1.0, -3.0, 4.0],
            discrete_actions: vec![0, 2],
            continuous_actions: vec![],
            episode_starts: vec![0],
        };
        let net = ScaledInput::new(Box::new(inner.clone()), scaling.clone());
        let mut by_hand = batch.clone();
        scaling.apply(&mut by_hand.observations);
        let (out, cache) = net.forward(&params, &batch);
        let (expected, expected_cache) = inner.forward(&params, &by_hand);
        assert_eq!(out, expected);
        let direction: Vec<f64> = (0..params.len())
            .map(|i| crate::math::sin(i as f64))
            .collect();
        assert_eq!(
            net.jvp(&params, &batch, &cache, &direction),
            inner.jvp(&params, &by_hand, &expected_cache, &direction)
        );
        let grad: Vec<f64> = (0..out.len()).map(|i| i as f64 - 2.0).collect();
        assert_eq!(
            net.vjp(&params, &batch, &cache, &grad),
            inner.vjp(&params, &by_hand, &expected_cache, &grad)
        );
        // A rollout step sees the same scaled observation as the batch.
        let acting = net.acting_parameters(&params);
        let step = net.step(&acting, &mut Vec::new(), &batch.observations[2..4]);
        assert_eq!(step, expected[3..6].to_vec());
        // And the scaling changes what the network sees.
        assert_ne!(out, inner.forward(&params, &batch).0);
    }
}

#[cfg(test)]
mod policy_file_tests {
    use super::InputScaling;
    use crate::domains::ActionSpace;
    use crate::policies::file::{PolicyFile, PolicyParameters};
    use crate::policies::network::{Architecture, NetworkParameters};

    fn file(scaling: InputScaling) -> Vec<u8> {
        let architecture = Architecture::CategoricalMlp {
            obs_dim: 2,
            hidden: vec![4],
            choices: 3,
        };
        let parameters = architecture.initial_parameters(1, 0.0);
        PolicyFile::new(
            "scaled",
            2,
            ActionSpace::Discrete { n: 3 },
            PolicyParameters::Trpo(NetworkParameters {
                architecture,
                input_scaling: Some(scaling),
                parameters,
            }),
        )
        .to_bytes()
    }

    #[test]
    fn a_policy_file_keeps_its_scaling_and_refuses_one_that_does_not_fit() {
        let good = InputScaling::from_bounds(&[-10.0, 0.0], &[10.0, 4.0]);
        let origin = std::path::Path::new("scaled.policy.json");
        let read = PolicyFile::from_bytes(&file(good.clone()), origin).unwrap();
        match read.policy {
            PolicyParameters::Trpo(p) => assert_eq!(p.input_scaling, Some(good)),
            other => panic!("read back as {}", other.kind()),
        }
        let short = InputScaling {
            offset: vec![0.0],
            scale: vec![1.0],
        };
        let e = PolicyFile::from_bytes(&file(short), origin)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("scaled.policy.json") && e.contains("1 offsets"),
            "{e}"
        );
        let infinite = InputScaling {
            offset: vec![0.0, 0.0],
            scale: vec![1.0, 1e300],
        };
        let e = PolicyFile::from_bytes(&file(infinite), origin)
            .unwrap_err()
            .to_string();
        assert!(e.contains("input scaling must be finite"), "{e}");
    }
}
