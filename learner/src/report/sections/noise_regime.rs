//! Where the paper's sensing-noise regime begins: the new policy alone (the cheapest
//! of the four methods) at growing noise magnitudes and dropout rates, until it no
//! longer learns Car-SD within its iterations. The paper's new policy "has not
//! converged after 200 iterations"; below that magnitude our new policy does, so the
//! noise section's claims about it are tested outside the paper's regime there.

use std::fmt::Write as _;

use serde_json::json;

use super::Results;
use crate::report::render::Report;
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::suite::{NoiseRegimePoint, NoiseRegimeSection};
use crate::report::verdict::{Finding, Outcome};

pub fn write(report: &mut Report, spec: &NoiseRegimeSection, results: &Results) {
    let points: Vec<(&NoiseRegimePoint, &[RunResult])> = spec
        .points
        .iter()
        .filter_map(|p| Some((p, results.get(&p.experiment)?)))
        .collect();
    let Some(iterations) = points
        .iter()
        .flat_map(|(_, runs)| runs.iter().map(|r| r.progress.len()))
        .min()
    else {
        return;
    };
    let bound = spec.solved_success;
    let _ = writeln!(
        report.md,
        "## Car-SD with sensing noise: where the paper's regime begins\n\n\
{} alone, {iterations} iterations, at growing noise; a seed *learns the task* when its final policy succeeds in >= {:.0}% of the evaluation episodes. \
The paper's regime, a new policy that has not converged after 200 iterations, is where the seeds do not learn it in ours: a one-sided sign test over the seeds rejects that half of them learn it, at α = 0.05 (the per-seed rule of the definitions: none of 5 seeds, at most 1 of 10).\n\n\
| sensing noise | final success, seed by seed | seeds that learn the task | success rate | final return | batch return, last 10 iterations |\n|---|---|---|---|---|---|",
        spec.what,
        100.0 * bound,
    );
    // Per kind of noise (in the suite's order): where its regime begins, and whether
    // some level could not decide.
    let mut kinds: Vec<(&str, Option<&str>, bool)> = Vec::new();
    for (point, runs) in &points {
        let noise = format!("{} {}", point.kind, point.level);
        let successes: Vec<f64> = runs.iter().map(RunResult::final_success).collect();
        // A run without an evaluation is missing, not a failure.
        let evaluated: Vec<RunResult> = runs
            .iter()
            .filter(|r| r.final_success().is_finite())
            .cloned()
            .collect();
        let learned = Finding::per_seed(
            format!("{noise}: seeds that learn the task"),
            &evaluated,
            evaluated
                .iter()
                .map(|r| r.final_success() >= bound)
                .collect(),
        );
        if !kinds.iter().any(|k| k.0 == point.kind) {
            kinds.push((&point.kind, None, false));
        }
        let kind = kinds
            .iter_mut()
            .find(|k| k.0 == point.kind)
            .expect("pushed above");
        if kind.1.is_none() {
            match learned.outcome {
                Outcome::DoesNotHold => kind.1 = Some(&point.level),
                Outcome::Holds => {}
                _ => kind.2 = true,
            }
        }
        let agreeing = learned.seeds.iter().filter(|s| **s).count();
        let per_seed: Vec<String> = successes
            .iter()
            .map(|s| {
                if s.is_finite() {
                    format!("{:.0}%", 100.0 * s)
                } else {
                    "—".into()
                }
            })
            .collect();
        let returns: Vec<f64> = runs.iter().map(RunResult::final_return).collect();
        let last_10: Vec<f64> = runs.iter().map(RunResult::final_level).collect();
        let rate = Rate::of(
            &runs
                .iter()
                .map(RunResult::final_success_of)
                .collect::<Vec<_>>(),
        );
        let _ = writeln!(
            report.md,
            "| {noise} | {} | {agreeing}/{} | {} | {} | {} |",
            per_seed.join(", "),
            learned.seeds.len(),
            rate.show(),
            Estimate::of(&returns).show(),
            Estimate::of(&last_10).show()
        );
        report.table(
            format!("noise regime {noise}"),
            json!({
                "final_success": successes,
                "learned": agreeing,
                "seeds": runs.len(),
                "success_rate": rate,
                "return": Estimate::of(&returns),
            }),
        );
    }
    let said: Vec<String> = kinds
        .iter()
        .map(|(kind, begins, undecided)| match (begins, undecided) {
            (Some(level), _) => format!(
                "{kind}: the paper's regime is reached at **{level}** (the sign test finds that the new policy's seeds do not learn the task in {iterations} iterations)"
            ),
            (None, true) => format!(
                "{kind}: undecided (at some level too few seeds ran, or they split too evenly; the sign test needs at least 5)"
            ),
            (None, false) => format!(
                "{kind}: no level tried reaches the paper's regime (at each, most seeds learn the task in {iterations} iterations)"
            ),
        })
        .collect();
    let _ = writeln!(report.md, "\n{}.\n", said.join("; "));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::stats::tests::run_with_returns;
    use crate::report::suite::NoiseRegimePoint;
    use metapolicy_common::evaluation::EvaluationSummary;

    fn runs(successes: &[f64]) -> Vec<RunResult> {
        successes
            .iter()
            .enumerate()
            .map(|(seed, &s)| {
                let mut r = run_with_returns(&[0.0; 200]);
                r.seed = seed as u64;
                r.summary.evaluation = Some(EvaluationSummary {
                    episodes: 200,
                    success_rate: s,
                    average_return: 100.0 * s,
                    std_return: 0.0,
                    average_steps: 100.0,
                    measures: Vec::new(),
                });
                r
            })
            .collect()
    }

    fn write_for(points: Vec<(&str, Vec<RunResult>)>) -> String {
        let spec = NoiseRegimeSection {
            what: "The new policy".into(),
            solved_success: 0.9,
            points: points
                .iter()
                .map(|(n, _)| NoiseRegimePoint {
                    kind: "Gaussian".into(),
                    level: n.to_string(),
                    experiment: n.to_string(),
                })
                .collect(),
        };
        let results = Results(points.into_iter().map(|(n, r)| (n.into(), r)).collect());
        let dir = tempfile::tempdir().unwrap();
        let mut report = Report::new(dir.path(), false);
        write(&mut report, &spec, &results);
        report.md
    }

    #[test]
    fn the_regime_begins_at_the_first_noise_where_the_sign_test_says_seeds_fail() {
        let md = write_for(vec![
            ("low", runs(&[1.0, 0.95, 0.99, 0.92, 0.97])),
            // 3 of 5 learn: undecided, not yet the regime.
            ("middle", runs(&[0.95, 0.2, 0.91, 0.3, 0.99])),
            // 1 of 5 (p = 6/32 the other way): still undecided.
            ("high", runs(&[0.1, 0.95, 0.2, 0.0, 0.3])),
            // None of 5 (p = 1/32).
            ("higher", runs(&[0.0, 0.0, 0.0, 0.0, 0.0])),
        ]);
        assert!(
            md.contains("Gaussian: the paper's regime is reached at **higher**"),
            "{md}"
        );
        assert!(
            md.contains("| Gaussian middle | 95%, 20%, 91%, 30%, 99% | 3/5 |"),
            "{md}"
        );
        // No magnitude where the seeds fail: it says so.
        let md = write_for(vec![("low", runs(&[1.0, 0.95, 0.99, 0.92, 0.97]))]);
        assert!(md.contains("Gaussian: no level tried reaches"), "{md}");
        // Two seeds cannot decide.
        let md = write_for(vec![("low", runs(&[0.0, 0.0]))]);
        assert!(md.contains("Gaussian: undecided"), "{md}");
    }
}
