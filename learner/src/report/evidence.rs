//! report.json's `runs`: every run's own numbers, one record per experiment and
//! seed in the suite's order, so that a table's figure can be recomputed from the
//! seeds behind it rather than trusted as an aggregate (issue 30). The verdicts'
//! tests ([`super::inference`]) read the same values.

use std::collections::BTreeMap;

use metapolicy_common::files::nan_if_null;
use serde::{Deserialize, Serialize};

use super::inference::censored::Time;
use super::sections::Results;
use super::stats::RunResult;

/// One run, as the report read it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub experiment: String,
    pub seed: u64,
    /// The basis set a meta-policy run composed (the hash of its domain and basis
    /// config, its training seed included); absent for a new policy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub basis_set: Option<String>,
    pub iterations: usize,
    pub env_steps: u64,
    /// The first iteration's batch return (NaN, written null, without rows), and
    /// the run's final level (`RunResult::final_level`: the last 10 iterations').
    #[serde(deserialize_with = "nan_if_null")]
    pub first_batch_return: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_batch_return: f64,
    /// The final policy's evaluation: mean return, success rate and episodes (NaN
    /// and 0 for a run without one).
    #[serde(deserialize_with = "nan_if_null")]
    pub final_return: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_success: f64,
    pub evaluation_episodes: usize,
    /// The fixed baselines on the same evaluation episodes, by name: `voting`,
    /// `transition_estimator`, `ucb_choice`, `basis:NAME` (each basis policy alone).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub baselines: BTreeMap<String, BaselineRecord>,
    /// The same run fine-tuned (`[train.fine_tune]`), evaluated on its episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fine_tuned: Option<BaselineRecord>,
    /// The levels the report's claims name for this run, and when it reached each
    /// (see [`time_to_level`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub levels: Vec<LevelRecord>,
}

/// When a run reached a level a claim names: iterations and env steps, each
/// `reached` or `not_by` the run's budget (censored).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelRecord {
    pub name: String,
    #[serde(deserialize_with = "nan_if_null")]
    pub level: f64,
    pub iterations: Time,
    pub env_steps: Time,
}

/// One fixed baseline's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineRecord {
    #[serde(rename = "return")]
    #[serde(deserialize_with = "nan_if_null")]
    pub average_return: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub success: f64,
}

impl RunRecord {
    pub fn of(experiment: &str, run: &RunResult) -> RunRecord {
        let rows = &run.progress;
        RunRecord {
            experiment: experiment.to_string(),
            seed: run.seed,
            basis_set: run.basis_set.clone(),
            iterations: run.summary.iterations,
            env_steps: run.summary.env_steps,
            first_batch_return: rows.first().map_or(f64::NAN, |r| r.average_return),
            final_batch_return: run.final_level(),
            final_return: run.final_return(),
            final_success: run.final_success(),
            evaluation_episodes: run.summary.evaluation.as_ref().map_or(0, |e| e.episodes),
            baselines: baselines(run),
            fine_tuned: run
                .summary
                .fine_tune
                .as_ref()
                .and_then(|f| f.run.evaluation.as_ref())
                .map(|e| BaselineRecord {
                    average_return: e.average_return,
                    success: e.success_rate,
                }),
            levels: Vec::new(),
        }
    }

    /// The time a [`super::question::Cite`] names: `levels.NAME.iterations` or
    /// `levels.NAME.env_steps`.
    pub fn time(&self, name: &str) -> Option<Time> {
        let rest = name.strip_prefix("levels.")?;
        let (level, what) = rest.rsplit_once('.')?;
        let l = self.levels.iter().find(|l| l.name == level)?;
        match what {
            "iterations" => Some(l.iterations),
            "env_steps" => Some(l.env_steps),
            _ => None,
        }
    }

