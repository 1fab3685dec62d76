//! A claim "in every part", judged over its parts: it **holds** when every part's
//! test rejects at α (the intersection-union test: the claim is false when any
//! part is, and each part's own test bounds that error at α, so no adjustment is
//! owed), and **does not hold** when some part's opposite test rejects at its
//! Holm-Bonferroni adjusted p-value (the claim fails when any part fails: a
//! search over m parts, so that one part of twelve on the wrong side by chance
//! does not decide it). The row names the deciding part.

use serde::{Deserialize, Serialize};

use super::{ALPHA, Decision, TestResult};

/// Holm's adjusted p-values, in the parts' order: the i-th smallest p times the
/// number of parts not yet passed (m - i + 1), made non-decreasing, capped at 1. A
/// NaN (a part that could not be tested) counts as 1.
pub fn holm_adjusted(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let clean = |x: f64| if x.is_nan() { 1.0 } else { x };
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| clean(p[a]).total_cmp(&clean(p[b])).then(a.cmp(&b)));
    let mut adjusted = vec![1.0; m];
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * clean(p[i])).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

/// A claim over parts judged together, and which part decided it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Combined {
    pub decision: Decision,
    /// The part that decided: the weakest of those that hold (holds), the strongest
    /// against (does not hold), the weakest of those that do not hold
    /// (inconclusive). `None` with no parts.
    pub deciding_part: Option<usize>,
    /// Holm-adjusted p-values of the parts' tests (for the record: "holds" reads
    /// the raw ones), and of their opposite tests (what "does not hold" reads).
    pub adjusted: Vec<f64>,
    pub adjusted_opposite: Vec<f64>,
}

/// A claim that must hold in every one of `parts`.
pub fn every(parts: &[TestResult]) -> Combined {
    // A NaN (a part that could not be tested) never rejects.
    let raw: Vec<f64> = parts
        .iter()
        .map(|r| if r.p_value.is_nan() { 1.0 } else { r.p_value })
        .collect();
    let adjusted = holm_adjusted(&raw);
    let adjusted_opposite = holm_adjusted(&parts.iter().map(|r| r.p_opposite).collect::<Vec<_>>());
    let argmax = |v: &[f64], keep: &dyn Fn(usize) -> bool| {
        (0..v.len())
            .filter(|&i| keep(i))
            .max_by(|&a, &b| v[a].total_cmp(&v[b]).then(b.cmp(&a)))
    };
    let against = (0..parts.len())
        .filter(|&i| parts[i].side != super::Side::TwoSided && adjusted_opposite[i] < ALPHA)
        .min_by(|&a, &b| adjusted_opposite[a].total_cmp(&adjusted_opposite[b]));
    let (decision, deciding_part) = if parts.is_empty() {
        (Decision::Inconclusive, None)
    } else if let Some(i) = against {
        (Decision::DoesNotHold, Some(i))
    } else if raw.iter().all(|p| *p < ALPHA) {
        (Decision::Holds, argmax(&raw, &|_| true))
    } else {
        (Decision::Inconclusive, argmax(&raw, &|i| raw[i] >= ALPHA))
    };
    Combined {
        decision,
        deciding_part,
        adjusted,
        adjusted_opposite,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::inference::{Side, TestName};

    fn part(p_value: f64, p_opposite: f64) -> TestResult {
        TestResult {
            test: TestName::PairedT,
            side: Side::Greater,
            n: 5,
            estimate: 0.0,
            interval: (f64::NAN, f64::NAN),
            statistic: 0.0,
            p_value,
            p_opposite,
        }
    }

    #[test]
    fn holm_by_hand() {
        // Sorted 0.01, 0.02, 0.03, 0.04 times 4, 3, 2, 1: 0.04, 0.06, 0.06, 0.06.
        let a = holm_adjusted(&[0.03, 0.01, 0.04, 0.02]);
        let want = [0.06, 0.04, 0.06, 0.06];
        for (x, y) in a.iter().zip(want) {
            assert!((x - y).abs() < 1e-12, "{a:?}");
        }
        assert_eq!(holm_adjusted(&[f64::NAN, 0.5]), vec![1.0, 1.0]);
    }

    /// Twelve parts hold; one has its opposite p at 0.02. Alone that would read
    /// "does not hold"; adjusted over the twelve parts it is 0.24, so it decides
    /// nothing, and that part (not holding at 0.98) keeps the claim inconclusive.
    #[test]
    fn one_part_against_at_0_02_of_twelve_does_not_decide() {
        let mut parts = vec![part(0.001, 0.999); 11];
        parts.insert(4, part(0.98, 0.02));
        let c = every(&parts);
        assert!((c.adjusted_opposite[4] - 0.24).abs() < 1e-12);
        assert_eq!(c.decision, Decision::Inconclusive);
        assert_eq!(c.deciding_part, Some(4));
        // At 0.001 against it does decide, and is named.
        parts[4] = part(0.999, 0.001);
        let c = every(&parts);
        assert_eq!(c.decision, Decision::DoesNotHold);
        assert_eq!(c.deciding_part, Some(4));
    }

    #[test]
    fn every_part_must_hold_at_alpha_and_the_weakest_is_named() {
        // 0.02, 0.03, 0.04: each below 0.05, so all hold (Holm's 0.06 for the
        // smallest would wrongly deny it: a conjunction owes no adjustment).
        let c = every(&[part(0.02, 0.9), part(0.04, 0.9), part(0.03, 0.9)]);
        assert_eq!(c.decision, Decision::Holds);
        assert_eq!(c.deciding_part, Some(1));
        // One part at 0.06: inconclusive, and that part named.
        let c = every(&[part(0.001, 0.9), part(0.06, 0.5), part(0.03, 0.9)]);
        assert_eq!(c.decision, Decision::Inconclusive);
        assert_eq!(c.deciding_part, Some(1));
        // A part that could not be tested (NaN) holds nothing.
        let c = every(&[part(0.001, 0.9), part(f64::NAN, f64::NAN)]);
        assert_eq!(c.decision, Decision::Inconclusive);
    }
}
