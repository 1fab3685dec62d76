//! The report's statistics, one definition each, used for every method:
//!
//! - *return*: a run's final policy's mean undiscounted return over the evaluation
//!   episodes (`summary.json`);
//! - *iterations (env steps) to reach R*: the first iteration whose training batch's
//!   average return is >= R, counted from 1, and the env steps up to and including it;
//! - *final level*: the mean batch return of the last 10 iterations;
//! - *converged at*: iterations to reach 90% of the way from the first iteration's
//!   batch return to the final level;
//! - across seeds: the mean and a 95% confidence interval (Student's t, its exact
//!   quantile), and least squares fits of iterations-to-reach against the number of
//!   policies; a run that never reaches a level counts at its budget (censored);
//! - success rates: pooled over the seeds' evaluation episodes, with a Wilson 95%
//!   interval ([`Rate`]).

use serde::Serialize;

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

    /// (iterations, env steps) to reach a batch return of `level`.
    pub fn to_reach(&self, level: f64) -> Option<(f64, f64)> {
        self.progress
            .iter()
            .find(|p| p.average_return >= level)
            .map(|p| (p.iteration as f64 + 1.0, p.env_steps as f64))
    }

    /// Iterations to reach `level`, or the run's budget (its iterations) when it
    /// never did: (value, censored). A censored value is a lower bound.
    pub fn iterations_to_reach_censored(&self, level: f64) -> (f64, bool) {
        match self.to_reach(level) {
            Some((i, _)) => (i, false),
            None => (self.progress.len() as f64, true),
        }
    }

    /// Env steps to reach `level`, or all the run's steps when it never did.
    pub fn steps_to_reach_censored(&self, level: f64) -> (f64, bool) {
        match self.to_reach(level) {
            Some((_, s)) => (s, false),
            None => (
                self.progress.last().map_or(0.0, |p| p.env_steps as f64),
                true,
            ),
        }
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

    /// Iterations to come 90% of the way from the first batch return to the final level.
    pub fn converged_at(&self) -> Option<f64> {
        let first = self.progress.first()?.average_return;
        let level = first + 0.9 * (self.final_level() - first);
        self.to_reach(level).map(|(i, _)| i)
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
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, dof.max(1) as f64).map_or(f64::NAN, |t| t.inverse_cdf(0.975))
}

/// The normal distribution's 0.975 quantile (Wilson intervals).
const Z_95: f64 = 1.959_963_984_540_054;

/// A success rate over all the seeds' evaluation episodes, with its Wilson 95%
/// interval: never past 0-100%, and honest at 0 or 1 (where a t interval over
/// seeds collapses to nothing). Episodes, not seeds, are its unit, so it does not
/// show seed-to-seed spread: claims about seeds say how many seeds agree.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Rate {
    pub mean: f64,
    pub lower: f64,
    pub upper: f64,
    pub successes: u64,
    pub episodes: u64,
}

impl Rate {
    /// From each seed's (success rate, evaluation episodes); non-finite rates are
    /// missing seeds.
    pub fn of(seeds: &[(f64, usize)]) -> Rate {
        let (mut k, mut n) = (0u64, 0u64);
        for &(rate, episodes) in seeds.iter().filter(|(r, _)| r.is_finite()) {
            k += (rate * episodes as f64).round() as u64;
            n += episodes as u64;
        }
        let (lower, upper) = wilson(k, n);
        Rate {
            mean: if n == 0 {
                f64::NAN
            } else {
                k as f64 / n as f64
            },
            lower,
            upper,
            successes: k,
            episodes: n,
        }
    }

    /// `90.0 % [86.4, 92.7]`, or a dash for no episodes.
    pub fn show(&self) -> String {
        if self.episodes == 0 {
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

/// Least squares y = a + b x: (slope b, R^2); `None` for fewer than 3 points or no
/// spread in x or y.
pub fn linear_fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return None;
    }
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx == 0.0 || syy == 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some((slope, sxy * sxy / (sxx * syy)))
}

/// The least-squares slope of y on x with its 95% interval (t with n - 2 degrees
/// of freedom): `None` for fewer than 3 points or no spread in x.
pub fn slope_interval(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / nf;
    let my = points.iter().map(|p| p.1).sum::<f64>() / nf;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx == 0.0 {
        return None;
    }
    let slope = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let sse: f64 = points
        .iter()
        .map(|p| (p.1 - my - slope * (p.0 - mx)).powi(2))
        .sum();
    let se = (sse / (nf - 2.0) / sxx).sqrt();
    Some((slope, student_t_95(n - 2) * se))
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
        // Two seeds at 100% and 80% of 200 episodes each: 360 of 400.
        let r = Rate::of(&[(1.0, 200), (0.8, 200), (f64::NAN, 200)]);
        assert_eq!((r.successes, r.episodes), (360, 400));
        assert!(r.lower > 0.86 && r.upper < 0.93 && r.upper <= 1.0, "{r:?}");
        assert_eq!(Rate::of(&[]).show(), "—");
    }

