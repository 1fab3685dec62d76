//! The transition estimator: which basis policy's training dynamics best explain the
//! transition just seen?
//!
//! Fitting: 100 rollouts of each basis policy in its own training dynamics give
//! (s, a, s') tuples; a Gaussian kernel density estimate is fitted to each policy's
//! tuples (Scott's bandwidth per dimension; for discrete actions the kernel over a is
//! exact match). A tuple is written (s, a, s' - s): the same information, but a
//! product kernel over the change of state sees what differs between dynamics, which
//! it cannot over (s, s') where s' is mostly s. Acting: each step, the policy that acts is drawn in proportion to
//! its density of the last transition (s_{t-1}, a_{t-1}, s_t); the first step draws
//! uniformly.

use super::{CompositionRule, draw_proportional};
use crate::Result;
use crate::domains::{Action, Domain, StepOutcome};
use crate::episode::{self, Actor, observe_others};
use crate::math;
use crate::policies::{Memory, Policy};
use crate::seed::{self, SimRng, stream};

/// At most this many tuples per policy enter its estimate (every n-th, in order).
const MAX_TUPLES: usize = 4000;

/// One basis policy's density estimate over its transitions.
struct TransitionDensity {
    /// Rows of [s, continuous a, s' - s].
    points: Vec<Vec<f64>>,
    /// The discrete action of each row (empty for continuous actions).
    actions: Vec<usize>,
    /// Per-dimension bandwidths.
    bandwidth: Vec<f64>,
}

impl TransitionDensity {
    fn fit(points: Vec<Vec<f64>>, actions: Vec<usize>) -> Self {
        let n = points.len().max(1) as f64;
        let dims = points.first().map_or(0, Vec::len);
        let bandwidth = (0..dims)
            .map(|d| {
                let mean = points.iter().map(|p| p[d]).sum::<f64>() / n;
                let var = points.iter().map(|p| (p[d] - mean).powi(2)).sum::<f64>() / n;
                // Scott's rule; a floor keeps constant dimensions usable.
                (var.sqrt() * math::pow(n, -1.0 / (dims as f64 + 4.0))).max(1e-3)
            })
            .collect();
        TransitionDensity {
            points,
            actions,
            bandwidth,
        }
    }

    /// The log density of `query` (and discrete `action`), up to a constant shared
    /// by all policies of the same domain. `-inf` when no tuple had that action.
    fn log_density(&self, query: &[f64], action: Option<usize>) -> f64 {
        let mut terms = Vec::with_capacity(self.points.len());
        for (j, p) in self.points.iter().enumerate() {
            if let Some(a) = action
                && self.actions[j] != a
            {
                continue;
            }
            let mut e = 0.0;
            for ((q, x), h) in query.iter().zip(p).zip(&self.bandwidth) {
                let z = (q - x) / h;
                e -= 0.5 * z * z;
            }
            terms.push(e);
        }
        if terms.is_empty() {
            return f64::NEG_INFINITY;
        }
        let max = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = terms.iter().map(|t| math::exp(t - max)).sum();
        let log_h: f64 = self.bandwidth.iter().map(|h| math::ln(*h)).sum();
        max + math::ln(sum) - math::ln(self.points.len() as f64) - log_h
    }
}

/// The fitted estimator: one density per basis policy.
pub struct TransitionEstimator {
    densities: Vec<TransitionDensity>,
    obs_dim: usize,
    /// Components of an action in a row (0 for discrete actions).
    action_dim: usize,
    discrete: bool,
}

impl TransitionEstimator {
    /// Fits the estimator from `rollouts` episodes of each `basis[i]` in
    /// `training_domains[i]`, seeded from `base_seed`.
    pub fn fit(
        basis: &[&dyn Policy],
        training_domains: &mut [Box<dyn Domain>],
        rollouts: usize,
        base_seed: u64,
    ) -> Result<Self> {
        let obs_dim = training_domains.first().map_or(0, |d| d.obs_dim());
        let discrete = training_domains
            .first()
            .is_some_and(|d| d.action_space().discrete_count().is_some());
        let mut densities = Vec::new();
        let mut action_dim = 0;
        for (i, (policy, domain)) in basis.iter().zip(training_domains.iter_mut()).enumerate() {
            let (mut points, mut actions) = (Vec::new(), Vec::new());
            for r in 0..rollouts {
                let s = seed::derive(base_seed, &[stream::EVALUATION, i as u64, r as u64]);
                let mut recorder = TransitionRecorder {
                    policy: *policy,
                    rng: seed::rng(seed::derive(s, &[stream::POLICY])),
                    memory: policy.initial_memory(),
                    obs_dim,
                    row: Vec::new(),
                    points: &mut points,
                    actions: &mut actions,
                    action_dim: &mut action_dim,
                };
                episode::run(domain.as_mut(), s, &mut recorder)?;
            }
            let stride = points.len().div_ceil(MAX_TUPLES).max(1);
            let points: Vec<Vec<f64>> = points.into_iter().step_by(stride).collect();
            let actions: Vec<usize> = actions.into_iter().step_by(stride).collect();
            densities.push(TransitionDensity::fit(points, actions));
        }
        Ok(TransitionEstimator {
            densities,
            obs_dim,
            action_dim,
            discrete,
        })
    }

