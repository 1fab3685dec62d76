//! Three-valued verdicts on the paper's claims, decided by named tests on the
//! seeds' values ([`super::inference`]): a claim is made of parts, each a
//! [`Question`] put to per-seed [`Sample`]s; it **holds** when every part's test
//! rejects its null at the Holm-adjusted level, **does not hold** when some part's
//! opposite test does, and is **inconclusive** otherwise, with the seeds that would
//! decide it. A claim the runs cannot measure (too few iterations, a degenerate
//! reference) says so, with the reason.
//!
//! Every finding keeps its parts, their answers and which part decided, for
//! report.json and `learner report --verify`; and, seed by seed, whether each
//! seed's numbers agree with the claim, so a claims row can say "4/5 seeds".

use serde::Serialize;

use super::inference::Side;
pub use super::judge::{Part, degenerate_reference};
use super::judge::{agreement_by_seed, judge};
use super::question::{Question, Sample, Times};
use super::stats::RunResult;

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

/// A claim's outcome, its parts, and each seed's (or run's) agreement with it.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    pub outcome: Outcome,
    /// Per seed, in seed order (or per run, for a claim over several experiments'
    /// runs: see `every`): whether its numbers agree with the claim (empty when the
    /// claim is not one seed's at a time).
    pub seeds: Vec<bool>,
    /// What `seeds` counts: "seeds" or "runs".
    pub unit: &'static str,
    pub parts: Vec<Part>,
    /// The part that decided (see [`super::inference::multiplicity::every`]),
    /// `None` without parts.
    pub deciding_part: Option<usize>,
    /// Holm-adjusted p-values of the parts (and of their opposite tests).
    pub adjusted: Vec<f64>,
    pub adjusted_opposite: Vec<f64>,
    /// For an inconclusive claim: seeds that would decide its deciding part at the
    /// effect observed (two-sided, its Bonferroni share of α, power 0.8); `None`
    /// where no formula applies or more than 1,000 would be needed.
    pub seeds_needed: Option<usize>,
}

impl Finding {
    /// A claim of one part.
    pub fn of(part: Part) -> Finding {
        if part.result.n == 0 {
            return Finding::not_measured(format!("{}: no seed has a value", part.label));
        }
        let seeds = part.question.agreement();
        Finding::combine(vec![part], None, seeds, "seeds")
    }

    /// The mean of `values` over seeds is at least `bound` (one-sample t).
    pub fn at_least(label: impl Into<String>, values: &Sample, bound: f64) -> Finding {
        Finding::mean(label, values, bound, Side::Greater)
    }

    /// The mean of `values` is at most `bound`.
    pub fn at_most(label: impl Into<String>, values: &Sample, bound: f64) -> Finding {
        Finding::mean(label, values, bound, Side::Less)
    }

    fn mean(label: impl Into<String>, values: &Sample, bound: f64, side: Side) -> Finding {
        let (seeds, kept) = values.finite();
        Finding::of(Part::new(
            label,
            seeds,
            vec![values.from.clone()],
            Question::Mean {
                values: kept,
                bound,
                side,
            },
        ))
    }

    /// `a` is larger than `b`, seed by seed (paired t on a_i - b_i): for runs that
    /// are pairs (same seed, basis set and evaluation episodes).
    pub fn greater(label: impl Into<String>, a: &Sample, b: &Sample) -> Finding {
        Finding::paired_by(label, a, b, |a, b| Question::PairedDifference {
            a,
            b,
            null: 0.0,
            side: Side::Greater,
        })
    }

    /// The mean of `a` is larger than the mean of `b`, for runs that are not pairs
    /// (Welch's t test).
    pub fn greater_unpaired(label: impl Into<String>, a: &Sample, b: &Sample) -> Finding {
        let (a_seeds, a_values) = a.finite();
        let (b_seeds, b_values) = b.finite();
        let mut f = Finding::of(Part::new(
            label,
            a_seeds.into_iter().chain(b_seeds).collect(),
            vec![a.from.clone(), b.from.clone()],
            Question::Difference {
                a: a_values,
                b: b_values,
                null: 0.0,
                side: Side::Greater,
            },
        ));
        f.seeds.clear();
        f
    }

    /// `a` is no worse than `b` by `margin` or more (non-inferiority), paired.
    pub fn no_worse(label: impl Into<String>, a: &Sample, b: &Sample, margin: f64) -> Finding {
        Finding::paired_by(label, a, b, |a, b| Question::NoWorse {
            a,
            b,
            margin,
            paired: true,
        })
    }

