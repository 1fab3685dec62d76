//! `learner train-basis`: make an experiment's basis policies by its domain's recipe
//! and measure them against SPEC 3.2 / 3.4:
//!
//! 1. each policy is made on its own map ([`super::trainers`]: rbf-q by Q(lambda) on
//!    the noiseless map, a TRPO network on the map as configured, or the LQR gain of
//!    a Hybrid Control model) and must reach the goal there in >= 90% of episodes;
//! 2. alone on the mixed task (Car-SD's split dynamics, Hybrid Control's partitioned
//!    map) each must mostly fail;
//! 3. composed region by region (the oracle) they must succeed in >= 90%.
//!
//! Writes `<name>.policy.json` per policy and `summary.json` with every rate.

use std::path::Path;
use std::time::Instant;

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::BasisMap;
use metapolicy_common::evaluation::{
    EvaluationSummary, OwnThreads, evaluate, evaluate_region_matched,
};
use metapolicy_common::policies::Policy;
use metapolicy_common::policies::file::PolicyFile;
use metapolicy_common::seed::{self, stream};
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::error::{Context, Error, Result};
use crate::experiment::Experiment;
use crate::stop::Stop;

/// One basis policy and its measurements.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BasisReport {
    pub name: String,
    pub file: String,
    pub kind: String,
    pub training_seconds: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<serde_json::Value>,
    pub own_map: EvaluationSummary,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mixed_task: Option<EvaluationSummary>,
}

/// `summary.json` of a set of basis policies.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BasisSummary {
    pub domain: String,
    pub seed: u64,
    pub evaluation_episodes: usize,
    pub policies: Vec<BasisReport>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region_matched_composition: Option<EvaluationSummary>,
    /// The conditions of SPEC 3.2 / 3.4, with whether each holds.
    pub criteria: Vec<Criterion>,
    pub total_seconds: f64,
}

impl crate::record::Record for BasisSummary {
    const FILE: &'static str = "summary.json";
    const WHAT: &'static str = "basis summary";
}

impl BasisSummary {
    /// Whether every condition holds.
    pub fn all_hold(&self) -> bool {
        self.criteria.iter().all(|c| c.holds)
    }
}

/// One condition on the basis policies and what was measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Criterion {
    pub what: String,
    pub measured: f64,
    pub bound: f64,
    pub holds: bool,
}

impl Criterion {
    fn at_least(what: impl Into<String>, measured: f64, bound: f64) -> Self {
        Criterion {
            what: what.into(),
            measured,
            bound,
            holds: measured >= bound,
        }
    }

    fn below(what: impl Into<String>, measured: f64, bound: f64) -> Self {
        Criterion {
            what: what.into(),
            measured,
            bound,
            holds: measured < bound,
        }
    }
}

/// `learner train-basis`: makes the policies, then writes them and the summary.
pub fn run(experiment: &Experiment, out: &Path, stop: &Stop) -> Result<()> {
    let files = train_and_save(&experiment.config, out, stop)?;
    info!(policies = files.len(), dir = %out.display(), "wrote the basis policies");
    Ok(())
}

/// Makes the basis policies of `cfg` and writes them and `summary.json` to `out`
/// (which also holds the training runs of `trpo` policies).
pub fn train_and_save(cfg: &ExperimentConfig, out: &Path, stop: &Stop) -> Result<Vec<PolicyFile>> {
    std::fs::create_dir_all(out)
        .map_err(|e| Error::io(format!("creating output directory {}", out.display()), e))?;
    let (files, summary) = train(cfg, out, stop)?;
    for f in &files {
        f.save(&out.join(format!("{}.policy.json", f.name)))?;
    }
    crate::record::RecordFile::in_dir(out).write(&summary)?;
    Ok(files)
}

/// A made basis policy, measured on its own map.
pub(super) struct Made {
    pub file: PolicyFile,
    pub policy: Box<dyn Policy>,
    pub report: BasisReport,
}

fn train(
    cfg: &ExperimentConfig,
    out: &Path,
    stop: &Stop,
) -> Result<(Vec<PolicyFile>, BasisSummary)> {
    let started = Instant::now();
    let recipe = cfg.domain.basis_recipe().ok_or(Error::NoBasisRecipe {
        kind: cfg.domain.kind(),
    })?;
    // The policies are made at once, one per core.
    let made = make_all(cfg, &recipe.policies, out, stop)?;
    let n = cfg.basis.evaluation_episodes;
    let mut criteria = Vec::new();
    let mut reports = Vec::new();
    let mut composition = None;
    let mut made = made;
    if let Some(mixed) = &recipe.mixed {
        let task = mixed.map.build()?;
        let mixed_seed = seed::derive(cfg.seed, &[stream::EVALUATION, 0]);
        for (m, target) in made.iter_mut().zip(&recipe.policies) {
            let alone = evaluate(
                task.as_ref(),
                m.policy.as_ref(),
                n,
                mixed_seed,
                &OwnThreads::all(),
            )?;
            criteria.push(Criterion::at_least(
                target.own_map_claim.clone(),
                m.report.own_map.success_rate,
                0.9,
            ));
            criteria.push(Criterion::below(
                target.alone_claim.clone(),
                alone.success_rate,
                mixed.alone_below,
            ));
            m.report.mixed_task = Some(alone);
        }
        let refs: Vec<&dyn Policy> = made
            .iter()
            .take(mixed.composed)
            .map(|m| m.policy.as_ref())
            .collect();
        let composed =
            evaluate_region_matched(task.as_ref(), &refs, n, mixed_seed, &OwnThreads::all())?;
        criteria.push(Criterion::at_least(
            mixed.composed_claim.clone(),
            composed.success_rate,
            0.9,
        ));
        composition = Some(composed);
    } else {
        for (m, target) in made.iter().zip(&recipe.policies) {
            criteria.push(Criterion::at_least(
                target.own_map_claim.clone(),
                m.report.own_map.success_rate,
                0.9,
            ));
        }
    }
    let mut files = Vec::new();
    for m in made {
        files.push(m.file);
        reports.push(m.report);
    }
    let summary = BasisSummary {
        domain: cfg.domain.kind().to_string(),
        seed: cfg.seed,
        evaluation_episodes: n,
        policies: reports,
        region_matched_composition: composition,
        criteria,
        total_seconds: started.elapsed().as_secs_f64(),
    };
    for c in &summary.criteria {
        info!(
            holds = c.holds,
            measured = c.measured,
            bound = c.bound,
            "{}",
            c.what
        );
    }
    Ok((files, summary))
}

/// Makes every policy of the recipe, as many at once as there are cores.
fn make_all(
    cfg: &ExperimentConfig,
    targets: &[BasisMap],
    out: &Path,
    stop: &Stop,
) -> Result<Vec<Made>> {
    let threads = metapolicy_common::evaluation::available_threads();
    let mut made = Vec::with_capacity(targets.len());
    for chunk in targets.chunks(threads.max(1)) {
        let results: Vec<Result<Made>> = std::thread::scope(|s| {
            let handles: Vec<_> = chunk
                .iter()
                .map(|t| s.spawn(|| super::trainers::make(cfg, t, out, stop)))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(Error::invalid(
                            "basis training",
                            "a training thread panicked",
                        ))
                    })
                })
                .collect()
        });
        for (r, t) in results.into_iter().zip(chunk) {
            made.push(r.context(|| format!("basis policy {}", t.name))?);
        }
    }
    Ok(made)
}
