//! `summary.json`: what a finished run reports, written by the run and read back,
//! typed, by the report.

use metapolicy_common::evaluation::EvaluationSummary;
use metapolicy_common::files::nan_if_null;
use serde::{Deserialize, Serialize};

use super::bandit_init::BanditStart;
use super::fine_tune::FineTuneSummary;
use crate::compare::Baselines;
use crate::record::{Record, RecordFile};

/// What a finished run reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The iterations done (all of `train.iterations` once the run is finished).
    pub iterations: usize,
    /// The last batch's mean return (NaN, written `null`, when no iteration ran).
    #[serde(deserialize_with = "nan_if_null")]
    pub final_average_return: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub final_success_rate: f64,
    /// First iteration whose batch reached the goal in >= 90% of episodes.
    pub first_iteration_at_90_percent_success: Option<usize>,
    pub env_steps: u64,
    pub seconds: f64,
    pub rollout_seconds: f64,
    pub update_seconds: f64,
    /// The final policy over `train.evaluation_episodes` fresh seeded episodes.
    pub evaluation: Option<EvaluationSummary>,
    /// The fixed composition baselines on the same episodes (`[compare]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baselines: Option<Baselines>,
    /// What the bandit did before TRPO (`train.init = "bandit"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandit: Option<BanditStart>,
    /// The distilled network's run after the meta-policy's (`[train.fine_tune]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fine_tune: Option<FineTuneSummary>,
}

/// A run's `summary.json`.
pub type SummaryFile = RecordFile<RunSummary>;

/// Whether `dir` holds a finished run: a summary.json that reads, with the final
/// evaluation (a run stopped by a signal writes its summary without one).
fn is_finished(dir: &std::path::Path) -> bool {
    SummaryFile::in_dir(dir)
        .read()
        .is_ok_and(|s| s.evaluation.is_some())
}

/// Whether `dir` holds a finished run whose files are as the run left them, for
/// whoever reads them back instead of running it (a report's reuse, a merge): its
/// final checkpoint's checksum holds and progress.csv's rows are the ones it
/// recorded. A changed row is an error naming the file, not a figure drawn from it.
pub fn is_finished_intact(dir: &std::path::Path) -> crate::error::Result<bool> {
    if !is_finished(dir) {
        return Ok(false);
    }
    let checkpoint = super::checkpoint::CheckpointFile::in_dir(dir).read_signed()?;
    let progress = super::progress::ProgressFile::in_dir(dir);
    let rows = progress.read()?.len();
    let changed = match checkpoint.progress_hash {
        Some(recorded) => progress.prefix_hash(rows)? != recorded,
        None => false,
    };
    if rows != checkpoint.iteration || changed {
        return Err(crate::error::Error::File {
            path: dir.join("progress.csv"),
            message: format!(
                "its {rows} rows are not the {} its run's checkpoint recorded (changed or \
                 damaged): remove the run directory to make the run again",
                checkpoint.iteration
            ),
        });
    }
    Ok(true)
}

impl Record for RunSummary {
    const FILE: &'static str = "summary.json";
    const WHAT: &'static str = "run summary";
}
