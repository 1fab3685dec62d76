//! The sign test: of `n` seeds (ties left out), `k` agree with a claim; under the
//! null each agrees with probability one half. Exact binomial tails, so that a claim
//! of 5 seeds is judged by what 5 seeds can show: 5 of 5 agreeing gives p = 1/32
//! one-sided, and a two-sided test cannot reach p < 0.05 at all (2/32).

use metapolicy_common::math;

use super::{Side, TestName, TestResult};

/// P(X >= k) for X ~ Binomial(n, 1/2), summed exactly (n up to a few thousand).
pub fn upper_tail(k: usize, n: usize) -> f64 {
    if k == 0 {
        return 1.0;
    }
    if k > n {
        return 0.0;
    }
    // log C(n, i) - n log 2, summed from the largest term down.
    let ln_choose = |i: usize| ln_factorial(n) - ln_factorial(i) - ln_factorial(n - i);
    let ln_half_n = n as f64 * std::f64::consts::LN_2;
    (k..=n)
        .map(|i| math::exp(ln_choose(i) - ln_half_n))
        .sum::<f64>()
        .min(1.0)
}

/// ln(n!), summed.
pub(super) fn ln_factorial(n: usize) -> f64 {
    (2..=n).map(|i| math::ln(i as f64)).sum()
}

/// The sign test of `agree` of `n` seeds agreeing with a claim (`Side::Greater`:
/// more than half agree). The estimate is the share that agrees, the statistic the
/// count; no interval (NaN: the table gives the share's).
pub fn sign_test(agree: usize, n: usize, side: Side) -> TestResult {
    let against = n - agree.min(n);
    let (above, below) = (upper_tail(agree, n), upper_tail(against, n));
    let (p_value, p_opposite) = side.p_values(above, below);
    TestResult {
        test: TestName::Sign,
        side,
        n,
        estimate: if n == 0 {
            f64::NAN
        } else {
            agree as f64 / n as f64
        },
        interval: (f64::NAN, f64::NAN),
        statistic: agree as f64,
        p_value: if n == 0 { f64::NAN } else { p_value },
        p_opposite: if n == 0 { f64::NAN } else { p_opposite },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::inference::Decision;

    #[test]
    fn binomial_tails_by_hand() {
        assert_eq!(upper_tail(5, 5), 1.0 / 32.0);
        // P(X >= 4 | 5) = (5 + 1) / 32: the old ">= 4 of 5" rule's 0.19.
        assert!((upper_tail(4, 5) - 6.0 / 32.0).abs() < 1e-15);
        // P(X >= 8 | 10) = (45 + 10 + 1) / 1024.
        assert!((upper_tail(8, 10) - 56.0 / 1024.0).abs() < 1e-15);
        assert_eq!(upper_tail(0, 10), 1.0);
        assert_eq!(upper_tail(11, 10), 0.0);
    }

    #[test]
    fn five_seeds_decide_only_one_sided_and_only_unanimously() {
        assert_eq!(sign_test(5, 5, Side::Greater).decision(), Decision::Holds);
        assert_eq!(
            sign_test(4, 5, Side::Greater).decision(),
            Decision::Inconclusive
        );
        assert_eq!(
            sign_test(0, 5, Side::Greater).decision(),
            Decision::DoesNotHold
        );
        assert_eq!(
            sign_test(5, 5, Side::TwoSided).decision(),
            Decision::Inconclusive
        );
        // 9 of 10: (10 + 1) / 1024 = 0.0107.
        let r = sign_test(9, 10, Side::Greater);
        assert!((r.p_value - 11.0 / 1024.0).abs() < 1e-15);
        assert_eq!(r.decision(), Decision::Holds);
        assert!(sign_test(0, 0, Side::Greater).p_value.is_nan());
    }
}
