//! The fixed composition baselines the paper compares meta-policies with: rules that
//! combine the basis policies without learning a meta-policy.
//!
//! - [`voting`]: every basis policy votes for an action; the action is drawn in
//!   proportion to its votes (Wiering & van Hasselt's ensemble).
//! - [`transition_estimator`]: a kernel density estimate of the (s, a, s') transitions
//!   each basis policy saw in its own training dynamics; each step the policy that
//!   acts is drawn in proportion to its density of the last observed transition.
//! - [`ucb`]: UCB1 best-in-set over whole episodes.
//!
//! Each per-step rule is a [`CompositionRule`]; [`run_episode`] and [`evaluate`] run
//! one with the same seeding as every other evaluation, so numbers are comparable.

pub mod transition_estimator;
pub mod ucb;
pub mod voting;

use crate::Result;
use crate::domains::{Action, Domain};
use crate::episode::{self, EpisodeResult};
use crate::evaluation::{EvaluationSummary, Threads, evaluation_episode_seed, run_parallel_with};
use crate::policies::{Memory, Policy};
use crate::seed::{self, SimRng};

/// A per-step rule that picks the action from the basis policies.
pub trait CompositionRule: Sync {
    /// The state the rule keeps through an episode (e.g. the last transition).
    fn initial_state(&self) -> Vec<f64> {
        Vec::new()
    }

    /// Picks this step's action in `domain`. `memories` are the basis policies' own;
    /// a rule must let every recurrent basis policy see the observation (act or
    /// observe) exactly once.
    fn act(
        &self,
        basis: &[&dyn Policy],
        memories: &mut [Memory],
        state: &mut Vec<f64>,
        domain: &dyn Domain,
        rng: &mut SimRng,
    ) -> Action;
}

/// Runs one episode of `rule` on `domain` from `seed`.
pub fn run_episode(
    domain: &mut dyn Domain,
    basis: &[&dyn Policy],
    rule: &dyn CompositionRule,
    seed: u64,
) -> Result<EpisodeResult> {
    episode::retrying_lost(seed, || {
        let mut memories: Vec<Memory> = basis.iter().map(|p| p.initial_memory()).collect();
        let mut state = rule.initial_state();
        let mut rng = seed::rng(seed::derive(seed, &[seed::stream::POLICY]));
        episode::run(domain, seed, &mut |d: &dyn Domain| {
            rule.act(basis, &mut memories, &mut state, d, &mut rng)
        })
    })
}

/// Evaluates `rule` over `episodes` seeded episodes, on `threads`.
pub fn evaluate(
    domain: &dyn Domain,
    basis: &[&dyn Policy],
    rule: &dyn CompositionRule,
    episodes: usize,
    base_seed: u64,
    threads: &dyn Threads,
) -> Result<EvaluationSummary> {
    let results = run_parallel_with(
        episodes,
        threads,
        || domain.box_clone(),
        |d, i| {
            run_episode(
                d.as_mut(),
                basis,
                rule,
                evaluation_episode_seed(base_seed, i),
            )
        },
    )?;
    Ok(EvaluationSummary::from_results(
        &results,
        domain.measure_names(),
    ))
}

/// Draws an index with probability proportional to `weights` (all >= 0, some > 0).
fn draw_proportional(weights: &[f64], rng: &mut SimRng) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = seed::uniform(rng, 0.0, total);
    for (i, &w) in weights.iter().enumerate() {
        if u < w {
            return i;
        }
        u -= w;
    }
    weights.iter().rposition(|&w| w > 0.0).unwrap_or(0)
}