    /// `a` and `b` differ by less than `margin`, seed by seed (two one-sided tests).
    pub fn equivalent(label: impl Into<String>, a: &Sample, b: &Sample, margin: f64) -> Finding {
        Finding::paired_by(label, a, b, |a, b| Question::Equivalent { a, b, margin })
    }

    /// The paired question `ask` makes of the values `a` and `b` have for the
    /// same seeds.
    fn paired_by(
        label: impl Into<String>,
        a: &Sample,
        b: &Sample,
        ask: impl FnOnce(Vec<f64>, Vec<f64>) -> Question,
    ) -> Finding {
        let (seeds, x, y) = a.paired(b);
        Finding::of(Part::new(
            label,
            seeds,
            vec![a.from.clone(), b.from.clone()],
            ask(x, y),
        ))
    }

    /// A claim each run of `runs` either meets or not (`agree`, in the runs'
    /// order), judged by the one-sided sign test at α = 0.05: holds when so many
    /// seeds meet it that half of them meeting it by chance is rejected (5 of 5, 9
    /// of 10), does not hold when so few do (0 of 5, 1 of 10); fewer than 5 seeds
    /// decide nothing.
    pub fn per_seed(label: impl Into<String>, runs: &[RunResult], agree: Vec<bool>) -> Finding {
        let seeds = runs.iter().map(|r| r.seed).collect();
        if agree.is_empty() {
            return Finding::not_measured("no seed ran");
        }
        Finding::of(Part::new(
            label,
            seeds,
            Vec::new(),
            Question::EachSeed { agree },
        ))
    }

    /// Times to a level, pairs: `a` reaches it before `b` + `shift` (`Less`:
    /// after), decided pair by pair only where both bounds agree.
    pub fn sooner_paired(
        label: impl Into<String>,
        a: &Times,
        b: &Times,
        shift: f64,
        side: Side,
    ) -> Finding {
        let (seeds, x, y) = a.paired(b);
        Finding::of(Part::new(
            label,
            seeds,
            vec![a.from.clone(), b.from.clone()],
            Question::SoonerPaired {
                a: x,
                b: y,
                shift,
                side,
            },
        ))
    }

    /// Times to a level, not pairs: `a`'s come before `b`'s (Gehan's test).
    pub fn sooner(label: impl Into<String>, a: &Times, b: &Times, side: Side) -> Finding {
        let mut f = Finding::of(Part::new(
            label,
            a.seeds.iter().chain(&b.seeds).copied().collect(),
            vec![a.from.clone(), b.from.clone()],
            Question::Sooner {
                a: a.times.clone(),
                b: b.times.clone(),
                side,
            },
        ));
        f.seeds.clear();
        f
    }

    /// All of `parts` at once, each about the same seeds: Holm-Bonferroni over
    /// every part's test (see [`judge`]). Not measured when any part is not (and
    /// none fails). A seed agrees when it agrees with every part.
    pub fn all(parts: Vec<Finding>) -> Finding {
        let seeds = if parts
            .iter()
            .all(|p| !p.seeds.is_empty() && p.unit == "seeds")
        {
            let all: Vec<Part> = parts.iter().flat_map(|p| p.parts.iter().cloned()).collect();
            agreement_by_seed(&all)
        } else {
            Vec::new()
        };
        Finding::join(parts, seeds, "seeds")
    }

    /// All of `parts` at once, each about other runs (one per sweep point, say):
    /// combined as `all`, with the runs' agreement counted over every part's runs.
    pub fn every(parts: Vec<Finding>) -> Finding {
        let seeds = parts.iter().flat_map(|p| p.seeds.iter().copied()).collect();
        Finding::join(parts, seeds, "runs")
    }

    fn join(parts: Vec<Finding>, seeds: Vec<bool>, unit: &'static str) -> Finding {
        if parts.is_empty() {
            return Finding::not_measured("nothing to judge it on");
        }
        let unmeasured = parts.iter().find_map(|p| match &p.outcome {
            Outcome::NotMeasured(r) => Some(r.clone()),
            _ => None,
        });
        let all: Vec<Part> = parts.into_iter().flat_map(|p| p.parts).collect();
        Finding::combine(all, unmeasured, seeds, unit)
    }

    /// The outcome of `parts` by Holm-Bonferroni; `unmeasured`, a part that could
    /// not be measured, makes it "not measured" unless another part fails.
    fn combine(
        parts: Vec<Part>,
        unmeasured: Option<String>,
        seeds: Vec<bool>,
        unit: &'static str,
    ) -> Finding {
        let judged = judge(&parts, unmeasured.as_deref());
        Finding {
            outcome: judged.outcome,
            seeds,
            unit,
            parts,
            deciding_part: judged.deciding_part,
            adjusted: judged.adjusted,
            adjusted_opposite: judged.adjusted_opposite,
            seeds_needed: judged.seeds_needed,
        }
    }

