//! Three-valued verdicts on the paper's claims, decided by the seeds' evidence: a
//! claim **holds** only when the 95% interval over seeds lies on its side (or, for
//! a claim each seed meets or not, a one-sided sign test rejects at α = 0.05),
//! **does not hold** when the interval lies on the other side (or the sign test the
//! other way rejects), and is **inconclusive** otherwise. A claim the runs cannot
//! measure at all (too few iterations, no ratio to take) says so, with the reason.
//!
//! Every finding also keeps, seed by seed, whether that seed's numbers agree with
//! the claim, so a claims row can say "4/5 seeds".

use serde::Serialize;

use super::inference::signs::sign_test;
use super::inference::{Decision, Side};
use super::stats::Estimate;

/// What the evidence says of a claim.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "verdict", content = "reason")]
pub enum Outcome {
    Holds,
    DoesNotHold,
    Inconclusive,
    /// The runs cannot measure it; the reason says why.
    NotMeasured(String),
}

/// A claim's outcome and each seed's (or run's) agreement with it.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    pub outcome: Outcome,
    /// Per seed, in seed order (or per run, for a claim over several experiments'
    /// runs: see `every`): whether its numbers agree with the claim (empty when the
    /// claim is not one seed's at a time).
    pub seeds: Vec<bool>,
    /// What `seeds` counts: "seeds" or "runs".
    pub unit: &'static str,
}

impl Finding {
    /// The mean of `values` (one per seed) is at least `bound`: decided by where the
    /// t interval of the mean lies.
    pub fn at_least(values: &[f64], bound: f64) -> Finding {
        let e = Estimate::of(values);
        Finding {
            outcome: by_interval(&e, bound),
            seeds: values
                .iter()
                .filter(|v| v.is_finite())
                .map(|v| *v >= bound)
                .collect(),
            unit: "seeds",
        }
    }

    /// The mean of `values` is at most `bound`.
    pub fn at_most(values: &[f64], bound: f64) -> Finding {
        let flipped: Vec<f64> = values.iter().map(|v| -v).collect();
        Finding::at_least(&flipped, -bound)
    }

    /// `a` is larger than `b`, seed by seed: the difference a_i - b_i, paired (a
    /// seed's methods meet the same evaluation episodes). `a` and `b` are indexed
    /// by seed, NaN where a seed has no value; a seed missing from either is left
    /// out. Of different lengths, the means are compared as `greater_unpaired`.
    pub fn greater(a: &[f64], b: &[f64]) -> Finding {
        if a.len() != b.len() {
            return Finding::greater_unpaired(a, b);
        }
        let d: Vec<f64> = a
            .iter()
            .zip(b)
            .map(|(x, y)| x - y)
            .filter(|d| d.is_finite())
            .collect();
        let e = Estimate::of(&d);
        Finding {
            outcome: strictly_above(&e, 0.0),
            seeds: d.iter().map(|v| *v > 0.0).collect(),
            unit: "seeds",
        }
    }

    /// The mean of `a` is larger than the mean of `b`, for samples that are not
    /// paired: the half-widths of the two t intervals combined in quadrature (never
    /// narrower than Welch's interval, so it errs towards "inconclusive").
    pub fn greater_unpaired(a: &[f64], b: &[f64]) -> Finding {
        let (ea, eb) = (Estimate::of(a), Estimate::of(b));
        let e = Estimate {
            mean: ea.mean - eb.mean,
            ci95: (ea.ci95 * ea.ci95 + eb.ci95 * eb.ci95).sqrt(),
            n: ea.n.min(eb.n),
        };
        Finding {
            outcome: strictly_above(&e, 0.0),
            seeds: Vec::new(),
            unit: "seeds",
        }
    }

    /// A claim each seed either meets or not (`agree`), judged by the one-sided sign
    /// test ([`sign_test`]) at α = 0.05: holds when so many seeds meet it that half
    /// of them meeting it by chance is rejected (5 of 5, 9 of 10), does not hold
    /// when so few do (0 of 5, 1 of 10); fewer than 5 seeds decide nothing. (The old
    /// ">= 4 of 5" rule has a 19% chance of "holds" when each seed is a coin toss.)
    pub fn per_seed(agree: Vec<bool>) -> Finding {
        let n = agree.len();
        let k = agree.iter().filter(|a| **a).count();
        let outcome = if n == 0 {
            Outcome::NotMeasured("no seed ran".into())
        } else {
            match sign_test(k, n, Side::Greater).decision() {
                Decision::Holds => Outcome::Holds,
                Decision::DoesNotHold => Outcome::DoesNotHold,
                Decision::Inconclusive => Outcome::Inconclusive,
            }
        };
        Finding {
            outcome,
            seeds: agree,
            unit: "seeds",
        }
    }

