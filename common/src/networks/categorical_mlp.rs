//! Categorical MLP policy: observation -> 32 tanh -> 32 tanh -> softmax over k
//! choices (the paper's fully observed meta-policy, and the new-policy baseline over
//! the car's 9 actions).

use super::dense::Dense;
use super::{Cache, Distribution, EpisodeBatch, PolicyNetwork};

#[derive(Clone, Debug)]
pub struct CategoricalMlp {
    net: Dense,
    choices: usize,
}

impl CategoricalMlp {
    pub fn new(obs_dim: usize, hidden: &[usize], choices: usize) -> Self {
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(choices);
        CategoricalMlp {
            net: Dense::new(&sizes),
            choices,
        }
    }
}

impl PolicyNetwork for CategoricalMlp {
    fn parameter_count(&self) -> usize {
        self.net.parameter_count()
    }

    fn distribution(&self) -> Distribution {
        Distribution::Categorical { n: self.choices }
    }

    fn forward(&self, params: &[f64], batch: &EpisodeBatch) -> (Vec<f64>, Cache) {
        let acts = self.net.forward(params, &batch.observations, batch.steps());
        (acts.last().unwrap().clone(), acts)
    }

    fn jvp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        direction: &[f64],
    ) -> Vec<f64> {
        self.net.jvp(
            params,
            &batch.observations,
            batch.steps(),
            cache,
            direction,
            None,
        )
    }

    fn vjp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        output_grad: &[f64],
    ) -> Vec<f64> {
        let mut grad = vec![0.0; self.parameter_count()];
        self.net.vjp(
            params,
            &batch.observations,
            batch.steps(),
            cache,
            output_grad,
            &mut grad,
        );
        grad
    }

    fn initial_parameters(&self, seed: u64) -> Vec<f64> {
        self.net.initial_parameters(seed)
    }

    fn acting_parameters(&self, params: &[f64]) -> Vec<f64> {
        self.net.acting_parameters(params)
    }

    fn step(&self, acting: &[f64], _memory: &mut Vec<f64>, obs: &[f64]) -> Vec<f64> {
        self.net.forward_one(acting, obs)
    }
}
