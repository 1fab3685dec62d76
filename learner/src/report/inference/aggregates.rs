//! Aggregates over runs as rliable computes them (Agarwal et al., 2021), on scores
//! laid out by task, then run (`scores[task][run]`): the interquartile mean, its
//! stratified bootstrap interval (runs resampled within each task), the probability
//! of improvement of one method over another, and performance profiles. The
//! bootstrap is seeded: the same scores give the same interval.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Resamples of every bootstrap interval in the report.
pub const RESAMPLES: usize = 20_000;

/// The interquartile mean of all runs of all tasks: the mean of the middle half,
/// floor(n / 4) values cut at each end (scipy's `trim_mean(x, 0.25)`, which rliable
/// uses).
pub fn iqm(scores: &[Vec<f64>]) -> f64 {
    let mut all: Vec<f64> = scores.iter().flatten().copied().collect();
    if all.is_empty() {
        return f64::NAN;
    }
    all.sort_by(f64::total_cmp);
    let cut = all.len() / 4;
    let middle = &all[cut..all.len() - cut];
    middle.iter().sum::<f64>() / middle.len() as f64
}

/// The mean of all runs of all tasks.
pub fn mean(scores: &[Vec<f64>]) -> f64 {
    let n: usize = scores.iter().map(Vec::len).sum();
    scores.iter().flatten().sum::<f64>() / n as f64
}

/// The `q` quantile of sorted `xs`, interpolated linearly (numpy's default).
fn quantile(xs: &[f64], q: f64) -> f64 {
    let at = q * (xs.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    xs[lo] + (xs[hi] - xs[lo]) * (at - lo as f64)
}

/// Each task's runs drawn again, with replacement, as many as it has.
fn resample(scores: &[Vec<f64>], rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    scores
        .iter()
        .map(|runs| {
            (0..runs.len())
                .map(|_| runs[rng.random_range(0..runs.len())])
                .collect()
        })
        .collect()
}

/// The percentile 95% interval of `statistic` over `resamples` stratified
/// bootstrap resamples of `scores`.
pub fn bootstrap_interval(
    scores: &[Vec<f64>],
    statistic: impl Fn(&[Vec<f64>]) -> f64,
    resamples: usize,
    seed: u64,
) -> (f64, f64) {
    if scores.iter().all(Vec::is_empty) {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut values: Vec<f64> = (0..resamples)
        .map(|_| statistic(&resample(scores, &mut rng)))
        .collect();
    values.sort_by(f64::total_cmp);
    (quantile(&values, 0.025), quantile(&values, 0.975))
}

/// P(X > Y) of a run of method `x` against one of `y` on the same task (ties count
/// one half), averaged over tasks: rliable's probability of improvement, the
/// Mann-Whitney U over n x m.
pub fn probability_of_improvement(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    let per_task: Vec<f64> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| !a.is_empty() && !b.is_empty())
        .map(|(a, b)| {
            let wins: f64 = a
                .iter()
                .flat_map(|u| {
                    b.iter().map(move |v| match u.partial_cmp(v) {
                        Some(std::cmp::Ordering::Greater) => 1.0,
                        Some(std::cmp::Ordering::Equal) => 0.5,
                        _ => 0.0,
                    })
                })
                .sum();
            wins / (a.len() * b.len()) as f64
        })
        .collect();
    per_task.iter().sum::<f64>() / per_task.len() as f64
}

/// The bootstrap interval of the probability of improvement: `x` and `y`
/// resampled independently within each task.
pub fn improvement_interval(
    x: &[Vec<f64>],
    y: &[Vec<f64>],
    resamples: usize,
    seed: u64,
) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut values: Vec<f64> = (0..resamples)
        .map(|_| {
            let (a, b) = (resample(x, &mut rng), resample(y, &mut rng));
            probability_of_improvement(&a, &b)
        })
        .collect();
    values.sort_by(f64::total_cmp);
    (quantile(&values, 0.025), quantile(&values, 0.975))
}

/// The performance profile: for each threshold tau, the share of all runs whose
/// score is above it (rliable's run-score distribution).
pub fn performance_profile(scores: &[Vec<f64>], taus: &[f64]) -> Vec<f64> {
    let all: Vec<f64> = scores.iter().flatten().copied().collect();
    taus.iter()
        .map(|tau| all.iter().filter(|s| *s > tau).count() as f64 / all.len() as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iqm_cuts_a_quarter_at_each_end() {
        // 8 values: 2 cut at each end, the mean of 3, 4, 5, 6.
        let s = vec![vec![8.0, 1.0, 7.0, 2.0], vec![3.0, 6.0, 4.0, 5.0]];
        assert_eq!(iqm(&s), 4.5);
        // 5 values: 1 cut at each end (floor 1.25), the mean of 2, 3, 100.
        assert_eq!(iqm(&[vec![1.0, 2.0, 3.0, 100.0, 1000.0]]), 35.0);
        assert!(iqm(&[vec![]]).is_nan());
    }

    #[test]
    fn probability_of_improvement_by_hand() {
        // x = 1, 3 against y = 2, 3: (0 + 0 + 1 + 0.5) / 4.
        assert_eq!(
            probability_of_improvement(&[vec![1.0, 3.0]], &[vec![2.0, 3.0]]),
            0.375
        );
        // Averaged over two tasks: 1 and 0.
        assert_eq!(
            probability_of_improvement(&[vec![5.0], vec![0.0]], &[vec![1.0], vec![1.0]]),
            0.5
        );
    }

    #[test]
    fn bootstrap_intervals_are_seeded_and_cover_the_estimate() {
        let s = vec![(0..10).map(|i| i as f64).collect::<Vec<_>>()];
        let a = bootstrap_interval(&s, iqm, 2_000, 7);
        assert_eq!(a, bootstrap_interval(&s, iqm, 2_000, 7));
        assert!(a.0 < iqm(&s) && iqm(&s) < a.1, "{a:?}");
        // Every run the same: no spread to show.
        assert_eq!(
            bootstrap_interval(&[vec![2.0; 6]], mean, 500, 1),
            (2.0, 2.0)
        );
        let p = improvement_interval(&s, &[vec![4.5; 10]], 2_000, 3);
        assert!(p.0 < 0.5 && 0.5 < p.1, "{p:?}");
    }

    #[test]
    fn performance_profiles_count_runs_above_each_threshold() {
        let s = vec![vec![0.1, 0.5], vec![0.9, 0.5]];
        assert_eq!(
            performance_profile(&s, &[0.0, 0.5, 0.95]),
            vec![1.0, 0.25, 0.0]
        );
    }
}
