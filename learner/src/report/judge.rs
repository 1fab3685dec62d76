//! A claim judged from its parts: Holm-Bonferroni across their tests, the part
//! that decided, and for an inconclusive claim the seeds that would decide it; and
//! the references no claim can be measured against. The report and `learner
//! report --verify` judge by this one rule.

use serde::Serialize;

use super::inference::multiplicity::every;
use super::inference::{ALPHA, Decision, TestResult};
use super::question::{Cite, Question};
use super::stats::RunResult;
use super::verdict::Outcome;

/// One part of a claim: the question, the seeds it read and where their values
/// are in report.json's `runs`, and the test's answer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Part {
    pub label: String,
    pub seeds: Vec<u64>,
    /// Per sample the question reads (`values`, or `a` then `b`): its run field,
    /// `None` for derived values.
    pub from: Vec<Option<Cite>>,
    pub question: Question,
    pub result: TestResult,
}

impl Part {
    pub fn new(
        label: impl Into<String>,
        seeds: Vec<u64>,
        from: Vec<Option<Cite>>,
        question: Question,
    ) -> Part {
        let result = question.answer();
        Part {
            label: label.into(),
            seeds,
            from,
            question,
            result,
        }
    }
}

/// Per seed of the first part, whether it agrees with every part, matched by seed
/// (a seed some part lacks is left out); empty when a part is not one seed's at a
/// time.
pub fn agreement_by_seed(parts: &[Part]) -> Vec<bool> {
    let each: Vec<Vec<bool>> = parts.iter().map(|p| p.question.agreement()).collect();
    if parts.is_empty()
        || each
            .iter()
            .zip(parts)
            .any(|(a, p)| a.len() != p.seeds.len())
    {
        return Vec::new();
    }
    parts[0]
        .seeds
        .iter()
        .filter_map(|s| {
            let mut all = true;
            for (p, agree) in parts.iter().zip(&each) {
                let j = p.seeds.iter().position(|t| t == s)?;
                all &= agree[j];
            }
            Some(all)
        })
        .collect()
}

/// What a claim's parts decide: the outcome, the deciding part, the adjusted
/// p-values and the seeds needed. `learner report --verify` calls it on the parts
/// it read back.
pub struct Judged {
    pub outcome: Outcome,
    pub deciding_part: Option<usize>,
    pub adjusted: Vec<f64>,
    pub adjusted_opposite: Vec<f64>,
    pub seeds_needed: Option<usize>,
}

/// Judges a claim from its parts (see [`Finding::all`]): `unmeasured` is the
/// reason of a part that could not be measured.
pub fn judge(parts: &[Part], unmeasured: Option<&str>) -> Judged {
    let results: Vec<TestResult> = parts.iter().map(|p| p.result.clone()).collect();
    let c = every(&results);
    let outcome = match (c.decision, unmeasured) {
        _ if parts.is_empty() => {
            Outcome::NotMeasured(unmeasured.unwrap_or("nothing to judge it on").to_string())
        }
        (Decision::DoesNotHold, _) => Outcome::DoesNotHold,
        (_, Some(reason)) => Outcome::NotMeasured(reason.to_string()),
        (Decision::Holds, None) => Outcome::Holds,
        (Decision::Inconclusive, None) => Outcome::Inconclusive,
    };
    let seeds_needed = match (&outcome, c.deciding_part) {
        (Outcome::Inconclusive, Some(i)) => {
            parts[i].question.seeds_needed(ALPHA / parts.len() as f64)
        }
        _ => None,
    };
    Judged {
        outcome,
        deciding_part: c.deciding_part,
        adjusted: c.adjusted,
        adjusted_opposite: c.adjusted_opposite,
        seeds_needed,
    }
}

/// A reference a claim is measured against that cannot serve as one: a method at
/// 0% success on every seed (nothing to close a gap to), or one whose final batch
/// return never left its first (it learned nothing). `Some(reason)` to report the
/// claim "not measured".
pub fn degenerate_reference(name: &str, runs: &[RunResult]) -> Option<String> {
    if runs.is_empty() {
        return Some(format!("{name} has no runs"));
    }
    let success: Vec<f64> = runs.iter().map(RunResult::final_success).collect();
    if success.iter().all(|s| *s == 0.0) {
        return Some(format!(
            "the reference ({name}) succeeds in 0% of its episodes at every seed"
        ));
    }
    // Its level over the last iterations above its first batch at some seed.
    let moved = runs.iter().any(|r| {
        r.progress.len() >= 2
            && r.progress
                .first()
                .is_some_and(|p| r.final_level() > p.average_return)
    });
    (!moved).then(|| format!("the reference ({name}) never rose above its first batch at any seed"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::stats::tests::run_with_returns;

    #[test]
    fn a_failed_reference_is_not_measured_against() {
        let evaluated = |r: RunResult, success: f64| RunResult {
            summary: crate::run::summary::RunSummary {
                evaluation: Some(metapolicy_common::evaluation::EvaluationSummary {
                    episodes: 10,
                    success_rate: success,
                    average_return: 1.0,
                    std_return: 0.0,
                    average_steps: 1.0,
                    measures: Vec::new(),
                }),
                ..r.summary
            },
            ..r
        };
        // Falling batch returns: 5, 4, 5, 3 (final level 4.25 < 5).
        let falling = |s: u64, success: f64| {
            evaluated(
                RunResult {
                    seed: s,
                    ..run_with_returns(&[5.0, 4.0, 5.0, 3.0])
                },
                success,
            )
        };
        let failed: Vec<RunResult> = (0..3).map(|s| falling(s, 0.0)).collect();
        let reason = degenerate_reference("from scratch", &failed).unwrap();
        assert!(reason.contains("0% of its episodes"), "{reason}");
        let mut flat: Vec<RunResult> = (0..3).map(|s| falling(s, 0.5)).collect();
        let reason = degenerate_reference("from scratch", &flat).unwrap();
        assert!(reason.contains("never rose"), "{reason}");
        // One seed that learned makes it a reference.
        flat[1] = evaluated(run_with_returns(&[0.0, 10.0, 20.0]), 0.5);
        assert_eq!(degenerate_reference("from scratch", &flat), None);
        assert!(degenerate_reference("from scratch", &[]).is_some());
    }
}
