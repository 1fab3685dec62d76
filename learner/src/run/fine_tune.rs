//! `[train.fine_tune]`: after a meta-policy's iterations, the basis policies stop
//! being fixed. The composite (final meta-policy + basis policies) is distilled into
//! one network over the domain's own actions ([`crate::distill`]) and TRPO goes on
//! training that network, in the run's `fine-tune/` directory, a run of its own
//! (`train.policy = "new"`, `train.init = "distilled"`, the parent's `[trpo]`, batch
//! size and network kind).
//!
//! What is learned: the student's parameters alone. The meta-policy's final
//! parameters (the parent's `policy.json`) and the basis policies are read, never
//! changed. The student's env steps start at the demonstrations' (counted as its
//! exploration, on top of the parent's). `distill.json` keeps the distillation's
//! figures, so a resumed fine-tuning does not distil again.

use std::sync::Arc;

use metapolicy_common::config::{BanditInitConfig, InitKind, PolicyKind};
use metapolicy_common::seed::{self, stream};
use metapolicy_common::simulation::Simulation;
use serde::{Deserialize, Serialize};
use tracing::info;

use super::summary::RunSummary;
use super::{BasisPolicies, Resume, RunOptions, guard};
use crate::compute_pool::ComputePool;
use crate::distill::{self, DistillStats};
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::record::{Record, RecordFile};

/// The distilled network's first parameters, handed to its run.
pub struct Distilled {
    pub params: Vec<f64>,
    pub stats: DistillStats,
}

/// What fine-tuning did, in the parent's `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FineTuneSummary {
    pub distill: DistillStats,
    /// The fine-tuned network's run (its env steps include the demonstrations').
    pub run: Box<RunSummary>,
}

/// Fine-tunes the composite of `parent` (its `simulation` and final `meta_params`);
/// `None` when a stop signal came before the student's run could start (a stop
/// during it is in its summary: no evaluation).
pub fn run(
    parent: &Experiment,
    simulation: &Simulation,
    meta_params: &[f64],
    options: &RunOptions,
) -> Result<Option<FineTuneSummary>> {
    let cfg = &parent.config;
    let Some(fine_tune) = &cfg.train.fine_tune else {
        return Err(Error::invalid("train.fine_tune", "is not set"));
    };
    let child = student_experiment(parent)?;
    let resume = match options.resume {
        Resume::No => Resume::No,
        Resume::Yes | Resume::IfPresent => Resume::IfPresent,
    };
    let distill_file = DistillFile::in_dir(&child.run_dir);
    let resuming = guard::resumes(&child.run_dir, resume);
    // Before distilling: a directory the student's run would refuse costs nothing.
    guard::check_run_directory(&child.run_dir, &child.config, resuming, options.overwrite)?;
    let stop = || options.stop.requested();
    let distilled = if resuming {
        None
    } else {
        let student = Simulation::new(&child.config, &[])?;
        let mut params = student.architecture().initial_parameters(
            seed::derive(cfg.seed, &[stream::TRAINING]),
            cfg.train.initial_log_std,
        );
        let meta = simulation.network();
        let acting = simulation.prepare(Arc::new(meta_params.to_vec()))?;
        let Some(demos) = distill::demonstrations(
            simulation.domain().box_clone().as_mut(),
            meta,
            acting.acting(),
            simulation.basis(),
            fine_tune.distill_steps,
            cfg.seed,
            &stop,
        )?
        else {
            return Ok(None);
        };
        let threads = cfg
            .train
            .update_threads
            .unwrap_or_else(metapolicy_common::evaluation::available_threads);
        let pool = ComputePool::new(threads)
            .map_err(|e| Error::io("spawning the distillation threads", e))?;
        let Some(stats) = distill::fit(
            student.network(),
            &mut params,
            &demos,
            fine_tune.distill_epochs,
            fine_tune.learning_rate,
            &pool,
            &stop,
        )?
        else {
            return Ok(None);
        };
        info!(
            teacher_return = stats.teacher_average_return,
            agreement = stats.agreement,
            log_likelihood = stats.log_likelihood_after,
            "the composite is distilled; fine-tuning it"
        );
        std::fs::create_dir_all(&child.run_dir)
            .map_err(|e| Error::io(format!("creating {}", child.run_dir.display()), e))?;
        distill_file.write(&stats)?;
        Some(Distilled { params, stats })
    };
    let child_options = RunOptions {
        resume,
        overwrite: options.overwrite,
        stop: options.stop.clone(),
        label: options.label.as_ref().map(|l| format!("{l} fine-tune")),
        shared_port: options.shared_port.clone(),
    };
    let summary = super::run_from(
        &child,
        &BasisPolicies::default(),
        &child_options,
        distilled.as_ref(),
    )?;
    Ok(Some(FineTuneSummary {
        distill: distill_file.read()?,
        run: Box::new(summary),
    }))
}

/// The student's run: a new policy over the domain's actions in `<parent>/fine-tune`.
fn student_experiment(parent: &Experiment) -> Result<Experiment> {
    let mut cfg = parent.config.clone();
    let fine_tune = cfg.train.fine_tune.take().unwrap_or_default();
    cfg.train.policy = PolicyKind::New;
    cfg.train.init = InitKind::Distilled;
    cfg.train.bandit = BanditInitConfig::default();
    cfg.train.iterations = fine_tune.iterations;
    cfg.train.map_at.clear();
    cfg.compare.baselines = false;
    cfg.run.dir = Some(parent.run_dir.join("fine-tune"));
    let mut child = Experiment::derived(format!("{}-fine-tune", parent.name), cfg)?;
    child.source = None;
    Ok(child)
}

/// A fine-tuning's `distill.json`.
pub type DistillFile = RecordFile<DistillStats>;

impl Record for DistillStats {
    const FILE: &'static str = "distill.json";
    const WHAT: &'static str = "distillation's figures";
}