    /// Each policy's share of confidence in the transition `row` (sums to 1).
    pub fn confidences(&self, row: &[f64], action: Option<usize>) -> Vec<f64> {
        let logs: Vec<f64> = self
            .densities
            .iter()
            .map(|d| d.log_density(row, action))
            .collect();
        let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !max.is_finite() {
            return vec![1.0 / logs.len() as f64; logs.len()];
        }
        let w: Vec<f64> = logs.iter().map(|l| math::exp(l - max)).collect();
        let total: f64 = w.iter().sum();
        w.iter().map(|x| x / total).collect()
    }
}

/// State layout: [has_previous, previous observation, previous action].
impl CompositionRule for TransitionEstimator {
    fn initial_state(&self) -> Vec<f64> {
        vec![0.0; 1 + self.obs_dim + self.action_dim.max(1)]
    }

    fn act(
        &self,
        basis: &[&dyn Policy],
        memories: &mut [Memory],
        state: &mut Vec<f64>,
        domain: &dyn Domain,
        rng: &mut SimRng,
    ) -> Action {
        let obs = domain.observation();
        let weights = if state[0] == 0.0 {
            vec![1.0; basis.len()]
        } else {
            let previous = &state[1..1 + self.obs_dim];
            let mut row = previous.to_vec();
            let action = if self.discrete {
                Some(state[1 + self.obs_dim] as usize)
            } else {
                row.extend_from_slice(&state[1 + self.obs_dim..]);
                None
            };
            row.extend(obs.iter().zip(previous).map(|(now, before)| now - before));
            self.confidences(&row, action)
        };
        let chosen = draw_proportional(&weights, rng);
        let action = basis[chosen].act_in(domain, &mut memories[chosen], rng);
        observe_others(basis.iter().copied(), memories, obs, chosen, &action);
        state[0] = 1.0;
        state[1..1 + self.obs_dim].copy_from_slice(obs);
        match &action {
            Action::Discrete(a) => state[1 + self.obs_dim] = *a as f64,
            Action::Continuous(u) => state[1 + self.obs_dim..].copy_from_slice(u),
        }
        action
    }
}

/// A basis policy acting in its training dynamics, recording each transition as
/// (observation, [continuous action,] observation change), discrete actions apart.
struct TransitionRecorder<'a> {
    policy: &'a dyn Policy,
    rng: SimRng,
    memory: Memory,
    obs_dim: usize,
    /// This step's row, until the step's outcome completes it.
    row: Vec<f64>,
    points: &'a mut Vec<Vec<f64>>,
    actions: &'a mut Vec<usize>,
    action_dim: &'a mut usize,
}

impl Actor for TransitionRecorder<'_> {
    fn act(&mut self, domain: &dyn Domain) -> Action {
        let before = domain.observation().to_vec();
        let action = self.policy.act_in(domain, &mut self.memory, &mut self.rng);
        self.row = before;
        match &action {
            Action::Discrete(a) => self.actions.push(*a),
            Action::Continuous(u) => {
                *self.action_dim = u.len();
                self.row.extend_from_slice(u);
            }
        }
        action
    }

    fn stepped(&mut self, _outcome: &StepOutcome, domain: &dyn Domain) {
        let mut row = std::mem::take(&mut self.row);
        let delta: Vec<f64> = domain
            .observation()
            .iter()
            .zip(&row[..self.obs_dim])
            .map(|(after, before)| after - before)
            .collect();
        row.extend_from_slice(&delta);
        self.points.push(row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_density_prefers_the_policy_whose_transitions_look_alike() {
        // Policy 0 saw s' = s + 1, policy 1 saw s' = s - 1, both with action 0;
        // rows are (s, s' - s), with a little spread in the change.
        let rows = |delta: f64| {
            (0..200)
                .map(|i| {
                    let s = i as f64 * 0.05;
                    vec![s, delta + 0.01 * ((i % 7) as f64 - 3.0)]
                })
                .collect::<Vec<_>>()
        };
        let est = TransitionEstimator {
            densities: vec![
                TransitionDensity::fit(rows(1.0), vec![0; 200]),
                TransitionDensity::fit(rows(-1.0), vec![0; 200]),
            ],
            obs_dim: 1,
            action_dim: 0,
            discrete: true,
        };
        let c = est.confidences(&[3.0, 1.0], Some(0));
        assert!(c[0] > 0.99, "{c:?}");
        let c = est.confidences(&[3.0, -1.0], Some(0));
        assert!(c[1] > 0.99, "{c:?}");
        // An action neither policy took: no information, uniform.
        assert_eq!(est.confidences(&[3.0, 1.0], Some(5)), vec![0.5, 0.5]);
    }
}
