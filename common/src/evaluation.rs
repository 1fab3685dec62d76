//! Evaluating policies over many seeded episodes, on the caller's threads or all
//! cores.
//!
//! Episode i of an evaluation uses the seed `derive(base, [EVALUATION, i])`, and the
//! results are gathered in episode order, so the figures do not depend on the number
//! of threads.

use serde::{Deserialize, Serialize};

use crate::domains::Domain;
use crate::episode::{self, EpisodeResult, observe_others};
use crate::policies::{Memory, Policy, run_episode};
use crate::seed::{self, stream};
use crate::{Error, Result};

/// Success rate and return statistics over a set of episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluationSummary {
    pub episodes: usize,
    pub success_rate: f64,
    pub average_return: f64,
    pub std_return: f64,
    pub average_steps: f64,
    /// The mean of each of the domain's per-episode measures (none for the built-in
    /// domains).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub measures: Vec<MeasureMean>,
}

/// One per-episode measure averaged over an evaluation's episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasureMean {
    pub name: String,
    pub mean: f64,
}

impl EvaluationSummary {
    /// The summary of `results`, whose measures are named `measure_names` (the
    /// domain's [`Domain::measure_names`]).
    pub fn from_results(results: &[EpisodeResult], measure_names: &[String]) -> Self {
        let n = results.len().max(1) as f64;
        let mean = results.iter().map(|r| r.undiscounted_return).sum::<f64>() / n;
        let var = results
            .iter()
            .map(|r| (r.undiscounted_return - mean).powi(2))
            .sum::<f64>()
            / n;
        EvaluationSummary {
            episodes: results.len(),
            success_rate: results.iter().filter(|r| r.success).count() as f64 / n,
            average_return: mean,
            std_return: var.sqrt(),
            average_steps: results.iter().map(|r| r.steps as f64).sum::<f64>() / n,
            measures: measure_names
                .iter()
                .enumerate()
                .map(|(k, name)| MeasureMean {
                    name: name.clone(),
                    mean: results
                        .iter()
                        .map(|r| r.measures.get(k).copied().unwrap_or(f64::NAN))
                        .sum::<f64>()
                        / n,
                })
                .collect(),
        }
    }
}

/// The seed of evaluation episode `i` of an evaluation based on `base`.
pub fn evaluation_episode_seed(base: u64, i: usize) -> u64 {
    seed::derive(base, &[stream::EVALUATION, i as u64])
}

/// Where an evaluation's episodes run: on a pool the caller owns (a run's own
/// threads, so its evaluation does not add threads beside them) or on threads of
/// the evaluation's own ([`OwnThreads`]).
pub trait Threads: Sync {
    /// How many threads: the episodes are cut into as many chunks.
    fn count(&self) -> usize;
    /// Runs `chunk(c)` for c in 0..chunks spread over the threads, and returns when
    /// all have run. (`chunk` never panics: its caller catches.)
    fn each(&self, chunks: usize, chunk: &(dyn Fn(usize) + Sync));
}

/// Scoped threads made for each evaluation: `OwnThreads::all()` uses every core.
#[derive(Clone, Copy, Debug)]
pub struct OwnThreads(pub usize);

impl OwnThreads {
    pub fn all() -> OwnThreads {
        OwnThreads(available_threads())
    }
}

impl Threads for OwnThreads {
    fn count(&self) -> usize {
        self.0.max(1)
    }

    fn each(&self, chunks: usize, chunk: &(dyn Fn(usize) + Sync)) {
        std::thread::scope(|scope| {
            for c in 1..chunks {
                scope.spawn(move || chunk(c));
            }
            if chunks > 0 {
                chunk(0);
            }
        });
    }
}

/// Runs `episodes` episodes of `run` (one per seed) on `threads` and returns the
/// results in episode order, with a state each thread makes once (`init`) and its
/// episodes share: a domain of its own, so an external domain starts one server per
/// thread, not one per episode. Every episode resets from its own seed, so the
/// results are those of a fresh state per episode, however the episodes are cut
/// into chunks.
pub fn run_parallel_with<S, T, I, F>(
    episodes: usize,
    threads: &dyn Threads,
    init: I,
    run: F,
) -> Result<Vec<T>>
where
    T: Send,
    I: Fn() -> S + Sync,
    F: Fn(&mut S, usize) -> Result<T> + Sync,
{
    let chunks = threads.count().clamp(1, episodes.max(1));
    let per_chunk = episodes.div_ceil(chunks);
    let parts: Vec<std::sync::Mutex<Option<Result<Vec<T>>>>> =
        (0..chunks).map(|_| std::sync::Mutex::new(None)).collect();
    threads.each(chunks, &|c| {
        let part = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let mut state = init();
            (c * per_chunk..((c + 1) * per_chunk).min(episodes))
                .map(|i| run(&mut state, i))
                .collect::<Result<Vec<T>>>()
        }));
        *parts[c].lock().unwrap_or_else(|p| p.into_inner()) = part.ok();
    });
    let mut out = Vec::with_capacity(episodes);
    for part in parts {
        let part = part.into_inner().unwrap_or_else(|p| p.into_inner());
        out.extend(part.unwrap_or_else(|| {
            Err(Error::Domain {
                domain: "evaluation",
                message: "an evaluation thread panicked".into(),
            })
        })?);
    }
    Ok(out)
}

/// Evaluates one policy on `domain` over `episodes` seeded episodes.
pub fn evaluate(
    domain: &dyn Domain,
    policy: &dyn Policy,
    episodes: usize,
    base_seed: u64,
    threads: &dyn Threads,
) -> Result<EvaluationSummary> {
    let results = run_parallel_with(
        episodes,
        threads,
        || domain.box_clone(),
        |d, i| run_episode(d.as_mut(), policy, evaluation_episode_seed(base_seed, i)),
    )?;
    Ok(EvaluationSummary::from_results(
        &results,
        domain.measure_names(),
    ))
}

/// Evaluates the oracle composition that lets `policies[domain.region()]` act: the
/// check that the basis policies *can* be composed into a solution.
pub fn evaluate_region_matched(
    domain: &dyn Domain,
    policies: &[&dyn Policy],
    episodes: usize,
    base_seed: u64,
    threads: &dyn Threads,
) -> Result<EvaluationSummary> {
    let results = run_parallel_with(
        episodes,
        threads,
        || domain.box_clone(),
        |d, i| {
            let s = evaluation_episode_seed(base_seed, i);
            episode::retrying_lost(s, || {
                let mut rng = seed::rng(seed::derive(s, &[stream::POLICY]));
                let mut memories: Vec<Memory> =
                    policies.iter().map(|p| p.initial_memory()).collect();
                episode::run(d.as_mut(), s, &mut |d: &dyn Domain| {
                    let chosen = d.region().min(policies.len() - 1);
                    let action = policies[chosen].act_in(d, &mut memories[chosen], &mut rng);
                    observe_others(
                        policies.iter().copied(),
                        &mut memories,
                        d.observation(),
                        chosen,
                        &action,
                    );
                    action
                })
            })
        },
    )?;
    Ok(EvaluationSummary::from_results(
        &results,
        domain.measure_names(),
    ))
}

/// Threads to use for CPU-bound work: the machine's cores.
pub fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
