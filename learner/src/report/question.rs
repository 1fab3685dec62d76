//! A claim's part as a question put to per-seed values: which test answers it and
//! on which values, kept in report.json so that `learner report --verify` can put
//! it again from the file alone (issue 30).
//!
//! The values a question reads are [`Sample`]s: one value per seed, each sample
//! naming the run field it came from when it is one (a [`Cite`]), so that the
//! check can also find the value in report.json's `runs`. Paired questions pair by
//! seed, never by position, and leave out a seed missing from either side.

use serde::{Deserialize, Serialize};

use super::evidence::RunRecord;
use super::inference::censored::{Time, gehan, paired_sign};
use super::inference::means::{
    one_sample_t, paired_equivalent, paired_non_inferior, paired_t, slope_t, welch,
    welch_non_inferior,
};
use super::inference::power::{paired_seeds, sign_seeds, welch_seeds};
use super::inference::signs::sign_test;
use super::inference::{Side, TestResult};
use super::stats::RunResult;

/// Where a sample's values are in report.json's `runs`: experiment `experiment`,
/// field `field` of each seed's record (see [`RunRecord::field`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cite {
    pub experiment: String,
    pub field: String,
}

/// One value per seed, in seed order.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Sample {
    pub seeds: Vec<u64>,
    pub values: Vec<f64>,
    /// The run field the values are, or `None` for values derived from several
    /// (a scaled return, a difference of levels).
    pub from: Option<Cite>,
}

impl Sample {
    /// Field `field` of every run of `experiment` (see [`RunRecord::field`]).
    pub fn of(experiment: &str, runs: &[RunResult], field: &str) -> Sample {
        let records: Vec<RunRecord> = runs.iter().map(|r| RunRecord::of(experiment, r)).collect();
        Sample {
            seeds: runs.iter().map(|r| r.seed).collect(),
            values: records
                .iter()
                .map(|r| r.field(field).unwrap_or(f64::NAN))
                .collect(),
            from: Some(Cite {
                experiment: experiment.into(),
                field: field.into(),
            }),
        }
    }

    /// Values computed from the runs' numbers rather than read from one field.
    pub fn derived(runs: &[RunResult], values: Vec<f64>) -> Sample {
        Sample {
            seeds: runs.iter().map(|r| r.seed).collect(),
            values,
            from: None,
        }
    }

    /// Every value times `k` (derived).
    pub fn scaled(&self, k: f64) -> Sample {
        Sample {
            seeds: self.seeds.clone(),
            values: self.values.iter().map(|v| k * v).collect(),
            from: None,
        }
    }

    /// The seeds with a finite value, and their values.
    pub fn finite(&self) -> (Vec<u64>, Vec<f64>) {
        self.seeds
            .iter()
            .zip(&self.values)
            .filter(|(_, v)| v.is_finite())
            .map(|(s, v)| (*s, *v))
            .unzip()
    }

    /// The seeds both samples have a finite value for, and the two values of each.
    pub fn paired(&self, other: &Sample) -> (Vec<u64>, Vec<f64>, Vec<f64>) {
        let (seeds, values) = self.finite();
        let (other_seeds, other_values) = other.finite();
        let mut out = (Vec::new(), Vec::new(), Vec::new());
        for (s, v) in seeds.iter().zip(values) {
            if let Some(k) = other_seeds.iter().position(|o| o == s) {
                out.0.push(*s);
                out.1.push(v);
                out.2.push(other_values[k]);
            }
        }
        out
    }

    pub fn mean(&self) -> f64 {
        let (_, v) = self.finite();
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// One time to a level per seed, in seed order (see [`super::evidence::time_to_level`]).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Times {
    pub seeds: Vec<u64>,
    pub times: Vec<Time>,
    /// The run field the times are (`levels.NAME.iterations` or
    /// `levels.NAME.env_steps`), or `None` when derived.
    pub from: Option<Cite>,
}

impl Times {
    /// Every time (and budget) times `k` (derived).
    pub fn scaled(&self, k: f64) -> Times {
        let scale = |t: &Time| match *t {
            Time::Reached(x) => Time::Reached(k * x),
            Time::NotBy(b) => Time::NotBy(k * b),
        };
        Times {
            seeds: self.seeds.clone(),
            times: self.times.iter().map(scale).collect(),
            from: None,
        }
    }

    /// The seeds both have, and the two times of each.
    pub fn paired(&self, other: &Times) -> (Vec<u64>, Vec<Time>, Vec<Time>) {
        let mut out = (Vec::new(), Vec::new(), Vec::new());
        for (s, t) in self.seeds.iter().zip(&self.times) {
            if let Some(k) = other.seeds.iter().position(|o| o == s) {
                out.0.push(*s);
                out.1.push(*t);
                out.2.push(other.times[k]);
            }
        }
        out
    }

