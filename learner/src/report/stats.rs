//! The report's statistics, one definition each, used for every method:
//!
//! - *return*: a run's final policy's mean undiscounted return over the evaluation
//!   episodes (`summary.json`);
//! - *final level*: the mean batch return of the last 10 iterations;
//! - across seeds: the mean and a 95% confidence interval (Student's t, its exact
//!   quantile);
//! - success rates: the mean of the seeds' rates, with a bootstrap 95% interval
//!   over seeds ([`Rate`]).

use serde::Serialize;

use super::inference::aggregates::{self, RESAMPLES, bootstrap_interval};

use crate::basis::train::BasisSummary;
use crate::run::progress::ProgressRow;
use crate::run::summary::RunSummary;

/// One finished run of one experiment and seed, read back from its directory.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub seed: u64,
    pub summary: RunSummary,
    pub progress: Vec<ProgressRow>,
    /// How the run's basis policies measured (`basis_summary.json`), when made here.
    pub basis: Option<BasisSummary>,
    /// The basis set a meta-policy run composed (`basis::cache::basis_set`: the
    /// hash of its domain and basis config); `None` for a new policy.
    pub basis_set: Option<String>,
}

impl RunResult {
    /// What a failing run converged to: its final policy's return and episode length,
    /// and the entropy of its last batch (low: it settled; high: it still explores).
    pub fn converged_to(&self) -> String {
        let entropy = self
            .progress
            .last()
            .map_or("—".into(), |p| format!("{:.2}", p.entropy));
        match &self.summary.evaluation {
            Some(e) => format!(
                "return {:.1} in episodes of {:.0} steps, last entropy {entropy}",
                e.average_return, e.average_steps
            ),
            None => format!("last entropy {entropy}"),
        }
    }

    pub fn final_return(&self) -> f64 {
        self.summary
            .evaluation
            .as_ref()
            .map_or(f64::NAN, |e| e.average_return)
    }

    pub fn final_success(&self) -> f64 {
        self.summary
            .evaluation
            .as_ref()
            .map_or(f64::NAN, |e| e.success_rate)
    }

    /// (final success rate, evaluation episodes), for a [`Rate`].
    pub fn final_success_of(&self) -> (f64, usize) {
        (
            self.final_success(),
            self.summary.evaluation.as_ref().map_or(0, |e| e.episodes),
        )
    }

    /// The mean batch return of the last 10 iterations.
    pub fn final_level(&self) -> f64 {
        let tail = &self.progress[self.progress.len().saturating_sub(10)..];
        tail.iter().map(|p| p.average_return).sum::<f64>() / tail.len().max(1) as f64
    }

    /// The mean batch return of iterations `from..=to` (1-based; those that ran).
    pub fn batch_return_over(&self, from: usize, to: usize) -> f64 {
        let rows: Vec<f64> = self
            .progress
            .iter()
            .skip(from.saturating_sub(1))
            .take(to + 1 - from.max(1))
            .map(|p| p.average_return)
            .collect();
        rows.iter().sum::<f64>() / rows.len().max(1) as f64
    }
}

/// Mean and 95% confidence half-width over seeds.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: f64,
    pub n: usize,
}

impl Estimate {
    /// Over the finite `values` (NaN: a seed without a value).
    pub fn of(values: &[f64]) -> Estimate {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Estimate {
                mean: f64::NAN,
                ci95: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        if n == 1 {
            return Estimate {
                mean,
                ci95: f64::NAN,
                n,
            };
        }
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        Estimate {
            mean,
            ci95: student_t_95(n - 1) * (var / n as f64).sqrt(),
            n,
        }
    }

    /// `mean ± ci95`, or the mean alone for one seed, or a dash for none.
    pub fn show(&self) -> String {
        if !self.mean.is_finite() {
            "—".into()
        } else if self.ci95.is_finite() {
            format!("{:.2} ± {:.2}", self.mean, self.ci95)
        } else {
            format!("{:.2} (1 seed)", self.mean)
        }
    }
}

/// Student's t, two-sided 95% (its 0.975 quantile), for `dof` >= 1 degrees of
/// freedom.
pub fn student_t_95(dof: usize) -> f64 {
    super::inference::distributions::t_quantile(0.975, dof.max(1) as f64)
}

/// A success rate over seeds: the mean of the seeds' own rates, with the 95%
/// percentile interval of that mean over seeds resampled (the stratified bootstrap
/// rliable uses, seeded, [`RESAMPLES`] draws). Its unit is the seed, not the
/// episode: one seed at 19% among seeds at 95% widens it as it should. It never
/// leaves 0-100%.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Rate {
    pub mean: f64,
    pub lower: f64,
    pub upper: f64,
    /// Seeds with an evaluation, and their episodes in all.
    pub seeds: usize,
    pub episodes: u64,
}

