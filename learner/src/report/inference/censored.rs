//! Times to reach a level, some never reached within a run's budget (right
//! censored: such a time is known only to exceed the budget). A mean of such times
//! is no estimate and a t test on them decides nothing, so:
//!
//! - pairs (same seed and basis set) are compared by their bounds: a pair is
//!   decided only when both bounds agree (a run that reached the level at 40 is
//!   faster than its pair censored at 100; a run censored at 50 against one that
//!   reached it at 80 is undecided), then a sign test in which every undecided pair
//!   counts against the verdict it would help ([`paired_sign`]);
//! - samples that are not pairs by Gehan's rank test, which scores each cross pair
//!   by the same bounds ([`gehan`]);
//! - tables give Kaplan-Meier medians, "> budget" when half the runs never reach it.

use serde::{Deserialize, Serialize};

use super::distributions::{normal_cdf, normal_sf};

use super::signs::sign_test;
use super::{Side, TestName, TestResult};

/// When a run first reached a level: at `Reached(t)`, or `NotBy(budget)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Time {
    Reached(f64),
    /// Not within the budget: the time is greater than it.
    NotBy(f64),
}

impl Time {
    pub fn is_censored(self) -> bool {
        matches!(self, Time::NotBy(_))
    }
}

/// Which of a pair is first, from bounds alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    First,
    Second,
    Tie,
    /// The bounds overlap: either could be first.
    Undecided,
}

/// Whether `a` comes before `b + shift` (`shift` >= 0 is a non-inferiority margin:
/// "a no later than b by more than `shift`"), decided only when the bounds agree.
pub fn order(a: Time, b: Time, shift: f64) -> Order {
    match (a, b) {
        // With a margin, "no later than b + shift" takes in equality.
        (Time::Reached(x), Time::Reached(_)) if shift > 0.0 && x == b_plus(b, shift) => {
            Order::First
        }
        (Time::Reached(x), Time::Reached(y)) => match x.partial_cmp(&(y + shift)) {
            Some(std::cmp::Ordering::Less) => Order::First,
            Some(std::cmp::Ordering::Greater) => Order::Second,
            _ => Order::Tie,
        },
        // b is later than its budget: a at or before it is first.
        (Time::Reached(x), Time::NotBy(budget)) if x <= budget + shift => Order::First,
        (Time::NotBy(budget), Time::Reached(y)) if budget >= y + shift => Order::Second,
        _ => Order::Undecided,
    }
}

/// b's time plus `shift` (b reached).
fn b_plus(b: Time, shift: f64) -> f64 {
    match b {
        Time::Reached(y) | Time::NotBy(y) => y + shift,
    }
}

/// A sign test over censored pairs, with the counts it decided from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CensoredPairs {
    pub result: TestResult,
    pub first: usize,
    pub second: usize,
    pub ties: usize,
    pub undecided: usize,
}

/// The sign test of "a comes before b + shift" (`Side::Greater`: more pairs have a
/// first) over `pairs`, ties left out. Its p-value counts every undecided pair
/// against the claim, its opposite p-value counts them for it: a verdict either
/// way stands whatever the censored runs would have done.
pub fn paired_sign(pairs: &[(Time, Time)], shift: f64, side: Side) -> CensoredPairs {
    let mut counts = [0usize; 4];
    for &(a, b) in pairs {
        counts[order(a, b, shift) as usize] += 1;
    }
    let [first, second, ties, undecided] = counts;
    let n = first + second + undecided;
    let (claim, other) = match side {
        Side::Less => (second, first),
        _ => (first, second),
    };
    let for_claim = sign_test(claim, n, Side::Greater);
    let against = sign_test(other, n, Side::Greater);
    let (p_value, p_opposite) = match side {
        Side::TwoSided => {
            let p = (2.0 * for_claim.p_value.min(against.p_value)).min(1.0);
            (p, p)
        }
        _ => (for_claim.p_value, against.p_value),
    };
    CensoredPairs {
        result: TestResult {
            test: TestName::CensoredSign,
            side,
            n,
            estimate: if first + second == 0 {
                f64::NAN
            } else {
                claim as f64 / (first + second) as f64
            },
            interval: (f64::NAN, f64::NAN),
            statistic: claim as f64,
            p_value,
            p_opposite,
        },
        first,
        second,
        ties,
        undecided,
    }
}

