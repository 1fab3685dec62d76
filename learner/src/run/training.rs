//! The TRPO training loop, as rllab's `BatchPolopt.train` runs it. Per iteration:
//!
//! 1. sample a batch: whole episodes, in index order, until `batch_size` steps, from
//!    the workers with this iteration's weights (the scheduler);
//! 2. `process_samples`: returns R_t and GAE advantages A_t with the linear baseline
//!    fitted on earlier batches, then refit the baseline on this one;
//! 3. centre and scale the advantages; take one TRPO step (`trpo::update`);
//! 4. log a progress row; checkpoint every `checkpoint_every` iterations, at the end
//!    and when asked to stop.

use std::sync::Arc;
use std::time::{Duration, Instant};

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_common::rollout::Trajectory;
use tracing::{debug, info};

use super::checkpoint::{Checkpoint, CheckpointFile};
use super::progress::{ProgressAppender, ProgressFile, ProgressRow};
use super::workers::LocalWorkers;
use crate::advantages::{center_and_scale, discount_cumsum, explained_variance, gae};
use crate::compute_pool::ComputePool;
use crate::error::Result;
use crate::linear_baseline::LinearFeatureBaseline;
use crate::metrics::{IterationFigures, RunMetrics};
use crate::scheduler::EpisodeScheduler;
use crate::stop::Stop;
use crate::terminal::{self, Bar};
use crate::trpo;

/// How long the run took, over all its processes (the rest of its summary comes
/// from progress.csv).
#[derive(Clone, Debug, Default)]
pub struct TrainingTotals {
    pub seconds: f64,
    pub rollout_seconds: f64,
    pub update_seconds: f64,
}

/// Where the loop writes, and what it calls after an iteration.
pub struct LoopFiles<'a> {
    pub progress: &'a ProgressFile,
    pub checkpoint: &'a CheckpointFile,
    /// Called with (iterations done, parameters) after each iteration in
    /// `train.map_at` (the stitched figure's switching maps).
    pub snapshot: &'a dyn Fn(usize, &[f64]) -> Result<()>,
    /// What the progress bar calls the run, e.g. `car_sd_meta seed 3`.
    pub label: &'a str,
    /// The run's Prometheus metrics, updated after each iteration.
    pub metrics: &'a RunMetrics,
    /// Whether the state the loop starts from is the checkpoint on disk (a resumed
    /// run): a stop before its first iteration then writes nothing.
    pub resumed: bool,
}

/// Where the loop's batches come from: the scheduler, fed by the local workers (run
/// on the pool) and any remote ones.
pub struct Sampler<'a> {
    pub scheduler: &'a EpisodeScheduler,
    pub local_workers: &'a LocalWorkers,
}

