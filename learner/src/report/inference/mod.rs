//! The report's statistical tests, each defined once, which every claim is judged
//! by (issue 30): a reviewer can name the test behind a verdict and recompute it
//! from the per-seed values in report.json.
//!
//! - [`means`]: the paired t test where runs are pairs (same seed, same basis set,
//!   same evaluation episodes), Welch's t test where they are not, and two one-sided
//!   tests for equivalence and non-inferiority within a stated margin;
//! - [`signs`]: the sign (binomial) test for claims each seed meets or not;
//! - [`censored`]: times to a level, some never reached: pairs decided only by
//!   bounds that agree, and Kaplan-Meier medians for the tables;
//! - [`multiplicity`]: Holm-Bonferroni across a claim's parts;
//! - [`aggregates`]: rliable's interquartile mean with stratified bootstrap
//!   intervals, probability of improvement and performance profiles;
//! - [`power`]: how many seeds would decide an inconclusive claim;
//! - [`distributions`]: Student's t and the normal, the same bits on every host.
//!
//! Every test is at [`ALPHA`], one-sided where the claim has a direction (the
//! suite states it before the runs). A test reads its side: a claim **holds** when
//! its test rejects the null at `ALPHA`, **does not hold** when the test in the
//! other direction does, and is inconclusive otherwise ([`Decision::of`]).

pub mod aggregates;
pub mod censored;
pub mod distributions;
pub mod means;
pub mod multiplicity;
pub mod power;
pub mod signs;

use serde::{Deserialize, Serialize};

/// The level of every test.
pub const ALPHA: f64 = 0.05;

/// The alternative a test looks for, stated with the claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The effect is above the null value (a beats b, a share above one half).
    Greater,
    /// The effect is below it.
    Less,
    /// Either way.
    TwoSided,
}

impl Side {
    /// (p-value, opposite p-value) on this side from a test's two tails: P(effect
    /// at least as far above the null) and P(as far below). Two-sided: twice the
    /// smaller, both ways.
    pub fn p_values(self, above: f64, below: f64) -> (f64, f64) {
        match self {
            Side::Greater => (above, below),
            Side::Less => (below, above),
            Side::TwoSided => {
                let p = (2.0 * above.min(below)).min(1.0);
                (p, p)
            }
        }
    }

    /// The other direction of a one-sided alternative (two-sided stays so).
    pub fn opposite(self) -> Side {
        match self {
            Side::Greater => Side::Less,
            Side::Less => Side::Greater,
            Side::TwoSided => Side::TwoSided,
        }
    }
}

/// The tests, by the name report.json records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TestName {
    /// A mean over seeds against a fixed bound.
    OneSampleT,
    /// A least-squares slope over a sweep's runs against 0.
    SlopeT,
    PairedT,
    Welch,
    /// Two one-sided paired t tests against `-margin` and `+margin`.
    PairedEquivalence,
    /// One one-sided paired t test against `-margin`.
    PairedNonInferiority,
    WelchNonInferiority,
    Sign,
    /// The sign test over pairs of censored times, decided by their bounds.
    CensoredSign,
    /// Gehan's rank test of censored times that are not pairs.
    Gehan,
}

/// One test's result: everything a reviewer needs to check it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TestResult {
    pub test: TestName,
    pub side: Side,
    /// Seeds (or pairs) the test used.
    pub n: usize,
    /// The effect: a mean difference, a mean, or the share of pairs that agree.
    pub estimate: f64,
    /// Its two-sided 95% interval (NaN ends where the test has none).
    pub interval: (f64, f64),
    /// The test statistic (t, or the count that agrees).
    pub statistic: f64,
    /// The p-value against `side`.
    pub p_value: f64,
    /// The p-value of the same test the other way round (what "does not hold" reads).
    pub p_opposite: f64,
}

/// What a test's p-values say of its claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    Holds,
    DoesNotHold,
    Inconclusive,
}

impl Decision {
    /// Holds when `p_value` < `alpha`, does not hold when `p_opposite` < `alpha`
    /// (only for a one-sided claim), inconclusive otherwise or on a NaN.
    pub fn of(p_value: f64, p_opposite: f64, side: Side, alpha: f64) -> Decision {
        if p_value < alpha {
            Decision::Holds
        } else if side != Side::TwoSided && p_opposite < alpha {
            Decision::DoesNotHold
        } else {
            Decision::Inconclusive
        }
    }
}

impl TestResult {
    /// The decision at `ALPHA`.
    pub fn decision(&self) -> Decision {
        Decision::of(self.p_value, self.p_opposite, self.side, ALPHA)
    }
}
