//! Car-SD reward shaping: the meta-policy against the new policy trained as long,
//! under each per-step cost.

use std::fmt::Write as _;

use serde_json::json;

use super::Results;
use crate::report::question::Sample;
use crate::report::render::Report;
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::suite::ShapingSection;
use crate::report::verdict::Finding;

pub fn write(report: &mut Report, spec: &ShapingSection, results: &Results) {
    type Row<'a> = (
        &'a str,
        (&'a str, &'a [RunResult]),
        (&'a str, &'a [RunResult]),
    );
    let rows: Vec<Row> = spec
        .costs
        .iter()
        .filter_map(|c| {
            Some((
                c.cost.as_str(),
                (c.meta.as_str(), results.get(&c.meta)?),
                (c.new.as_str(), results.get(&c.new)?),
            ))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        report.md,
        "## Car-SD: reward shaping\n\nThe first version's Car-SD setting (slip (0, +0.05), 30 degrees; the calibration's v1). The same iterations for both; the meta-policy composes the basis policies of the linear-cost runs.\n\n| per-step cost | meta-policy return | new policy return | meta-policy success | new policy success |\n|---|---|---|---|---|"
    );
    let mut findings = Vec::new();
    let mut measured = Vec::new();
    for (kind, (meta_name, meta), (new_name, new)) in rows {
        let e = |runs: &[RunResult], f: fn(&RunResult) -> f64| {
            Estimate::of(&runs.iter().map(f).collect::<Vec<_>>())
        };
        let (mr, nr) = (
            e(meta, RunResult::final_return),
            e(new, RunResult::final_return),
        );
        let rate = |runs: &[RunResult]| {
            Rate::of(
                &runs
                    .iter()
                    .map(RunResult::final_success_of)
                    .collect::<Vec<_>>(),
            )
        };
        let (ms, ns) = (rate(meta), rate(new));
        let _ = writeln!(
            report.md,
            "| {kind} | {} | {} | {} | {} |",
            mr.show(),
            nr.show(),
            ms.show(),
            ns.show()
        );
        // Different experiments (the new policy has no basis set): not pairs.
        for field in ["final_return", "final_success"] {
            findings.push(Finding::greater_unpaired(
                format!("{kind}: meta-policy > new policy ({field})"),
                &Sample::of(meta_name, meta, field),
                &Sample::of(new_name, new, field),
            ));
        }
        measured.push(format!("{kind}: {} vs {}", ms.show(), ns.show()));
        report.table(
            format!("shaping {kind}"),
            json!({ "meta_return": mr, "new_return": nr, "meta_success": ms, "new_success": ns }),
        );
    }
    report.md.push('\n');
    report.verdict(
        "Car-SD reward shaping: under every per-step cost the meta-policy beats the new policy trained as long (return and success)",
        Finding::every(findings),
        format!("success rates, meta vs new: {}", measured.join("; ")),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::suite::ShapingCost;
    use crate::report::verdict::Outcome;
    use crate::run::summary::RunSummary;
    use metapolicy_common::evaluation::EvaluationSummary;

    /// A finished run whose final policy returned `ret` and succeeded at `success`.
    fn run(seed: u64, ret: f64, success: f64) -> RunResult {
        RunResult {
            seed,
            summary: RunSummary {
                iterations: 10,
                final_average_return: ret,
                final_success_rate: success,
                first_iteration_at_90_percent_success: None,
                env_steps: 10_000,
                seconds: 0.0,
                rollout_seconds: 0.0,
                update_seconds: 0.0,
                evaluation: Some(EvaluationSummary {
                    episodes: 200,
                    success_rate: success,
                    average_return: ret,
                    std_return: 0.0,
                    average_steps: 100.0,
                    measures: Vec::new(),
                }),
                baselines: None,
                bandit: None,
                fine_tune: None,
            },
            progress: Vec::new(),
            basis: None,
            basis_set: None,
        }
    }

    fn verdict_on(meta: Vec<RunResult>, new: Vec<RunResult>) -> (Outcome, String) {
        let dir = tempfile::tempdir().unwrap();
        let mut report = Report::new(dir.path(), true);
        let spec = ShapingSection {
            costs: vec![ShapingCost {
                cost: "linear".into(),
                meta: "meta".into(),
                new: "new".into(),
            }],
        };
        let results = Results(vec![("meta".into(), meta), ("new".into(), new)]);
        write(&mut report, &spec, &results);
        let v = &report.verdicts[0];
        (
            v.outcome.clone(),
            format!("{:?}/{:?}", v.seeds_agreeing, v.seeds),
        )
    }

    #[test]
    fn a_case_built_to_hold_holds_and_one_built_to_be_undecided_is_inconclusive() {
        // Five seeds, the meta-policy far ahead on each: holds, 5/5 seeds.
        let meta = (0..5).map(|s| run(s, 90.0 + s as f64, 0.95)).collect();
        let new = (0..5).map(|s| run(s, 10.0 - s as f64, 0.05)).collect();
        let (outcome, seeds) = verdict_on(meta, new);
        assert_eq!(outcome, Outcome::Holds);
        // Two experiments' runs are not pairs: no seed-by-seed count.
        assert_eq!(seeds, "None/None");
        // Ahead on average (mean 58 against 50) but spread over 20-95: Welch's test
        // decides nothing, so it is inconclusive, not "holds".
        let meta = [90.0, 20.0, 95.0, 30.0, 55.0];
        let new = [50.0, 50.0, 50.0, 50.0, 50.0];
        let (outcome, seeds) = verdict_on(
            meta.iter()
                .enumerate()
                .map(|(s, &r)| run(s as u64, r, r / 100.0))
                .collect(),
            new.iter()
                .enumerate()
                .map(|(s, &r)| run(s as u64, r, r / 100.0))
                .collect(),
        );
        assert_eq!(outcome, Outcome::Inconclusive);
        assert_eq!(seeds, "None/None");
        // Behind on every seed: does not hold.
        let meta = (0..5).map(|s| run(s, 10.0 + s as f64, 0.05)).collect();
        let new = (0..5).map(|s| run(s, 90.0, 0.95)).collect();
        assert_eq!(verdict_on(meta, new).0, Outcome::DoesNotHold);
    }
}
