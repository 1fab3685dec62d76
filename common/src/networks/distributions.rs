//! The action distributions a policy network parameterises, with what TRPO needs of
//! each: log-likelihood and its gradient, KL divergence, entropy, and the Fisher
//! matrix in the distribution's own parameters (for the Fisher-vector product).

use crate::math::{PI, exp_fast, ln};
use crate::seed::{self, SimRng};

/// A distribution family and its size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Distribution {
    /// Softmax over `n` logits.
    Categorical { n: usize },
    /// Independent normals: parameters are `dim` means then `dim` log standard deviations.
    DiagGaussian { dim: usize },
}

/// An action as a distribution sees it.
#[derive(Clone, Copy, Debug)]
pub enum ActionRef<'a> {
    Discrete(usize),
    Continuous(&'a [f64]),
}

/// Softmax probabilities of `logits` (max-shifted, so no overflow).
pub fn softmax(logits: &[f64], out: &mut [f64]) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sum = 0.0;
    for (o, &l) in out.iter_mut().zip(logits) {
        *o = exp_fast(l - max);
        sum += *o;
    }
    out.iter_mut().for_each(|o| *o /= sum);
}

fn log_softmax_at(logits: &[f64], a: usize) -> f64 {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = logits.iter().map(|&l| exp_fast(l - max)).sum();
    logits[a] - max - ln(sum)
}

impl Distribution {
    /// Parameters per step.
    pub fn parameter_count(&self) -> usize {
        match *self {
            Distribution::Categorical { n } => n,
            Distribution::DiagGaussian { dim } => 2 * dim,
        }
    }

    pub fn log_prob(&self, p: &[f64], action: ActionRef) -> f64 {
        match (*self, action) {
            (Distribution::Categorical { .. }, ActionRef::Discrete(a)) => log_softmax_at(p, a),
            (Distribution::DiagGaussian { dim }, ActionRef::Continuous(x)) => {
                let (mean, log_std) = p.split_at(dim);
                (0..dim)
                    .map(|i| {
                        let z = (x[i] - mean[i]) * exp_fast(-log_std[i]);
                        -0.5 * z * z - log_std[i] - 0.5 * ln(2.0 * PI)
                    })
                    .sum()
            }
            _ => panic!("action kind does not match the distribution"),
        }
    }

    /// d log_prob / d p, written into `out`.
    pub fn log_prob_grad(&self, p: &[f64], action: ActionRef, out: &mut [f64]) {
        match (*self, action) {
            (Distribution::Categorical { .. }, ActionRef::Discrete(a)) => {
                softmax(p, out);
                out.iter_mut().for_each(|o| *o = -*o);
                out[a] += 1.0;
            }
            (Distribution::DiagGaussian { dim }, ActionRef::Continuous(x)) => {
                let (mean, log_std) = p.split_at(dim);
                for i in 0..dim {
                    let inv = exp_fast(-log_std[i]);
                    let z = (x[i] - mean[i]) * inv;
                    out[i] = z * inv;
                    out[dim + i] = z * z - 1.0;
                }
            }
            _ => panic!("action kind does not match the distribution"),
        }
    }

    /// KL(old || new).
    pub fn kl(&self, old: &[f64], new: &[f64]) -> f64 {
        match *self {
            Distribution::Categorical { n } => {
                let mut po = vec![0.0; n];
                softmax(old, &mut po);
                let (mo, mn) = (max(old), max(new));
                let (lo, ln_) = (log_sum_exp(old, mo), log_sum_exp(new, mn));
                (0..n)
                    .map(|i| po[i] * ((old[i] - lo) - (new[i] - ln_)))
                    .sum()
            }
            Distribution::DiagGaussian { dim } => (0..dim)
                .map(|i| {
                    let (mo, so, mn, sn) = (old[i], old[dim + i], new[i], new[dim + i]);
                    let var_ratio = exp_fast(2.0 * (so - sn));
                    let d = (mo - mn) * exp_fast(-sn);
                    sn - so + 0.5 * (var_ratio + d * d) - 0.5
                })
                .sum(),
        }
    }