    /// All of `parts` at once, each about the same seeds: holds when each holds,
    /// does not hold when any does not, not measured when any is not (and none
    /// fails), inconclusive otherwise. A seed agrees when it agrees with every part.
    pub fn all(parts: &[Finding]) -> Finding {
        let mut f = Finding::combine(parts);
        let n = parts.first().map_or(0, |p| p.seeds.len());
        if parts
            .iter()
            .all(|p| p.seeds.len() == n && p.unit == "seeds")
        {
            f.seeds = (0..n).map(|i| parts.iter().all(|p| p.seeds[i])).collect();
        }
        f
    }

    /// All of `parts` at once, each about other runs (one per sweep point, say):
    /// combined as `all`, with the runs' agreement counted over every part's runs.
    pub fn every(parts: &[Finding]) -> Finding {
        let mut f = Finding::combine(parts);
        f.seeds = parts.iter().flat_map(|p| p.seeds.iter().copied()).collect();
        f.unit = "runs";
        f
    }

    /// The outcome of a conjunction, without the seeds.
    fn combine(parts: &[Finding]) -> Finding {
        let outcome = if parts.is_empty() {
            Outcome::NotMeasured("nothing to judge it on".into())
        } else if parts.iter().any(|p| p.outcome == Outcome::DoesNotHold) {
            Outcome::DoesNotHold
        } else if let Some(Outcome::NotMeasured(r)) = parts
            .iter()
            .map(|p| &p.outcome)
            .find(|o| matches!(o, Outcome::NotMeasured(_)))
        {
            Outcome::NotMeasured(r.clone())
        } else if parts.iter().all(|p| p.outcome == Outcome::Holds) {
            Outcome::Holds
        } else {
            Outcome::Inconclusive
        };
        Finding {
            outcome,
            seeds: Vec::new(),
            unit: "seeds",
        }
    }

    pub fn not_measured(reason: impl Into<String>) -> Finding {
        Finding {
            outcome: Outcome::NotMeasured(reason.into()),
            seeds: Vec::new(),
            unit: "seeds",
        }
    }

    /// An outcome that rests on values known only as bounds (seeds censored at the
    /// budget, whose true count is higher) cannot stand where the bounds lean its
    /// way: `toward_holds` censored values that make the claim look better demote a
    /// "holds" to inconclusive, `toward_not` that make it look worse demote a "does
    /// not hold".
    pub fn censored(mut self, toward_holds: usize, toward_not: usize) -> Finding {
        if (toward_holds > 0 && self.outcome == Outcome::Holds)
            || (toward_not > 0 && self.outcome == Outcome::DoesNotHold)
        {
            self.outcome = Outcome::Inconclusive;
        }
        self
    }

    /// "4/5 seeds", when the finding is seed by seed.
    pub fn seeds_agreeing(&self) -> Option<(usize, usize)> {
        (!self.seeds.is_empty())
            .then(|| (self.seeds.iter().filter(|a| **a).count(), self.seeds.len()))
    }
}

/// mean >= bound by the interval: its lower end at or above holds, its upper end
/// below does not hold; no interval (one seed) is inconclusive.
fn by_interval(e: &Estimate, bound: f64) -> Outcome {
    if !e.mean.is_finite() {
        return Outcome::NotMeasured("no seed has a value".into());
    }
    if !e.ci95.is_finite() {
        return Outcome::Inconclusive;
    }
    if e.mean - e.ci95 >= bound {
        Outcome::Holds
    } else if e.mean + e.ci95 < bound {
        Outcome::DoesNotHold
    } else {
        Outcome::Inconclusive
    }
}

