//! Gaussian MLP policy: observation -> 32 tanh -> 32 tanh -> mean, with a learned
//! state-independent log standard deviation (the new-policy baseline of Hybrid
//! Control's continuous actions). Parameters: the MLP's, then `dim` log-stds.

use super::dense::Dense;
use super::{Cache, Distribution, EpisodeBatch, PolicyNetwork};

#[derive(Clone, Debug)]
pub struct GaussianMlp {
    net: Dense,
    dim: usize,
    initial_log_std: f64,
}

impl GaussianMlp {
    pub fn new(obs_dim: usize, hidden: &[usize], dim: usize, initial_log_std: f64) -> Self {
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(dim);
        GaussianMlp {
            net: Dense::new(&sizes),
            dim,
            initial_log_std,
        }
    }

    fn split<'a>(&self, params: &'a [f64]) -> (&'a [f64], &'a [f64]) {
        params.split_at(self.net.parameter_count())
    }
}

impl PolicyNetwork for GaussianMlp {
    fn parameter_count(&self) -> usize {
        self.net.parameter_count() + self.dim
    }

    fn distribution(&self) -> Distribution {
        Distribution::DiagGaussian { dim: self.dim }
    }

    fn forward(&self, params: &[f64], batch: &EpisodeBatch) -> (Vec<f64>, Cache) {
        let (net_params, log_std) = self.split(params);
        let steps = batch.steps();
        let acts = self.net.forward(net_params, &batch.observations, steps);
        let means = acts.last().unwrap();
        let mut out = Vec::with_capacity(steps * 2 * self.dim);
        for t in 0..steps {
            out.extend_from_slice(&means[t * self.dim..(t + 1) * self.dim]);
            out.extend_from_slice(log_std);
        }
        (out, acts)
    }

    fn jvp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        direction: &[f64],
    ) -> Vec<f64> {
        let (net_params, _) = self.split(params);
        let (d_net, d_log_std) = self.split(direction);
        let steps = batch.steps();
        let d_mean = self
            .net
            .jvp(net_params, &batch.observations, steps, cache, d_net, None);
        let mut out = Vec::with_capacity(steps * 2 * self.dim);
        for t in 0..steps {
            out.extend_from_slice(&d_mean[t * self.dim..(t + 1) * self.dim]);
            out.extend_from_slice(d_log_std);
        }
        out
    }

    fn vjp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        output_grad: &[f64],
    ) -> Vec<f64> {
        let (net_params, _) = self.split(params);
        let steps = batch.steps();
        let d = self.dim;
        let mut g_mean = Vec::with_capacity(steps * d);
        let mut grad = vec![0.0; self.parameter_count()];
        let n = self.net.parameter_count();
        for t in 0..steps {
            let row = &output_grad[t * 2 * d..(t + 1) * 2 * d];
            g_mean.extend_from_slice(&row[..d]);
            for (g, &v) in grad[n..].iter_mut().zip(&row[d..]) {
                *g += v;
            }
        }
        self.net.vjp(
            net_params,
            &batch.observations,
            steps,
            cache,
            &g_mean,
            &mut grad[..n],
        );
        grad
    }

    fn initial_parameters(&self, seed: u64) -> Vec<f64> {
        let mut p = self.net.initial_parameters(seed);
        p.extend(std::iter::repeat_n(self.initial_log_std, self.dim));
        p
    }

    fn acting_parameters(&self, params: &[f64]) -> Vec<f64> {
        let (net_params, log_std) = self.split(params);
        let mut acting = self.net.acting_parameters(net_params);
        acting.extend_from_slice(log_std);
        acting
    }

    fn step(&self, acting: &[f64], _memory: &mut Vec<f64>, obs: &[f64]) -> Vec<f64> {
        let (net_acting, log_std) = self.split(acting);
        let mut out = self.net.forward_one(net_acting, obs);
        out.extend_from_slice(log_std);
        out
    }
}
