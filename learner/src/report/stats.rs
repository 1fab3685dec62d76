//! The report's statistics, one definition each, used for every method:
//!
//! - *return*: a run's final policy's mean undiscounted return over the evaluation
//!   episodes (`summary.json`);
//! - *iterations (env steps) to reach R*: the first iteration whose training batch's
//!   average return is >= R, counted from 1, and the env steps up to and including it;
//! - *final level*: the mean batch return of the last 10 iterations;
//! - *converged at*: iterations to reach 90% of the way from the first iteration's
//!   batch return to the final level;
//! - across seeds: the mean and a 95% confidence interval (Student's t), and least
//!   squares fits of iterations-to-reach against the number of policies.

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

    /// (iterations, env steps) to reach a batch return of `level`.
    pub fn to_reach(&self, level: f64) -> Option<(f64, f64)> {
        self.progress
            .iter()
            .find(|p| p.average_return >= level)
            .map(|p| (p.iteration as f64 + 1.0, p.env_steps as f64))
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
    /// Over the finite `values` (a run that never reached a level counts as missing).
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

    /// The same estimate of a share, in percent.
    pub fn percent(&self) -> Estimate {
        Estimate {
            mean: self.mean * 100.0,
            ci95: self.ci95 * 100.0,
            n: self.n,
        }
    }
}

/// Student's t, two-sided 95%, for `dof` degrees of freedom (1.96 beyond 10).
fn student_t_95(dof: usize) -> f64 {
    const T: [f64; 10] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    ];
    T.get(dof.wrapping_sub(1)).copied().unwrap_or(1.96)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn run_with_returns(returns: &[f64]) -> RunResult {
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
        assert!((e.ci95 - 4.303 / 3f64.sqrt()).abs() < 1e-12, "{e:?}");
        assert_eq!(e.n, 3);
        assert_eq!(e.show(), "2.00 ± 2.48");
        // Two seeds, 10 and 14: sd = 2 sqrt(2), t(1) = 12.706: 12.706 * 2 = 25.412.
        let e = Estimate::of(&[10.0, 14.0]);
        assert!((e.ci95 - 25.412).abs() < 1e-9, "{e:?}");
        // Non-finite values are missing seeds; one seed has no interval.
        let e = Estimate::of(&[5.0, f64::NAN]);
        assert_eq!((e.mean, e.n), (5.0, 1));
        assert!(e.ci95.is_nan());
        assert_eq!(e.show(), "5.00 (1 seed)");
        assert_eq!(Estimate::of(&[]).show(), "—");
        // Beyond 11 seeds the normal quantile.
        let twelve: Vec<f64> = (0..12).map(f64::from).collect();
        let e = Estimate::of(&twelve);
        let sd = (twelve.iter().map(|x| (x - 5.5).powi(2)).sum::<f64>() / 11.0).sqrt();
        assert!((e.ci95 - 1.96 * sd / 12f64.sqrt()).abs() < 1e-12);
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
        assert_eq!(linear_fit(&[(0.0, 1.0), (1.0, 1.0), (2.0, 1.0)]), None);
    }

    #[test]
    fn iterations_to_reach_by_hand() {
        let r = run_with_returns(&[-5.0, 0.0, 10.0, 8.0, 12.0]);
        // First batch >= 9 is iteration index 2: the 3rd iteration, 3000 steps.
        assert_eq!(r.to_reach(9.0), Some((3.0, 3000.0)));
        assert_eq!(r.to_reach(-5.0), Some((1.0, 1000.0)));
        assert_eq!(r.to_reach(13.0), None);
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