/// mean > bound by the interval (a tie of every seed is not "larger").
fn strictly_above(e: &Estimate, bound: f64) -> Outcome {
    if !e.mean.is_finite() {
        return Outcome::NotMeasured("no seed has a value".into());
    }
    if !e.ci95.is_finite() {
        return Outcome::Inconclusive;
    }
    if e.mean - e.ci95 > bound {
        Outcome::Holds
    } else if e.mean + e.ci95 <= bound {
        Outcome::DoesNotHold
    } else {
        Outcome::Inconclusive
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_interval_clear_of_the_bound_decides_and_one_across_it_does_not() {
        // Mean 10, tight: holds for >= 5, does not hold for >= 15.
        let tight = [9.9, 10.0, 10.1, 10.0, 10.0];
        assert_eq!(Finding::at_least(&tight, 5.0).outcome, Outcome::Holds);
        assert_eq!(
            Finding::at_least(&tight, 15.0).outcome,
            Outcome::DoesNotHold
        );
        // Mean 10 but spread over 0..20: the interval covers 5 and 15.
        let wide = [0.0, 20.0, 5.0, 15.0, 10.0];
        assert_eq!(Finding::at_least(&wide, 5.0).outcome, Outcome::Inconclusive);
        assert_eq!(
            Finding::at_least(&wide, 15.0).outcome,
            Outcome::Inconclusive
        );
        assert_eq!(Finding::at_least(&wide, 5.0).seeds_agreeing(), Some((4, 5)));
        assert_eq!(Finding::at_most(&tight, 15.0).outcome, Outcome::Holds);
        // One seed has no interval; none has nothing to measure.
        assert_eq!(
            Finding::at_least(&[10.0], 5.0).outcome,
            Outcome::Inconclusive
        );
        assert!(matches!(
            Finding::at_least(&[], 5.0).outcome,
            Outcome::NotMeasured(_)
        ));
    }

    #[test]
    fn a_larger_mean_is_not_enough_the_paired_difference_decides() {
        // a beats b by 1 on every seed although both spread widely: paired, it holds.
        let b = [0.0, 50.0, 100.0, 150.0, 200.0];
        let a: Vec<f64> = b.iter().map(|x| x + 1.0).collect();
        let f = Finding::greater(&a, &b);
        assert_eq!(f.outcome, Outcome::Holds);
        assert_eq!(f.seeds_agreeing(), Some((5, 5)));
        assert_eq!(Finding::greater(&b, &a).outcome, Outcome::DoesNotHold);
        // A lead on two seeds of three, with one seed the other way, decides nothing.
        let f = Finding::greater(&[10.0, -10.0, 12.0], &[0.0, 0.0, 0.0]);
        assert_eq!(f.outcome, Outcome::Inconclusive);
        assert_eq!(f.seeds_agreeing(), Some((2, 3)));
        // Ties are not "larger".
        assert_eq!(
            Finding::greater(&[1.0, 1.0, 1.0], &[1.0, 1.0, 1.0]).outcome,
            Outcome::DoesNotHold
        );
    }

    #[test]
    fn per_seed_rules_and_conjunctions() {
        // 4 of 5 is p = 6/32 = 0.19 one-sided: not enough.
        assert_eq!(
            Finding::per_seed(vec![true, true, true, true, false]).outcome,
            Outcome::Inconclusive
        );
        // 9 of 10 is p = 11/1024.
        let mut nine = vec![true; 10];
        nine[3] = false;
        assert_eq!(Finding::per_seed(nine).outcome, Outcome::Holds);
        // Two seeds of two are too few for the test (p = 1/4).
        assert_eq!(
            Finding::per_seed(vec![true, true]).outcome,
            Outcome::Inconclusive
        );
        assert_eq!(
            Finding::per_seed(vec![true, true, true, false, false]).outcome,
            Outcome::Inconclusive
        );
        assert_eq!(
            Finding::per_seed(vec![true, false, false, false, false]).outcome,
            Outcome::Inconclusive
        );
        assert_eq!(
            Finding::per_seed(vec![false; 5]).outcome,
            Outcome::DoesNotHold
        );
        let holds = Finding::per_seed(vec![true, true, true, true, true]);
        let unsure = Finding::per_seed(vec![true, true, false, false, true]);
        let fails_all = Finding::per_seed(vec![false; 5]);
        let both = Finding::all(&[holds.clone(), unsure.clone()]);
        assert_eq!(both.outcome, Outcome::Inconclusive);
        assert_eq!(both.seeds, vec![true, true, false, false, true]);
        assert_eq!(
            Finding::all(&[holds.clone(), fails_all]).outcome,
            Outcome::DoesNotHold
        );
        assert_eq!(
            Finding::all(&[holds.clone(), holds.clone()]).outcome,
            Outcome::Holds
        );
        assert!(matches!(
            Finding::all(&[holds.clone(), Finding::not_measured("quick")]).outcome,
            Outcome::NotMeasured(_)
        ));
        // Sweep points, each with every seed meeting it but one point's: the first
        // holds, the second (4 of 5) does not decide; the count is over all 10 runs.
        let a = Finding::per_seed(vec![true; 5]);
        let b = Finding::per_seed(vec![true, false, true, true, true]);
        let e = Finding::every(&[a.clone(), b.clone()]);
        assert_eq!(
            (e.outcome.clone(), e.seeds_agreeing(), e.unit),
            (Outcome::Inconclusive, Some((9, 10)), "runs")
        );
        assert!(matches!(Finding::all(&[]).outcome, Outcome::NotMeasured(_)));
        // Censored values demote only the outcome they lean towards.
        assert_eq!(holds.clone().censored(1, 0).outcome, Outcome::Inconclusive);
        assert_eq!(holds.clone().censored(0, 1).outcome, Outcome::Holds);
        let fails = Finding::per_seed(vec![false; 5]);
        assert_eq!(fails.clone().censored(0, 1).outcome, Outcome::Inconclusive);
        assert_eq!(fails.censored(1, 0).outcome, Outcome::DoesNotHold);
        // A seed missing from one side (NaN) is left out of the pairs.
        let f = Finding::greater(&[2.0, f64::NAN, 3.0, 4.0], &[1.0, 1.0, 2.0, 3.0]);
        assert_eq!(f.seeds_agreeing(), Some((3, 3)));
    }
}
