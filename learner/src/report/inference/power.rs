//! How many seeds would decide an inconclusive claim at the effect observed, at
//! two-sided α = 0.05 and power 0.8 (Colas et al., 2018): for a t test on the
//! smallest n whose t quantiles satisfy the normal-approximation formula, for a
//! sign test from the exact binomial power.

use metapolicy_common::math;

use super::distributions::t_quantile;

/// The power every estimate aims at.
pub const POWER: f64 = 0.8;

/// Most seeds an estimate looks for; beyond it, `None` ("more than 1,000").
pub const MAX_SEEDS: usize = 1_000;

/// The smallest n >= 2 with n >= ((t_{1-α/2, dof(n)} + t_{power, dof(n)}) x
/// `ratio`)^2, `ratio` being the standard deviation over the effect.
fn t_seeds(ratio: f64, dof: impl Fn(usize) -> f64, alpha: f64) -> Option<usize> {
    (2..=MAX_SEEDS).find(|&n| {
        let quantiles = t_quantile(1.0 - alpha / 2.0, dof(n)) + t_quantile(POWER, dof(n));
        n as f64 >= (quantiles * ratio).powi(2)
    })
}

/// Pairs a paired t test needs to find a mean difference `effect` with the
/// differences' standard deviation `sd`.
pub fn paired_seeds(effect: f64, sd: f64, alpha: f64) -> Option<usize> {
    match sd / effect.abs() {
        r if r.is_finite() => t_seeds(r, |n| (n - 1) as f64, alpha),
        _ => (sd == 0.0 && effect != 0.0).then_some(2),
    }
}

/// Seeds per method a Welch test needs for a difference `effect` between methods
/// whose seeds' standard deviations are `sd_a` and `sd_b`.
pub fn welch_seeds(effect: f64, sd_a: f64, sd_b: f64, alpha: f64) -> Option<usize> {
    let var = sd_a * sd_a + sd_b * sd_b;
    match var.sqrt() / effect.abs() {
        r if r.is_finite() => t_seeds(r, |n| (2 * n - 2) as f64, alpha),
        _ => (var == 0.0 && effect != 0.0).then_some(2),
    }
}

/// Seeds a two-sided sign test needs when each seed agrees with probability
/// `share`: the smallest n at which the exact test rejects with probability of
/// at least `POWER`. One pass over the binomial per n (a share near one half
/// would otherwise cost minutes).
pub fn sign_seeds(share: f64, alpha: f64) -> Option<usize> {
    if !(share.is_finite() && share != 0.5) {
        return None;
    }
    let p = share.max(1.0 - share);
    let mut ln_fact = vec![0.0f64; MAX_SEEDS + 1];
    for i in 1..=MAX_SEEDS {
        ln_fact[i] = ln_fact[i - 1] + math::ln(i as f64);
    }
    let choose = |n: usize, i: usize| math::exp(ln_fact[n] - ln_fact[i] - ln_fact[n - i]);
    (1..=MAX_SEEDS).find(|&n| {
        // The smallest count whose upper tail under one half rejects two-sided.
        let half = 0.5f64.powi(n as i32);
        let (mut tail, mut k) = (0.0, None);
        for i in (0..=n).rev() {
            tail += choose(n, i) * half;
            if 2.0 * tail > alpha {
                break;
            }
            k = Some(i);
        }
        let Some(k) = k else {
            return false;
        };
        let power: f64 = (k..=n)
            .map(|i| choose(n, i) * p.powi(i as i32) * (1.0 - p).powi((n - i) as i32))
            .sum();
        power >= POWER
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_for_an_effect_of_one_standard_deviation() {
        // d = 1 sd: the normal formula gives (1.96 + 0.84)^2 = 7.85; with t
        // quantiles n = 10 (t_{0.975,9} + t_{0.8,9} = 2.262 + 0.883 = 3.145, 9.9).
        assert_eq!(paired_seeds(1.0, 1.0, 0.05), Some(10));
        // Half a standard deviation needs about four times as many.
        let n = paired_seeds(0.5, 1.0, 0.05).unwrap();
        assert!((33..=35).contains(&n), "{n}");
        assert_eq!(paired_seeds(0.0, 1.0, 0.05), None);
        // Two samples of sd 1: 2 x 7.85 -> 17 per method with t quantiles.
        assert_eq!(welch_seeds(1.0, 1.0, 1.0, 0.05), Some(17));
    }

    #[test]
    fn seeds_for_a_sign_test() {
        // Every seed agreeing: 6 seeds reject two-sided (2/64 = 0.031) for certain.
        assert_eq!(sign_seeds(1.0, 0.05), Some(6));
        let n = sign_seeds(0.8, 0.05).unwrap();
        assert!((20..=40).contains(&n), "{n}");
        assert_eq!(sign_seeds(0.5, 0.05), None);
        // Near one half: ~2,200 seeds, past the largest count looked for, and
        // found so at once.
        assert_eq!(sign_seeds(0.53, 0.05), None);
    }
}