/// Gehan's generalised Wilcoxon test that the times of `a` come before those of
/// `b` (`Side::Greater`), for samples that are not pairs: each cross pair scores
/// +1 or -1 when its bounds decide it, 0 otherwise; the sum over `a` against its
/// permutation variance (Mantel), z on the normal (an approximation at a few
/// seeds: it errs towards inconclusive there).
pub fn gehan(a: &[Time], b: &[Time], side: Side) -> TestResult {
    let pooled: Vec<Time> = a.iter().chain(b).copied().collect();
    let n = pooled.len();
    // U_k: how many of the pool come after k, less how many before it.
    let score = |k: Time| -> f64 {
        pooled
            .iter()
            .map(|&l| match order(k, l, 0.0) {
                Order::First => 1.0,
                Order::Second => -1.0,
                _ => 0.0,
            })
            .sum()
    };
    let scores: Vec<f64> = pooled.iter().map(|&t| score(t)).collect();
    let w: f64 = scores[..a.len()].iter().sum();
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let var = na * nb / (n as f64 * (n as f64 - 1.0)) * scores.iter().map(|u| u * u).sum::<f64>();
    let z = if var > 0.0 { w / var.sqrt() } else { 0.0 };
    let (above, below) = if a.is_empty() || b.is_empty() || var <= 0.0 {
        (f64::NAN, f64::NAN)
    } else {
        (normal_sf(z), normal_cdf(z))
    };
    let (p_value, p_opposite) = side.p_values(above, below);
    TestResult {
        test: TestName::Gehan,
        side,
        n: a.len().min(b.len()),
        estimate: w / (na * nb),
        interval: (f64::NAN, f64::NAN),
        statistic: z,
        p_value,
        p_opposite,
    }
}