    #[test]
    fn linear_fit_by_hand() {
        // y = 1 + 2x exactly: slope 2, R^2 1.
        let (slope, r2) = linear_fit(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]).unwrap();
        assert!((slope - 2.0).abs() < 1e-12 && (r2 - 1.0).abs() < 1e-12);
        // (0,0), (1,2), (2,1): mx 1, my 1, sxx 2, sxy 1, syy 2: slope 0.5, R^2 0.25.
        let (slope, r2) = linear_fit(&[(0.0, 0.0), (1.0, 2.0), (2.0, 1.0)]).unwrap();
        assert!((slope - 0.5).abs() < 1e-12 && (r2 - 0.25).abs() < 1e-12);
        assert_eq!(linear_fit(&[(0.0, 1.0), (1.0, 2.0)]), None);
        // Exact line: zero width. (0,0), (1,2), (2,1), (3,3): slope 0.8, residuals
        // -0.2, 1.0, -0.8, 0.4: SSE 1.8, se sqrt(0.9 / 5) = 0.42426, t(2) 4.303.
        let (b, ci) = slope_interval(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]).unwrap();
        assert!((b - 2.0).abs() < 1e-12 && ci.abs() < 1e-9, "{b} {ci}");
        let (b, ci) = slope_interval(&[(0.0, 0.0), (1.0, 2.0), (2.0, 1.0), (3.0, 3.0)]).unwrap();
        assert!(
            (b - 0.8).abs() < 1e-12 && (ci - 4.303 * 0.424_264).abs() < 1e-3,
            "{b} {ci}"
        );
        assert_eq!(linear_fit(&[(0.0, 1.0), (1.0, 1.0), (2.0, 1.0)]), None);
    }

    #[test]
    fn iterations_to_reach_by_hand() {
        let r = run_with_returns(&[-5.0, 0.0, 10.0, 8.0, 12.0]);
        // First batch >= 9 is iteration index 2: the 3rd iteration, 3000 steps.
        assert_eq!(r.to_reach(9.0), Some((3.0, 3000.0)));
        assert_eq!(r.to_reach(-5.0), Some((1.0, 1000.0)));
        assert_eq!(r.to_reach(13.0), None);
        // Never reached: censored at the budget (5 iterations, 5000 steps).
        assert_eq!(r.iterations_to_reach_censored(13.0), (5.0, true));
        assert_eq!(r.steps_to_reach_censored(13.0), (5000.0, true));
        assert_eq!(r.iterations_to_reach_censored(9.0), (3.0, false));
    }

    #[test]
    fn final_level_and_converged_at_by_hand() {
        // Final level (5 rows < 10: all of them) = (−5 + 0 + 10 + 8 + 12) / 5 = 5;
        // 90% of the way from −5 to 5 is 4: first reached by the 3rd iteration.
        let r = run_with_returns(&[-5.0, 0.0, 10.0, 8.0, 12.0]);
        assert_eq!(r.final_level(), 5.0);
        assert_eq!(r.converged_at(), Some(3.0));
        // 20 iterations rising 0..19: final level = mean(10..=19) = 14.5; the target
        // 0 + 0.9 * 14.5 = 13.05 is first reached at value 14, the 15th iteration.
        let rising: Vec<f64> = (0..20).map(f64::from).collect();
        let r = run_with_returns(&rising);
        assert_eq!(r.final_level(), 14.5);
        assert_eq!(r.converged_at(), Some(15.0));
        // Iterations 3..=5 (1-based) of 0..19 are 2, 3, 4.
        assert_eq!(r.batch_return_over(3, 5), 3.0);
        assert_eq!(run_with_returns(&[]).converged_at(), None);
    }
}