/// Runs iterations `state.iteration..train.iterations` (or until `stop`), updating
/// `state` in place. Rollouts and updates take turns on `pool`.
pub fn train(
    cfg: &ExperimentConfig,
    sampler: &Sampler,
    pool: &ComputePool,
    network: &dyn PolicyNetwork,
    state: &mut Checkpoint,
    files: &LoopFiles,
    stop: &Stop,
) -> Result<TrainingTotals> {
    let t = &cfg.train;
    let started = Instant::now() - Duration::from_secs_f64(state.elapsed_seconds);
    let mut totals = TrainingTotals {
        seconds: 0.0,
        rollout_seconds: state.rollout_seconds,
        update_seconds: state.update_seconds,
    };
    let bar = IterationProgress::new(files.label, t.iterations, state.iteration);
    let mut progress = files.progress.appender()?;
    // Whether `state` is the checkpoint on disk: a large network's takes a second or
    // more to write, so it is never written twice.
    let mut on_disk = files.resumed;
    while state.iteration < t.iterations {
        if stop.requested() {
            // Also before the first iteration (a signal during setup), so that
            // `--resume` finds this run's state, not an older run's.
            if !on_disk {
                checkpoint(files, &mut progress, state, started, &totals)?;
            }
            info!(
                iteration = state.iteration,
                "stopping on a signal; the checkpoint holds the state"
            );
            break;
        }
        let it = state.iteration;
        let itr_start = Instant::now();

        // 1. Sample a batch with this iteration's weights; the weights version is the
        //    iteration, so results of another one are dropped.
        let scheduler = sampler.scheduler;
        scheduler.begin_iteration(
            it as u64,
            it as u64,
            Arc::new(state.params.clone()),
            t.batch_size,
        );
        sampler.local_workers.sample(pool, scheduler, stop);
        let Some(trajectories) = scheduler.wait_for_batch(&|| stop.requested())? else {
            // A signal mid-rollouts: this iteration is dropped (a resumed run redoes
            // it, with the same episodes), the state before it is checkpointed.
            if !on_disk {
                checkpoint(files, &mut progress, state, started, &totals)?;
            }
            info!(
                iteration = state.iteration,
                "stopping on a signal mid-iteration; the checkpoint holds the state before it"
            );
            break;
        };
        // Counted once the iteration completes: a stopped one is redone on resume.
        let rollout_seconds = itr_start.elapsed().as_secs_f64();

        // 2.-3. Advantages, baseline refit, one TRPO step.
        let update_start = Instant::now();
        debug!(iteration = it, "updating");
        let baseline_before = state.baseline.clone();
        let samples = process_samples(cfg, &trajectories, &mut state.baseline);
        let mut advantages = samples.advantages;
        center_and_scale(&mut advantages);
        let Some(stats) = trpo::update(
            network,
            &mut state.params,
            &samples.batch,
            &advantages,
            &cfg.trpo,
            pool,
            &|| stop.requested(),
        ) else {
            // A signal mid-update: dropped like one mid-rollouts, with the baseline
            // as it was before this iteration's refit.
            state.baseline = baseline_before;
            if !on_disk {
                checkpoint(files, &mut progress, state, started, &totals)?;
            }
            info!(
                iteration = state.iteration,
                "stopping on a signal mid-update; the checkpoint holds the state before it"
            );
            break;
        };
        let update_seconds = update_start.elapsed().as_secs_f64();
        totals.rollout_seconds += rollout_seconds;
        totals.update_seconds += update_seconds;

        // 4. Log.
        let returns: Vec<f64> = trajectories
            .iter()
            .map(Trajectory::undiscounted_return)
            .collect();
        let n = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / n;
        let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        let success = trajectories.iter().filter(|t| t.success).count() as f64 / n;
        let steps = samples.batch.steps() as u64;
        state.env_steps += steps;
        let itr_time = itr_start.elapsed().as_secs_f64();
        let row = ProgressRow {
            iteration: it,
            average_return: mean,
            std_return: std,
            max_return: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            min_return: returns.iter().copied().fold(f64::INFINITY, f64::min),
            num_trajs: trajectories.len(),
            mean_kl: stats.mean_kl,
            entropy: stats.entropy,
            loss_before: stats.loss_before,
            loss_after: stats.loss_after,
            explained_variance: samples.explained_variance,
            success_rate: success,
            env_steps: state.env_steps,
            time: started.elapsed().as_secs_f64(),
            itr_time,
            samples_per_second: steps as f64 / itr_time,
        };
        progress.append(&row)?;
        files.metrics.iteration_done(&IterationFigures {
            iteration: it,
            env_steps: row.env_steps,
            samples_per_second: row.samples_per_second,
            average_return: row.average_return,
            success_rate: row.success_rate,
            update_seconds,
        });
        bar.iteration_done(it, mean, success, stats.mean_kl);

        state.iteration += 1;
        on_disk = false;
        if t.map_at.contains(&state.iteration) {
            (files.snapshot)(state.iteration, &state.params)?;
        }
        if state.iteration.is_multiple_of(t.checkpoint_every)
            || state.iteration == t.iterations
            || stop.requested()
        {
            checkpoint(files, &mut progress, state, started, &totals)?;
            on_disk = true;
        }
    }
    progress.flush()?;
    drop(bar);
    totals.seconds = started.elapsed().as_secs_f64();
    Ok(totals)
}

