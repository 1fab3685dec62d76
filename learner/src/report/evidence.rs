//! report.json's `runs`: every run's own numbers, one record per experiment and
//! seed in the suite's order, so that a table's figure can be recomputed from the
//! seeds behind it rather than trusted as an aggregate (issue 30). The verdicts'
//! tests ([`super::inference`]) read the same values.

use serde::{Deserialize, Serialize};

use super::sections::Results;
use super::stats::RunResult;

/// One run, as the report read it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub experiment: String,
    pub seed: u64,
    pub iterations: usize,
    pub env_steps: u64,
    /// The first iteration's batch return (NaN, written null, without rows), and
    /// the run's final level (`RunResult::final_level`: the last 10 iterations').
    pub first_batch_return: f64,
    pub final_batch_return: f64,
    /// The final policy's evaluation: mean return, success rate and episodes (NaN
    /// and 0 for a run without one).
    pub final_return: f64,
    pub final_success: f64,
    pub evaluation_episodes: usize,
}

impl RunRecord {
    pub fn of(experiment: &str, run: &RunResult) -> RunRecord {
        let rows = &run.progress;
        RunRecord {
            experiment: experiment.to_string(),
            seed: run.seed,
            iterations: run.summary.iterations,
            env_steps: run.summary.env_steps,
            first_batch_return: rows.first().map_or(f64::NAN, |r| r.average_return),
            final_batch_return: run.final_level(),
            final_return: run.final_return(),
            final_success: run.final_success(),
            evaluation_episodes: run.summary.evaluation.as_ref().map_or(0, |e| e.episodes),
        }
    }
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
) -> (
    super::inference::censored::Time,
    super::inference::censored::Time,
) {
    use super::inference::censored::Time;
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
    use crate::report::inference::censored::Time;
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
