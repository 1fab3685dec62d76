//! Watkins Q(lambda) with replacing traces over normalised RBF features: the trainer
//! of the `rbf-q` basis policies.
//!
//! Per episode (from an exploring start with probability `exploring_starts`, else from
//! the domain's own start):
//! ```text
//!   a  <- epsilon-greedy(Q(s, .))
//!   repeat: step -> r, s'
//!     delta = r + gamma max_a' Q(s', a') (no bootstrap on termination) - Q(s, a)  (TD error)
//!     e(k, a) <- phi_k(s) for the taken a, 0 for the other actions of k   (replacing trace)
//!     w      <- w + alpha_t delta e / |phi(s)|^2                           (normalised step)
//!     e      <- gamma lambda e if the next action is greedy, else 0        (Watkins cut)
//! ```
//! What the naive version lacked, and this one has (see the README's "rbf-q" notes):
//! normalised kernels (Q is an average of kernel values, so the updates are a
//! non-expansion and do not blow up), exploring starts (the goal is rarely found from
//! the fixed start), heading-aware wrapped kernels, step size and exploration that
//! decay over training, and an episode cap on training episodes.

use serde::{Deserialize, Serialize};

use super::rbf_q::{RbfFeatures, RbfQParameters, argmax, q_values};
use crate::domains::{Action, Domain};
use crate::seed::{self, stream};
use crate::{Error, Result};

/// The hyper-parameters of Q(lambda) training, with the defaults that make the Car-SD
/// and Car-Barrier basis policies competent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QLambdaConfig {
    /// Number of RBF kernels (the paper: 2000), centres uniform in the state bounds.
    pub kernels: usize,
    /// Kernel width per dimension, as a fraction of that dimension's range.
    pub width_fraction: Vec<f64>,
    /// Divide the features by their sum (a normalised RBF network).
    pub normalized: bool,
    /// Kernels further than this many widths from a state are ignored there.
    pub cutoff: f64,
    /// Training episodes.
    pub episodes: usize,
    /// Training episodes are cut after this many steps (then bootstrapped).
    pub max_episode_steps: usize,
    /// gamma.
    pub discount: f64,
    /// lambda (the paper: 0.4).
    pub lambda: f64,
    /// alpha at the first episode; decays linearly to `step_size_final`.
    pub step_size: f64,
    pub step_size_final: f64,
    /// epsilon at the first episode; decays linearly to `epsilon_final`.
    pub epsilon: f64,
    pub epsilon_final: f64,
    /// Share of episodes that start from a uniformly random state. Without them the
    /// goal is rarely found; with most episodes exploring, the policies become so
    /// general that each alone solves the split-dynamics task.
    pub exploring_starts: f64,
    pub seed: u64,
}

impl Default for QLambdaConfig {
    fn default() -> Self {
        QLambdaConfig {
            kernels: 2000,
            width_fraction: vec![0.06, 0.1, 0.25, 0.1],
            normalized: true,
            cutoff: 2.5,
            episodes: 30_000,
            max_episode_steps: 200,
            discount: 0.99,
            lambda: 0.4,
            step_size: 0.5,
            step_size_final: 0.05,
            epsilon: 0.2,
            epsilon_final: 0.02,
            exploring_starts: 0.3,
            seed: 0,
        }
    }
}

impl QLambdaConfig {
    pub fn validate(&self, key: &str) -> Result<()> {
        let bad = |name: &str, msg: String| Err(Error::invalid(format!("{key}.{name}"), msg));
        if !(1..=1_000_000).contains(&self.kernels) {
            return bad(
                "kernels",
                format!("must be between 1 and 1000000, got {}", self.kernels),
            );
        }
        if self.width_fraction.is_empty()
            || self
                .width_fraction
                .iter()
                .any(|w| !(w.is_finite() && *w > 0.0))
        {
            return bad(
                "width_fraction",
                format!("must be positive numbers, got {:?}", self.width_fraction),
            );
        }
        if !(self.cutoff.is_finite() && self.cutoff > 0.0) {
            return bad("cutoff", format!("must be positive, got {}", self.cutoff));
        }
        if self.max_episode_steps == 0 {
            return bad("max_episode_steps", "must be positive".into());
        }
        for (name, v) in [
            ("discount", self.discount),
            ("lambda", self.lambda),
            ("epsilon", self.epsilon),
            ("epsilon_final", self.epsilon_final),
            ("exploring_starts", self.exploring_starts),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, format!("must lie in [0, 1], got {v}"));
            }
        }
        for (name, v) in [
            ("step_size", self.step_size),
            ("step_size_final", self.step_size_final),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return bad(name, format!("must lie in (0, 1], got {v}"));
            }
        }
        Ok(())
    }
}