/// Writes the checkpoint of `state`, after the progress rows it covers are on disk,
/// with the run's timings and the hash of those rows.
fn checkpoint(
    files: &LoopFiles,
    progress: &mut ProgressAppender,
    state: &mut Checkpoint,
    started: Instant,
    totals: &TrainingTotals,
) -> Result<()> {
    progress.flush()?;
    state.elapsed_seconds = started.elapsed().as_secs_f64();
    state.rollout_seconds = totals.rollout_seconds;
    state.update_seconds = totals.update_seconds;
    state.progress_hash = Some(progress.hash());
    files.checkpoint.save(state)
}

/// A batch ready for the update.
struct Samples {
    batch: EpisodeBatch,
    /// A_t of every step, episode after episode.
    advantages: Vec<f64>,
    /// How well the baseline (before its refit) predicted the returns.
    explained_variance: f64,
}

/// Returns, baselines and GAE advantages of a batch (rllab's `process_samples`):
/// advantages use the baseline fitted on earlier batches, which is then refit on
/// this one.
fn process_samples(
    cfg: &ExperimentConfig,
    trajectories: &[Trajectory],
    baseline: &mut LinearFeatureBaseline,
) -> Samples {
    let t = &cfg.train;
    let obs_dim = trajectories[0].obs_dim;
    let mut batch = EpisodeBatch {
        obs_dim,
        ..Default::default()
    };
    let mut advantages = Vec::new();
    let mut all_returns = Vec::new();
    let mut all_baselines = Vec::new();
    let mut fit_data = Vec::new();
    for traj in trajectories {
        batch.episode_starts.push(batch.steps());
        batch.observations.extend_from_slice(&traj.observations);
        batch.discrete_actions.extend_from_slice(&traj.choices);
        batch
            .continuous_actions
            .extend_from_slice(&traj.continuous_actions);
        // b_t, then A_t = GAE(gamma, lambda) and R_t = discounted returns.
        let values = baseline.predict(&traj.observations, obs_dim, traj.len());
        advantages.extend(gae(&traj.rewards, &values, t.discount, t.gae_lambda));
        let returns = discount_cumsum(&traj.rewards, t.discount);
        all_returns.extend_from_slice(&returns);
        all_baselines.extend(values);
        fit_data.push(returns);
    }
    let pairs: Vec<(&[f64], &[f64])> = trajectories
        .iter()
        .zip(&fit_data)
        .map(|(tr, r)| (tr.observations.as_slice(), r.as_slice()))
        .collect();
    baseline.fit(&pairs, obs_dim);
    Samples {
        batch,
        advantages,
        explained_variance: explained_variance(&all_baselines, &all_returns),
    }
}

/// A run's progress: a bar on a terminal (with the per-iteration line at debug
/// level), the per-iteration line at info level otherwise.
struct IterationProgress(Bar);

impl IterationProgress {
    fn new(label: &str, iterations: usize, done: usize) -> IterationProgress {
        IterationProgress(Bar::iterations(label, iterations, done))
    }

    fn iteration_done(&self, iteration: usize, average_return: f64, success: f64, kl: f64) {
        if terminal::shows_bars() {
            self.0.set_message(format!(
                "return {average_return:.1}, success {:.0}%",
                100.0 * success
            ));
            self.0.inc();
            debug!(
                iteration,
                average_return,
                success_rate = success,
                mean_kl = kl,
                "iteration"
            );
        } else {
            info!(
                iteration,
                average_return,
                success_rate = success,
                mean_kl = kl,
                "iteration"
            );
        }
    }
}