    /// The value a [`super::question::Cite`] names: a field of the record
    /// (`final_return`, `final_success`, `first_batch_return`, `final_batch_return`,
    /// `fine_tuned.return`, `fine_tuned.success`) or a baseline's (`baselines.voting.return`, `baselines.basis:NAME.success`).
    pub fn field(&self, name: &str) -> Option<f64> {
        match name {
            "final_return" => Some(self.final_return),
            "final_success" => Some(self.final_success),
            "first_batch_return" => Some(self.first_batch_return),
            "final_batch_return" => Some(self.final_batch_return),
            "fine_tuned.return" => self.fine_tuned.as_ref().map(|f| f.average_return),
            "fine_tuned.success" => self.fine_tuned.as_ref().map(|f| f.success),
            _ => {
                let rest = name.strip_prefix("baselines.")?;
                let (baseline, what) = rest.rsplit_once('.')?;
                let b = self.baselines.get(baseline)?;
                match what {
                    "return" => Some(b.average_return),
                    "success" => Some(b.success),
                    _ => None,
                }
            }
        }
    }
}

/// A run's fixed baselines, by the names [`RunRecord::field`] reads.
fn baselines(run: &RunResult) -> BTreeMap<String, BaselineRecord> {
    let Some(b) = run.summary.baselines.as_ref() else {
        return BTreeMap::new();
    };
    let record = |e: &metapolicy_common::evaluation::EvaluationSummary| BaselineRecord {
        average_return: e.average_return,
        success: e.success_rate,
    };
    let mut out = BTreeMap::new();
    for a in &b.basis_alone {
        out.insert(format!("basis:{}", a.name), record(&a.evaluation));
    }
    if let Some(v) = &b.voting {
        out.insert("voting".into(), record(v));
    }
    out.insert(
        "transition_estimator".into(),
        record(&b.transition_estimator),
    );
    if let Some(u) = &b.ucb_choice {
        out.insert("ucb_choice".into(), record(u));
    }
    out
}

/// Every run of `results`, experiment by experiment, seed by seed.
pub fn records(results: &Results) -> Vec<RunRecord> {
    results
        .0
        .iter()
        .flat_map(|(name, runs)| runs.iter().map(move |r| RunRecord::of(name, r)))
        .collect()
}

/// Iterations whose mean batch return decides that a run reached a level.
pub const LEVEL_WINDOW: usize = 10;

/// When a run's training reached `level`: the first iteration (counted from 1)
/// at which the mean batch return of the last `window` iterations is at least
/// `level`, and the env steps up to it; `NotBy` the iterations and env steps it
/// ran when it never did (censored). A lucky batch does not decide it, nor does a
/// run's own end: the level is fixed before the runs.
pub fn time_to_level(
    rows: &[crate::run::progress::ProgressRow],
    level: f64,
    window: usize,
) -> (Time, Time) {
    let window = window.max(1);
    let mut sum = 0.0;
    for (i, row) in rows.iter().enumerate() {
        sum += row.average_return;
        if i >= window {
            sum -= rows[i - window].average_return;
        }
        if i + 1 >= window && sum / window as f64 >= level {
            return (
                Time::Reached((i + 1) as f64),
                Time::Reached(row.env_steps as f64),
            );
        }
    }
    (
        Time::NotBy(rows.len() as f64),
        Time::NotBy(rows.last().map_or(0.0, |r| r.env_steps as f64)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::progress::ProgressRow;

    fn rows(returns: &[f64]) -> Vec<ProgressRow> {
        returns
            .iter()
            .enumerate()
            .map(|(i, &r)| ProgressRow {
                iteration: i,
                average_return: r,
                env_steps: 100 * (i as u64 + 1),
                ..ProgressRow::default()
            })
            .collect()
    }

    #[test]
    fn a_level_is_reached_by_a_windows_mean_not_a_lucky_batch() {
        // One batch at 50 among zeros: a single batch would say iteration 3.
        let lucky = rows(&[0.0, 0.0, 50.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            time_to_level(&lucky, 20.0, 3),
            (Time::NotBy(6.0), Time::NotBy(600.0))
        );
        // 10, 20, 30, 40: the 3-window means 20, 30 -> 30 first at iteration 4.
        let rising = rows(&[10.0, 20.0, 30.0, 40.0, 50.0]);
        assert_eq!(
            time_to_level(&rising, 30.0, 3),
            (Time::Reached(4.0), Time::Reached(400.0))
        );
        // Shorter than its window: censored at what it ran.
        assert_eq!(time_to_level(&rising[..2], 0.0, 3).0, Time::NotBy(2.0));
    }
}