/// What training produced: the policy parameters and how training went.
#[derive(Clone, Debug)]
pub struct QLambdaOutcome {
    pub parameters: RbfQParameters,
    /// Share of training episodes that reached the goal, per tenth of training.
    pub success_by_tenth: Vec<f64>,
    pub steps: u64,
}

/// Sparse eligibility traces: dense storage, plus the list of kernels that hold any.
struct Traces {
    actions: usize,
    values: Vec<f64>,
    touched: Vec<u32>,
    is_touched: Vec<bool>,
}

impl Traces {
    fn new(kernels: usize, actions: usize) -> Self {
        Traces {
            actions,
            values: vec![0.0; kernels * actions],
            touched: Vec::new(),
            is_touched: vec![false; kernels],
        }
    }

    fn clear(&mut self) {
        for &k in &self.touched {
            let k = k as usize;
            self.values[k * self.actions..(k + 1) * self.actions]
                .iter_mut()
                .for_each(|v| *v = 0.0);
            self.is_touched[k] = false;
        }
        self.touched.clear();
    }

    /// e <- factor e, forgetting kernels whose traces have become negligible.
    fn decay(&mut self, factor: f64) {
        let (values, is_touched, actions) = (&mut self.values, &mut self.is_touched, self.actions);
        self.touched.retain(|&k| {
            let k = k as usize;
            let row = &mut values[k * actions..(k + 1) * actions];
            let mut keep = false;
            for v in row.iter_mut() {
                *v *= factor;
                keep |= *v > 1e-4;
            }
            if !keep {
                row.iter_mut().for_each(|v| *v = 0.0);
                is_touched[k] = false;
            }
            keep
        });
    }

    /// Replacing trace: e(k, a) = phi_k and e(k, b) = 0 for b != a.
    fn replace(&mut self, features: &[(u32, f64)], action: usize) {
        for &(k, phi) in features {
            let ku = k as usize;
            let row = &mut self.values[ku * self.actions..(ku + 1) * self.actions];
            row.iter_mut().for_each(|v| *v = 0.0);
            row[action] = phi;
            if !self.is_touched[ku] {
                self.is_touched[ku] = true;
                self.touched.push(k);
            }
        }
    }
}

fn linear(start: f64, end: f64, progress: f64) -> f64 {
    start + (end - start) * progress
}

/// Trains an `rbf-q` policy on `domain` (a discrete-action domain).
pub fn train(domain: &mut dyn Domain, cfg: &QLambdaConfig) -> Result<QLambdaOutcome> {
    train_until(domain, cfg, &|_| false)
}