/// The Kaplan-Meier estimate's median time: the first time at which at most half
/// the runs are still short of the level; `None` when more than half never reach
/// it (the table says "> budget").
pub fn kaplan_meier_median(times: &[Time]) -> Option<f64> {
    // Events before censorings at the same time (a run censored at t was still
    // short of the level at t).
    let mut sorted: Vec<(f64, bool)> = times
        .iter()
        .map(|t| match *t {
            Time::Reached(x) => (x, true),
            Time::NotBy(b) => (b, false),
        })
        .collect();
    sorted.sort_by(|x, y| x.0.total_cmp(&y.0).then(y.1.cmp(&x.1)));
    let mut at_risk = sorted.len() as f64;
    let mut survival = 1.0;
    let mut i = 0;
    while i < sorted.len() {
        let t = sorted[i].0;
        let same: Vec<bool> = sorted[i..]
            .iter()
            .take_while(|(x, _)| *x == t)
            .map(|(_, e)| *e)
            .collect();
        let events = same.iter().filter(|e| **e).count() as f64;
        if events > 0.0 {
            survival *= 1.0 - events / at_risk;
            if survival <= 0.5 + 1e-12 {
                return Some(t);
            }
        }
        at_risk -= same.len() as f64;
        i += same.len();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::inference::Decision;
    use Time::{NotBy, Reached};

    #[test]
    fn bounds_decide_a_pair_only_when_they_agree() {
        assert_eq!(order(Reached(40.0), NotBy(100.0), 0.0), Order::First);
        assert_eq!(order(Reached(100.0), NotBy(100.0), 0.0), Order::First);
        assert_eq!(order(NotBy(50.0), Reached(80.0), 0.0), Order::Undecided);
        assert_eq!(order(NotBy(100.0), Reached(80.0), 0.0), Order::Second);
        assert_eq!(order(NotBy(100.0), NotBy(100.0), 0.0), Order::Undecided);
        assert_eq!(order(Reached(30.0), Reached(30.0), 0.0), Order::Tie);
        // With a margin of 10: 45 is no later than 40 + 10.
        assert_eq!(order(Reached(45.0), Reached(40.0), 10.0), Order::First);
        assert_eq!(order(NotBy(60.0), Reached(40.0), 10.0), Order::Second);
    }

    /// Ten pairs, the first run of each reaching the level at 20-28; nine of their
    /// pairs reach it at 60-140, one never (censored at 200, which is still after
    /// 25): all ten are decided, ten of ten first, p = 1/1024. A mean over these
    /// times would need a number for the censored run; the bounds do not.
    #[test]
    fn a_censored_case_decided_by_its_bounds() {
        let mut pairs: Vec<(Time, Time)> = (0..9)
            .map(|i| (Reached(20.0 + i as f64), Reached(60.0 + 10.0 * i as f64)))
            .collect();
        pairs.push((Reached(25.0), NotBy(200.0)));
        let r = paired_sign(&pairs, 0.0, Side::Greater);
        assert_eq!((r.first, r.second, r.undecided), (10, 0, 0));
        assert!((r.result.p_value - 1.0 / 1024.0).abs() < 1e-15);
        assert_eq!(r.result.decision(), Decision::Holds);
    }

    /// Five pairs first and five undecided (a censored at 50 against b at 80): with
    /// the undecided counted against it, 5 of 10 agree, p = 0.62; counted for it,
    /// the opposite has 0 of 10: neither verdict stands.
    #[test]
    fn a_censored_case_left_inconclusive_by_its_bounds() {
        let mut pairs = vec![(Reached(10.0), Reached(40.0)); 5];
        pairs.extend(vec![(NotBy(50.0), Reached(80.0)); 5]);
        let r = paired_sign(&pairs, 0.0, Side::Greater);
        assert_eq!((r.first, r.second, r.undecided), (5, 0, 5));
        assert!((r.result.p_value - 638.0 / 1024.0).abs() < 1e-12);
        assert_eq!(r.result.decision(), Decision::Inconclusive);
        // The same pairs, all decided, would hold.
        let decided = vec![(Reached(10.0), Reached(40.0)); 10];
        assert_eq!(
            paired_sign(&decided, 0.0, Side::Greater).result.decision(),
            Decision::Holds
        );
    }

    /// Two samples, every time of a before every time of b (one of b censored).
    #[test]
    fn gehan_by_hand() {
        let a = [Reached(1.0), Reached(2.0), Reached(3.0)];
        let b = [Reached(4.0), Reached(5.0), NotBy(6.0)];
        // Pool 1, 2, 3, 4, 5, >6: U_k = (#after - #before) = 5, 3, 1, -1, -3, -5.
        // W = 5 + 3 + 1 = 9; Var = 3 x 3 / (6 x 5) x (25+9+1+1+9+25) = 21; z = 9 / sqrt 21.
        let r = gehan(&a, &b, Side::Greater);
        assert!((r.statistic - 9.0 / 21f64.sqrt()).abs() < 1e-12);
        // P(Z > 1.9640) = 0.02477.
        assert!((r.p_value - 0.024_77).abs() < 1e-4, "{}", r.p_value);
        assert_eq!(r.decision(), Decision::Holds);
    }

    #[test]
    fn kaplan_meier_medians_by_hand() {
        // 10, 20, 30 reached, two censored at 40: S = 0.8, 0.6, 0.4 at 30.
        let t = [
            Reached(10.0),
            Reached(20.0),
            Reached(30.0),
            NotBy(40.0),
            NotBy(40.0),
        ];
        assert_eq!(kaplan_meier_median(&t), Some(30.0));
        // A censoring early removes a run from the risk set: 5 at risk, one censored
        // at 5; then 10 (S = 3/4), 20 (S = 1/2): the median is 20.
        let t = [
            NotBy(5.0),
            Reached(10.0),
            Reached(20.0),
            NotBy(50.0),
            NotBy(50.0),
        ];
        assert_eq!(kaplan_meier_median(&t), Some(20.0));
        // Three of five never: S stops at 0.6.
        let t = [
            Reached(10.0),
            Reached(20.0),
            NotBy(50.0),
            NotBy(50.0),
            NotBy(50.0),
        ];
        assert_eq!(kaplan_meier_median(&t), None);
    }
}