    pub fn not_measured(reason: impl Into<String>) -> Finding {
        Finding {
            outcome: Outcome::NotMeasured(reason.into()),
            seeds: Vec::new(),
            unit: "seeds",
            parts: Vec::new(),
            deciding_part: None,
            adjusted: Vec::new(),
            adjusted_opposite: Vec::new(),
            seeds_needed: None,
        }
    }

    /// "4/5 seeds", when the finding is seed by seed.
    pub fn seeds_agreeing(&self) -> Option<(usize, usize)> {
        (!self.seeds.is_empty())
            .then(|| (self.seeds.iter().filter(|a| **a).count(), self.seeds.len()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::inference::censored::Time;
    use crate::report::stats::tests::run_with_returns;

    fn sample(values: &[f64]) -> Sample {
        Sample {
            seeds: (0..values.len() as u64).collect(),
            values: values.to_vec(),
            from: None,
        }
    }

    #[test]
    fn a_mean_clear_of_the_bound_decides_and_one_across_it_does_not() {
        // Mean 10, tight: holds for >= 5, does not hold for >= 15.
        let tight = sample(&[9.9, 10.0, 10.1, 10.0, 10.0]);
        assert_eq!(Finding::at_least("x", &tight, 5.0).outcome, Outcome::Holds);
        assert_eq!(
            Finding::at_least("x", &tight, 15.0).outcome,
            Outcome::DoesNotHold
        );
        // Mean 10 but spread over 0..20: t = 5 / (7.9 / sqrt 5) = 1.41 against
        // t(4) = 2.13 one-sided: inconclusive both ways.
        let wide = sample(&[0.0, 20.0, 5.0, 15.0, 10.0]);
        let f = Finding::at_least("x", &wide, 5.0);
        assert_eq!(f.outcome, Outcome::Inconclusive);
        assert_eq!(f.seeds_agreeing(), Some((4, 5)));
        // The effect 5 at sd 7.9 needs ~18 seeds two-sided at power 0.8.
        let needed = f.seeds_needed.unwrap();
        assert!((16..=22).contains(&needed), "{needed}");
        assert_eq!(
            Finding::at_least("x", &wide, 15.0).outcome,
            Outcome::Inconclusive
        );
        assert_eq!(Finding::at_most("x", &tight, 15.0).outcome, Outcome::Holds);
        // One seed has no test; none has nothing to measure.
        assert_eq!(
            Finding::at_least("x", &sample(&[10.0]), 5.0).outcome,
            Outcome::Inconclusive
        );
        assert!(matches!(
            Finding::at_least("x", &sample(&[f64::NAN]), 5.0).outcome,
            Outcome::NotMeasured(_)
        ));
    }

    #[test]
    fn a_larger_mean_is_not_enough_the_paired_difference_decides() {
        // a beats b by 1 on every seed although both spread widely: paired, it holds.
        let b = sample(&[0.0, 50.0, 100.0, 150.0, 200.0]);
        let a = sample(&[1.0, 51.0, 101.0, 151.0, 201.0]);
        let f = Finding::greater("a > b", &a, &b);
        assert_eq!(f.outcome, Outcome::Holds);
        assert_eq!(f.seeds_agreeing(), Some((5, 5)));
        assert_eq!(
            f.parts[0].result.test,
            crate::report::inference::TestName::PairedT
        );
        assert_eq!(
            Finding::greater("b > a", &b, &a).outcome,
            Outcome::DoesNotHold
        );
        // Not pairs, Welch's test sees the spread and decides nothing.
        assert_eq!(
            Finding::greater_unpaired("a > b", &a, &b).outcome,
            Outcome::Inconclusive
        );
        // A lead on two seeds of three, with one seed the other way, decides nothing.
        let f = Finding::greater(
            "x",
            &sample(&[10.0, -10.0, 12.0]),
            &sample(&[0.0, 0.0, 0.0]),
        );
        assert_eq!(f.outcome, Outcome::Inconclusive);
        assert_eq!(f.seeds_agreeing(), Some((2, 3)));
        // Ties are not "larger": the equal case is no evidence either way.
        let ones = sample(&[1.0, 1.0, 1.0]);
        assert_eq!(
            Finding::greater("x", &ones, &ones).outcome,
            Outcome::Inconclusive
        );
        // A seed missing from one side (NaN) is left out of the pairs.
        let f = Finding::greater(
            "x",
            &sample(&[2.0, f64::NAN, 3.0, 4.0]),
            &sample(&[1.0, 1.0, 2.0, 3.0]),
        );
        assert_eq!(f.seeds_agreeing(), Some((3, 3)));
        assert_eq!(f.parts[0].seeds, vec![0, 2, 3]);
    }

    #[test]
    fn no_worse_and_equivalent_within_a_margin() {
        // a trails b by 1 +- 0.1 on five seeds.
        let b = sample(&[10.0, 20.0, 30.0, 40.0, 50.0]);
        let a = sample(&[9.0, 19.1, 28.9, 39.0, 49.0]);
        assert_eq!(Finding::no_worse("x", &a, &b, 2.0).outcome, Outcome::Holds);
        assert_eq!(
            Finding::no_worse("x", &a, &b, 0.5).outcome,
            Outcome::DoesNotHold
        );
        assert_eq!(
            Finding::equivalent("x", &a, &b, 2.0).outcome,
            Outcome::Holds
        );
        assert_eq!(
            Finding::equivalent("x", &a, &b, 0.5).outcome,
            Outcome::DoesNotHold
        );
    }

    #[test]
    fn per_seed_claims_and_conjunctions_by_holm() {
        let runs: Vec<RunResult> = (0..5)
            .map(|s| RunResult {
                seed: s,
                ..run_with_returns(&[0.0])
            })
            .collect();
        let seeds = |v: &[bool]| Finding::per_seed("x", &runs[..v.len()], v.to_vec());
        // 4 of 5 is p = 6/32 = 0.19 one-sided: not enough.
        assert_eq!(
            seeds(&[true, true, true, true, false]).outcome,
            Outcome::Inconclusive
        );
        assert_eq!(seeds(&[false; 5]).outcome, Outcome::DoesNotHold);
        assert_eq!(seeds(&[true, true]).outcome, Outcome::Inconclusive);
        let holds = seeds(&[true; 5]);
        let unsure = seeds(&[true, true, false, false, true]);
        let both = Finding::all(vec![holds.clone(), unsure.clone()]);
        assert_eq!(both.outcome, Outcome::Inconclusive);
        assert_eq!(both.seeds, vec![true, true, false, false, true]);
        assert_eq!(both.deciding_part, Some(1));
        assert!(both.seeds_needed.is_some());
        // 0 of 5 is p = 1/32 against; over two parts Holm asks twice that: 0.0625.
        assert_eq!(
            Finding::all(vec![holds.clone(), seeds(&[false; 5])]).outcome,
            Outcome::Inconclusive
        );
        // 5 of 5 is p = 1/32 = 0.031: alone it holds, and both parts of a
        // conjunction at 0.031 hold it too (intersection-union), though Holm's
        // record of them says 0.0625.
        assert_eq!(holds.outcome, Outcome::Holds);
        let twice = Finding::all(vec![holds.clone(), holds.clone()]);
        assert_eq!(twice.outcome, Outcome::Holds);
        assert!((twice.adjusted[0] - 0.0625).abs() < 1e-12);
        assert!(matches!(
            Finding::all(vec![holds.clone(), Finding::not_measured("quick")]).outcome,
            Outcome::NotMeasured(_)
        ));
        let e = Finding::every(vec![holds.clone(), unsure]);
        assert_eq!(
            (e.outcome.clone(), e.seeds_agreeing(), e.unit),
            (Outcome::Inconclusive, Some((8, 10)), "runs")
        );
        assert!(matches!(
            Finding::all(vec![]).outcome,
            Outcome::NotMeasured(_)
        ));
    }

    #[test]
    fn censored_times_are_decided_by_their_bounds() {
        let times = |t: Vec<Time>| Times {
            seeds: (0..t.len() as u64).collect(),
            times: t,
            from: None,
        };
        // a reaches the level at 40-60; every b never does by its budget of 100:
        // each pair is decided by its bounds (a is first), 5 of 5.
        let a = vec![
            Time::Reached(40.0),
            Time::Reached(50.0),
            Time::Reached(45.0),
            Time::Reached(60.0),
            Time::Reached(55.0),
        ];
        let b = vec![Time::NotBy(100.0); 5];
        let f = Finding::sooner_paired("x", &times(a.clone()), &times(b), 0.0, Side::Greater);
        assert_eq!(f.outcome, Outcome::Holds);
        // Censored at 30, below a's times: nothing is known of any pair.
        let early = vec![Time::NotBy(30.0); 5];
        let f = Finding::sooner_paired("x", &times(a), &times(early), 0.0, Side::Greater);
        assert_eq!(f.outcome, Outcome::Inconclusive);
        assert_eq!(f.seeds_agreeing(), Some((0, 5)));
    }
}
