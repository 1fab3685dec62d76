//! The final evaluation of a run: the trained policy, acting as it was trained
//! (sampling), over `train.evaluation_episodes` fresh seeded episodes on the run's
//! threads (its compute pool: no threads beside them), and the fixed composition
//! baselines on the same episodes.

use std::sync::Arc;

use metapolicy_common::config::{ExperimentConfig, PolicyKind};
use metapolicy_common::evaluation::{
    EvaluationSummary, Threads, evaluation_episode_seed, run_parallel_with,
};
use metapolicy_common::policies::EpisodeResult;
use metapolicy_common::rollout::Trajectory;
use metapolicy_common::seed::{self, stream};
use metapolicy_common::simulation::Simulation;

use crate::compare::{Baselines, evaluate_baselines};
use crate::error::Result;

/// Rollouts drawn on a switching map.
pub const MAP_ROLLOUTS: usize = 100;

/// The policy `params` over the evaluation episodes; also returns the first
/// `MAP_ROLLOUTS` trajectories, for the switching map (no second simulation).
pub fn evaluate_policy(
    cfg: &ExperimentConfig,
    simulation: &Simulation,
    params: &[f64],
    threads: &dyn Threads,
) -> Result<(EvaluationSummary, Vec<Trajectory>)> {
    let (summary, trajectories) = evaluate_episodes(
        simulation,
        params,
        cfg.seed,
        cfg.train.evaluation_episodes,
        threads,
    )?;
    let map = trajectories.into_iter().take(MAP_ROLLOUTS).collect();
    Ok((summary, map))
}

/// The policy `params` over `episodes` evaluation episodes of seed `seed` (the run's
/// seed gives the run's own final evaluation), with every trajectory.
pub fn evaluate_episodes(
    simulation: &Simulation,
    params: &[f64],
    seed: u64,
    episodes: usize,
    threads: &dyn Threads,
) -> Result<(EvaluationSummary, Vec<Trajectory>)> {
    let base = seed::derive(seed, &[stream::EVALUATION]);
    let weights = simulation.prepare(Arc::new(params.to_vec()))?;
    let trajectories = run_parallel_with(
        episodes,
        threads,
        || simulation.fork(),
        |fork, i| fork.episode(&weights, evaluation_episode_seed(base, i)),
    )?;
    let results: Vec<EpisodeResult> = trajectories
        .iter()
        .map(|t| EpisodeResult {
            undiscounted_return: t.undiscounted_return(),
            steps: t.len(),
            success: t.success,
            terminated: t.terminated,
            measures: t.measures.clone(),
        })
        .collect();
    let summary = EvaluationSummary::from_results(&results, simulation.domain().measure_names());
    Ok((summary, trajectories))
}

/// The composition baselines of a meta-policy run that asks for them (`[compare]`).
pub fn baselines(
    cfg: &ExperimentConfig,
    simulation: &Simulation,
    basis_names: &[String],
    threads: &dyn Threads,
) -> Result<Option<Baselines>> {
    if !(cfg.compare.baselines && cfg.train.policy == PolicyKind::Meta) {
        return Ok(None);
    }
    evaluate_baselines(
        cfg,
        simulation.domain(),
        simulation.basis(),
        basis_names,
        cfg.train.evaluation_episodes,
        threads,
    )
    .map(Some)
}