impl Rate {
    /// From each seed's (success rate, evaluation episodes); non-finite rates are
    /// missing seeds.
    pub fn of(seeds: &[(f64, usize)]) -> Rate {
        let kept: Vec<(f64, usize)> = seeds
            .iter()
            .copied()
            .filter(|(r, _)| r.is_finite())
            .collect();
        let rates = vec![kept.iter().map(|s| s.0).collect::<Vec<f64>>()];
        let (lower, upper) = bootstrap_interval(&rates, aggregates::mean, RESAMPLES, 0);
        Rate {
            mean: if kept.is_empty() {
                f64::NAN
            } else {
                aggregates::mean(&rates)
            },
            lower,
            upper,
            seeds: kept.len(),
            episodes: kept.iter().map(|s| s.1 as u64).sum(),
        }
    }

    /// `90.0 % [86.4, 92.7]`, or a dash for no episodes.
    pub fn show(&self) -> String {
        if self.seeds == 0 {
            "—".into()
        } else {
            format!(
                "{:.1} % [{:.1}, {:.1}]",
                100.0 * self.mean,
                100.0 * self.lower,
                100.0 * self.upper
            )
        }
    }
}

/// The normal distribution's 0.975 quantile (Wilson intervals).
const Z_95: f64 = 1.959_963_984_540_054;