/// [`train`], calling `stop` with the episodes done before each episode: when it
/// says so, training ends with `Error::Interrupted` (within one episode, a fraction
/// of a second).
pub fn train_until(
    domain: &mut dyn Domain,
    cfg: &QLambdaConfig,
    stop: &dyn Fn(usize) -> bool,
) -> Result<QLambdaOutcome> {
    cfg.validate("basis.q_lambda")?;
    let actions = domain.action_space().discrete_count().ok_or_else(|| {
        Error::invalid(
            "basis.kind",
            format!(
                "rbf-q needs a discrete-action domain; `{}` is continuous",
                domain.name()
            ),
        )
    })?;
    let bounds = domain.observation_bounds();
    let d = bounds.low.len();
    if cfg.width_fraction.len() != d {
        return Err(Error::invalid(
            "basis.q_lambda.width_fraction",
            format!(
                "has {} values, but `{}` observes {d} dimensions",
                cfg.width_fraction.len(),
                domain.name()
            ),
        ));
    }

    // Kernel centres uniform in the observation bounds (the paper's random placement).
    let mut rng = seed::rng(seed::derive(cfg.seed, &[stream::TRAINING]));
    let centres: Vec<Vec<f64>> = (0..cfg.kernels)
        .map(|_| {
            (0..d)
                .map(|j| seed::uniform(&mut rng, bounds.low[j], bounds.high[j]))
                .collect()
        })
        .collect();
    let widths: Vec<f64> = (0..d)
        .map(|j| cfg.width_fraction[j] * (bounds.high[j] - bounds.low[j]))
        .collect();
    let features = RbfFeatures::new(
        &centres,
        &widths,
        &bounds.angular,
        cfg.normalized,
        cfg.cutoff,
    );
    let mut weights = vec![0.0; cfg.kernels * actions];
    let mut traces = Traces::new(cfg.kernels, actions);

    let mut phi = Vec::with_capacity(128);
    let mut phi_next = Vec::with_capacity(128);
    let mut q = vec![0.0; actions];
    let mut successes_per_tenth = [0usize; 10];
    let mut episodes_per_tenth = [0usize; 10];
    let mut steps = 0u64;

    for episode in 0..cfg.episodes {
        if stop(episode) {
            return Err(Error::Interrupted {
                what: "Q(lambda) training",
            });
        }
        let progress = episode as f64 / cfg.episodes.max(1) as f64;
        let alpha = linear(cfg.step_size, cfg.step_size_final, progress);
        let epsilon = linear(cfg.epsilon, cfg.epsilon_final, progress);
        let episode_seed = seed::derive(cfg.seed, &[stream::EPISODE, episode as u64]);
        let mut erng = seed::rng(seed::derive(episode_seed, &[stream::POLICY]));
        if seed::uniform(&mut erng, 0.0, 1.0) < cfg.exploring_starts {
            domain.reset_anywhere(episode_seed);
        } else {
            domain.reset(episode_seed);
        }
        traces.clear();
        features.active(domain.observation(), &mut phi);
        q_values(&phi, &weights, actions, &mut q);
        let mut action = epsilon_greedy(&q, epsilon, &mut erng);

        for _ in 0..cfg.max_episode_steps {
            let out = domain.step(&Action::Discrete(action))?;
            steps += 1;
            let q_sa = q[action];
            features.active(domain.observation(), &mut phi_next);
            q_values(&phi_next, &weights, actions, &mut q);
            let greedy_next = argmax(&q);
            let bootstrap = if out.terminated { 0.0 } else { q[greedy_next] };
            // TD error of Watkins Q(lambda).
            let delta = out.reward + cfg.discount * bootstrap - q_sa;
            traces.replace(&phi, action);
            let norm_sq: f64 = phi.iter().map(|(_, p)| p * p).sum();
            if norm_sq > 0.0 {
                let step = alpha * delta / norm_sq;
                for &k in &traces.touched {
                    let k = k as usize;
                    let (w, e) = (
                        &mut weights[k * actions..(k + 1) * actions],
                        &traces.values[k * actions..(k + 1) * actions],
                    );
                    for (wa, ea) in w.iter_mut().zip(e) {
                        *wa += step * ea;
                    }
                }
            }
            if out.done() {
                break;
            }
            // The weights moved: recompute Q(s', .) before choosing.
            q_values(&phi_next, &weights, actions, &mut q);
            let greedy_next = argmax(&q);
            let next = epsilon_greedy(&q, epsilon, &mut erng);
            if next == greedy_next {
                traces.decay(cfg.discount * cfg.lambda);
            } else {
                traces.clear();
            }
            action = next;
            std::mem::swap(&mut phi, &mut phi_next);
        }
        let tenth = (progress * 10.0) as usize;
        episodes_per_tenth[tenth.min(9)] += 1;
        successes_per_tenth[tenth.min(9)] += usize::from(domain.succeeded());
    }

    let success_by_tenth = successes_per_tenth
        .iter()
        .zip(&episodes_per_tenth)
        .map(|(&s, &n)| if n == 0 { 0.0 } else { s as f64 / n as f64 })
        .collect();
    Ok(QLambdaOutcome {
        parameters: RbfQParameters {
            centres,
            widths,
            angular: bounds.angular,
            normalized: cfg.normalized,
            cutoff: cfg.cutoff,
            actions,
            weights,
        },
        success_by_tenth,
        steps,
    })
}

fn epsilon_greedy(q: &[f64], epsilon: f64, rng: &mut seed::SimRng) -> usize {
    if seed::uniform(rng, 0.0, 1.0) < epsilon {
        ((seed::uniform(rng, 0.0, 1.0) * q.len() as f64) as usize).min(q.len() - 1)
    } else {
        argmax(q)
    }
}