    /// How many never reached the level.
    pub fn censored(&self) -> usize {
        self.times.iter().filter(|t| t.is_censored()).count()
    }
}

/// A question and the values it reads, as report.json records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "asks", rename_all = "snake_case")]
pub enum Question {
    /// Is the mean of `values` above (`Greater`) or below (`Less`) `bound`? The
    /// one-sample t test.
    Mean {
        values: Vec<f64>,
        bound: f64,
        side: Side,
    },
    /// Is a - b, seed by seed, above (below) `null`? The paired t test.
    PairedDifference {
        a: Vec<f64>,
        b: Vec<f64>,
        null: f64,
        side: Side,
    },
    /// Is mean(a) - mean(b) above (below) `null`, a and b not pairs? Welch's test.
    Difference {
        a: Vec<f64>,
        b: Vec<f64>,
        null: f64,
        side: Side,
    },
    /// Is a no worse than b by `margin` or more (higher is better)? One one-sided
    /// test against -margin, paired or Welch.
    NoWorse {
        a: Vec<f64>,
        b: Vec<f64>,
        margin: f64,
        paired: bool,
    },
    /// Is a - b, seed by seed, within ±`margin`? Two one-sided tests.
    Equivalent {
        a: Vec<f64>,
        b: Vec<f64>,
        margin: f64,
    },
    /// Does `y` grow (`Greater`) with `x` over the runs? The slope's t test.
    Slope {
        x: Vec<f64>,
        y: Vec<f64>,
        side: Side,
    },
    /// Does each seed meet it? The sign test, one-sided.
    EachSeed { agree: Vec<bool> },
    /// Does a reach the level before b + `shift`, pair by pair (`Less`: after)?
    /// The censored sign test: a pair counts only when its bounds agree.
    SoonerPaired {
        a: Vec<Time>,
        b: Vec<Time>,
        shift: f64,
        side: Side,
    },
    /// Does a reach the level before b, not pairs? Gehan's rank test.
    Sooner {
        a: Vec<Time>,
        b: Vec<Time>,
        side: Side,
    },
}

impl Question {
    /// The test's answer.
    pub fn answer(&self) -> TestResult {
        let diff =
            |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x - y).collect() };
        match self {
            Question::Mean {
                values,
                bound,
                side,
            } => one_sample_t(values, *bound, *side),
            Question::PairedDifference { a, b, null, side } => paired_t(&diff(a, b), *null, *side),
            Question::Difference { a, b, null, side } => welch(a, b, *null, *side),
            Question::NoWorse {
                a,
                b,
                margin,
                paired: true,
            } => paired_non_inferior(&diff(a, b), *margin),
            Question::NoWorse {
                a,
                b,
                margin,
                paired: false,
            } => welch_non_inferior(a, b, *margin),
            Question::Equivalent { a, b, margin } => paired_equivalent(&diff(a, b), *margin),
            Question::EachSeed { agree } => sign_test(
                agree.iter().filter(|a| **a).count(),
                agree.len(),
                Side::Greater,
            ),
            Question::SoonerPaired { a, b, shift, side } => {
                let pairs: Vec<(Time, Time)> = a.iter().copied().zip(b.iter().copied()).collect();
                paired_sign(&pairs, *shift, *side).result
            }
            Question::Sooner { a, b, side } => gehan(a, b, *side),
            Question::Slope { x, y, side } => slope_t(x, y, *side),
        }
    }

    /// Whether each seed agrees with the claim, where the question is one seed's
    /// at a time (empty for samples that are not pairs).
    pub fn agreement(&self) -> Vec<bool> {
        let by_pair = |a: &[f64], b: &[f64], null: f64, side: Side| -> Vec<bool> {
            a.iter()
                .zip(b)
                .map(|(x, y)| match side {
                    Side::Less => x - y < null,
                    _ => x - y > null,
                })
                .collect()
        };
        match self {
            Question::Mean {
                values,
                bound,
                side,
            } => values
                .iter()
                .map(|v| match side {
                    Side::Less => v <= bound,
                    _ => v >= bound,
                })
                .collect(),
            Question::PairedDifference { a, b, null, side } => by_pair(a, b, *null, *side),
            Question::NoWorse {
                a,
                b,
                margin,
                paired: true,
            } => by_pair(a, b, -margin, Side::Greater),
            Question::Equivalent { a, b, margin } => a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs() < *margin)
                .collect(),
            Question::EachSeed { agree } => agree.clone(),
            Question::SoonerPaired { a, b, shift, side } => a
                .iter()
                .zip(b)
                .map(|(x, y)| {
                    let o = super::inference::censored::order(*x, *y, *shift);
                    use super::inference::censored::Order;
                    match side {
                        Side::Less => o == Order::Second,
                        _ => o == Order::First,
                    }
                })
                .collect(),
            _ => Vec::new(),
        }
    }

    /// Seeds that would decide the question at the effect observed (two-sided
    /// `alpha`, power 0.8), where a formula exists; `None` otherwise or beyond
    /// 1,000.
    pub fn seeds_needed(&self, alpha: f64) -> Option<usize> {
        let sd = |v: &[f64]| {
            let n = v.len() as f64;
            let m = v.iter().sum::<f64>() / n;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let diff =
            |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x - y).collect() };
        let share =
            |agree: &[bool]| agree.iter().filter(|a| **a).count() as f64 / agree.len() as f64;
        match self {
            Question::Mean { values, bound, .. } if values.len() >= 2 => {
                paired_seeds(mean(values) - bound, sd(values), alpha)
            }
            Question::PairedDifference { a, b, null, .. } if a.len() >= 2 => {
                let d = diff(a, b);
                paired_seeds(mean(&d) - null, sd(&d), alpha)
            }
            Question::NoWorse {
                a,
                b,
                margin,
                paired: true,
            } if a.len() >= 2 => {
                let d = diff(a, b);
                paired_seeds(mean(&d) + margin, sd(&d), alpha)
            }
            Question::Difference { a, b, null, .. } if a.len() >= 2 && b.len() >= 2 => {
                welch_seeds(mean(a) - mean(b) - null, sd(a), sd(b), alpha)
            }
            Question::NoWorse {
                a,
                b,
                margin,
                paired: false,
            } if a.len() >= 2 && b.len() >= 2 => {
                welch_seeds(mean(a) - mean(b) + margin, sd(a), sd(b), alpha)
            }
            Question::EachSeed { agree } if !agree.is_empty() => sign_seeds(share(agree), alpha),
            // The share of decided pairs that go the claim's way (an undecided
            // pair is no evidence either way for the estimate).
            Question::SoonerPaired { a, b, shift, side } => {
                let (mut first, mut second) = (0usize, 0usize);
                for (x, y) in a.iter().zip(b) {
                    match super::inference::censored::order(*x, *y, *shift) {
                        super::inference::censored::Order::First => first += 1,
                        super::inference::censored::Order::Second => second += 1,
                        _ => {}
                    }
                }
                let (claim, other) = match side {
                    Side::Less => (second, first),
                    _ => (first, second),
                };
                (claim + other > 0)
                    .then(|| sign_seeds(claim as f64 / (claim + other) as f64, alpha))
                    .flatten()
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seeds: &[u64], values: &[f64]) -> Sample {
        Sample {
            seeds: seeds.to_vec(),
            values: values.to_vec(),
            from: None,
        }
    }

    #[test]
    fn pairs_are_made_by_seed_and_skip_a_seed_missing_from_either() {
        let a = sample(&[0, 1, 2, 3], &[1.0, f64::NAN, 3.0, 4.0]);
        let b = sample(&[3, 2, 0], &[30.0, 20.0, 0.5]);
        let (seeds, x, y) = a.paired(&b);
        assert_eq!(seeds, vec![0, 2, 3]);
        assert_eq!(
            (x.clone(), y.clone()),
            (vec![1.0, 3.0, 4.0], vec![0.5, 20.0, 30.0])
        );
        let q = Question::PairedDifference {
            a: x,
            b: y,
            null: 0.0,
            side: Side::Greater,
        };
        assert_eq!(q.agreement(), vec![true, false, false]);
    }

    #[test]
    fn a_question_survives_report_json_and_answers_the_same() {
        let q = Question::SoonerPaired {
            a: vec![Time::Reached(40.0), Time::NotBy(50.0)],
            b: vec![Time::NotBy(100.0), Time::Reached(80.0)],
            shift: 0.0,
            side: Side::Greater,
        };
        let text = serde_json::to_string(&q).unwrap();
        let back: Question = serde_json::from_str(&text).unwrap();
        assert_eq!(back, q);
        assert_eq!(
            serde_json::to_value(back.answer()).unwrap(),
            serde_json::to_value(q.answer()).unwrap()
        );
        // The first pair is decided by its bounds, the second is not.
        assert_eq!(q.agreement(), vec![true, false]);
    }

    #[test]
    fn seeds_needed_grow_as_the_effect_shrinks() {
        let q = |shift: f64| Question::Mean {
            values: [1.0, 2.0, 3.0, 4.0, 5.0]
                .iter()
                .map(|v| v + shift)
                .collect(),
            bound: 0.0,
            side: Side::Greater,
        };
        let (near, far) = (q(-2.5).seeds_needed(0.05), q(0.0).seeds_needed(0.05));
        assert!(near.unwrap() > far.unwrap(), "{near:?} {far:?}");
        // No effect at all: no number of seeds decides it.
        assert_eq!(q(-3.0).seeds_needed(0.05), None);
    }
}