/// (`learner eval`: one policy's episodes, where the episode is the unit.)
/// The Wilson score interval of k successes in n trials at 95%.
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z_95 * Z_95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    // At 0 or n successes one end is exactly 0 or 1 (rounding would miss it).
    let lower = if k == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let upper = if k as f64 == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (lower, upper)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A run whose batches returned `returns`, 1000 steps each (for the sections'
    /// tests too).
    pub(crate) fn run_with_returns(returns: &[f64]) -> RunResult {
        RunResult {
            seed: 0,
            summary: RunSummary {
                iterations: returns.len(),
                final_average_return: f64::NAN,
                final_success_rate: 0.0,
                first_iteration_at_90_percent_success: None,
                env_steps: 0,
                seconds: 0.0,
                rollout_seconds: 0.0,
                update_seconds: 0.0,
                evaluation: None,
                baselines: None,
                bandit: None,
                fine_tune: None,
            },
            progress: returns
                .iter()
                .enumerate()
                .map(|(i, &r)| ProgressRow {
                    iteration: i,
                    average_return: r,
                    std_return: 0.0,
                    max_return: r,
                    min_return: r,
                    num_trajs: 1,
                    mean_kl: 0.0,
                    entropy: 0.0,
                    loss_before: 0.0,
                    loss_after: 0.0,
                    explained_variance: 0.0,
                    success_rate: 0.0,
                    // 1000 steps per iteration.
                    env_steps: 1000 * (i as u64 + 1),
                    time: 0.0,
                    itr_time: 0.0,
                    samples_per_second: 0.0,
                })
                .collect(),
            basis: None,
            basis_set: None,
        }
    }

    #[test]
    fn mean_and_t_interval_by_hand() {
        // 1, 2, 3: mean 2, sample sd 1, t(2 dof) = 4.303: 4.303 / sqrt(3) = 2.4843...
        let e = Estimate::of(&[1.0, 2.0, 3.0]);
        assert_eq!(e.mean, 2.0);
        assert!((e.ci95 - 4.303 / 3f64.sqrt()).abs() < 1e-3, "{e:?}");
        assert_eq!(e.n, 3);
        assert_eq!(e.show(), "2.00 ± 2.48");
        // Two seeds, 10 and 14: sd = 2 sqrt(2), t(1) = 12.706: 12.706 * 2 = 25.412.
        let e = Estimate::of(&[10.0, 14.0]);
        assert!((e.ci95 - 25.412).abs() < 1e-2, "{e:?}");
        // Non-finite values are missing seeds; one seed has no interval.
        let e = Estimate::of(&[5.0, f64::NAN]);
        assert_eq!((e.mean, e.n), (5.0, 1));
        assert!(e.ci95.is_nan());
        assert_eq!(e.show(), "5.00 (1 seed)");
        assert_eq!(Estimate::of(&[]).show(), "—");
        // 12 seeds: t(11) = 2.201, not the normal 1.96.
        let twelve: Vec<f64> = (0..12).map(f64::from).collect();
        let e = Estimate::of(&twelve);
        let sd = (twelve.iter().map(|x| (x - 5.5).powi(2)).sum::<f64>() / 11.0).sqrt();
        assert!((e.ci95 - student_t_95(11) * sd / 12f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn t_quantiles_match_the_tables() {
        // Two-sided 95% quantiles from the standard tables (3 decimals).
        for (dof, t) in [
            (1, 12.706),
            (2, 4.303),
            (4, 2.776),
            (9, 2.262),
            (11, 2.201),
            (30, 2.042),
            (120, 1.980),
        ] {
            assert!(
                (student_t_95(dof) - t).abs() < 5e-4,
                "t({dof}) = {}",
                student_t_95(dof)
            );
        }
    }

    #[test]
    fn wilson_intervals_stay_within_0_and_1() {
        // 0 of 200: [0, 1.9%]; 200 of 200: [98.1%, 100%]; 9 of 10 by hand:
        // centre (0.9 + 1.9208/10) / 1.38415 = 0.78900, half 0.17115.
        let (lo, hi) = wilson(0, 200);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.01884).abs() < 1e-4, "{hi}");
        let (lo, hi) = wilson(200, 200);
        assert!((lo - 0.98116).abs() < 1e-4 && hi == 1.0, "{lo} {hi}");
        let (lo, hi) = wilson(9, 10);
        assert!(
            (lo - 0.59585).abs() < 1e-4 && (hi - 0.98212).abs() < 1e-4,
            "{lo} {hi}"
        );
        // Over seeds: the mean of 1.0 and 0.8, between them; a missing seed skipped.
        let r = Rate::of(&[(1.0, 200), (0.8, 200), (f64::NAN, 200)]);
        assert_eq!((r.seeds, r.episodes), (2, 400));
        assert!(
            (r.mean - 0.9).abs() < 1e-12 && r.lower >= 0.8 && r.upper <= 1.0,
            "{r:?}"
        );
        // One seed at 19% among four at 95% widens it well past the episodes' view.
        let r = Rate::of(&[
            (0.95, 200),
            (0.95, 200),
            (0.19, 200),
            (0.95, 200),
            (0.95, 200),
        ]);
        assert!(r.lower < 0.7 && r.upper <= 0.95 + 1e-12, "{r:?}");
        assert_eq!(Rate::of(&[]).show(), "—");
    }

    #[test]
    fn final_level_by_hand() {
        // Final level (5 rows < 10: all of them) = (−5 + 0 + 10 + 8 + 12) / 5 = 5.
        let r = run_with_returns(&[-5.0, 0.0, 10.0, 8.0, 12.0]);
        assert_eq!(r.final_level(), 5.0);
        // 20 iterations rising 0..19: final level = mean(10..=19) = 14.5.
        let rising: Vec<f64> = (0..20).map(f64::from).collect();
        let r = run_with_returns(&rising);
        assert_eq!(r.final_level(), 14.5);
        // Iterations 3..=5 (1-based) of 0..19 are 2, 3, 4.
        assert_eq!(r.batch_return_over(3, 5), 3.0);
    }
}