    /// d KL(old || new) / d new, written into `out`.
    pub fn kl_grad_new(&self, old: &[f64], new: &[f64], out: &mut [f64]) {
        match *self {
            Distribution::Categorical { n } => {
                let mut po = vec![0.0; n];
                softmax(old, &mut po);
                softmax(new, out);
                out.iter_mut().zip(&po).for_each(|(o, p)| *o -= p);
            }
            Distribution::DiagGaussian { dim } => {
                for i in 0..dim {
                    let (mo, so, mn, sn) = (old[i], old[dim + i], new[i], new[dim + i]);
                    let inv_var = exp_fast(-2.0 * sn);
                    out[i] = (mn - mo) * inv_var;
                    out[dim + i] = 1.0 - (exp_fast(2.0 * so) + (mo - mn) * (mo - mn)) * inv_var;
                }
            }
        }
    }

    /// What F, the Fisher matrix of the distribution at `p` in its own parameters
    /// (the Hessian of KL(p || .) at p), needs of `p`, written into `out` (as long as
    /// `p`): the probabilities (categorical) or 1/sigma^2 and 2 (Gaussian). Made once
    /// per TRPO update, since every Fisher-vector product is at theta_old.
    pub fn fisher_metric(&self, p: &[f64], out: &mut [f64]) {
        match *self {
            Distribution::Categorical { .. } => softmax(p, out),
            Distribution::DiagGaussian { dim } => {
                for i in 0..dim {
                    out[i] = exp_fast(-2.0 * p[dim + i]);
                    out[dim + i] = 2.0;
                }
            }
        }
    }

    /// F u, with F given by its `fisher_metric` `m`: diag(pi) u - pi (pi . u)
    /// (categorical), or u scaled by the metric (Gaussian).
    pub fn apply_fisher(&self, m: &[f64], u: &[f64], out: &mut [f64]) {
        match *self {
            Distribution::Categorical { .. } => {
                let pu: f64 = m.iter().zip(u).map(|(a, b)| a * b).sum();
                for ((o, &mi), &ui) in out.iter_mut().zip(m).zip(u) {
                    *o = mi * (ui - pu);
                }
            }
            Distribution::DiagGaussian { .. } => {
                for ((o, &mi), &ui) in out.iter_mut().zip(m).zip(u) {
                    *o = ui * mi;
                }
            }
        }
    }

    pub fn entropy(&self, p: &[f64]) -> f64 {
        match *self {
            Distribution::Categorical { n } => {
                let m = max(p);
                let lse = log_sum_exp(p, m);
                let mut probs = vec![0.0; n];
                softmax(p, &mut probs);
                -(0..n).map(|i| probs[i] * (p[i] - lse)).sum::<f64>()
            }
            Distribution::DiagGaussian { dim } => (0..dim)
                .map(|i| p[dim + i] + 0.5 * ln(2.0 * PI * std::f64::consts::E))
                .sum(),
        }
    }

    /// A categorical draw by inverting the cumulative probabilities.
    pub fn sample_discrete(&self, p: &[f64], rng: &mut SimRng) -> usize {
        let mut probs = vec![0.0; p.len()];
        softmax(p, &mut probs);
        let u = seed::uniform(rng, 0.0, 1.0);
        let mut acc = 0.0;
        for (i, &q) in probs.iter().enumerate() {
            acc += q;
            if u < acc {
                return i;
            }
        }
        probs.len() - 1
    }

    /// A Gaussian draw.
    pub fn sample_continuous(&self, p: &[f64], rng: &mut SimRng) -> Vec<f64> {
        let dim = p.len() / 2;
        (0..dim)
            .map(|i| p[i] + exp_fast(p[dim + i]) * seed::standard_normal(rng))
            .collect()
    }
}

fn max(x: &[f64]) -> f64 {
    x.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

fn log_sum_exp(x: &[f64], m: f64) -> f64 {
    m + ln(x.iter().map(|&v| exp_fast(v - m)).sum::<f64>())
}
