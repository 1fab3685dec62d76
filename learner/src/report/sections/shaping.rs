//! Car-SD reward shaping: the meta-policy against the new policy trained as long,
//! under each per-step cost.

use std::fmt::Write as _;

use serde_json::json;

use super::Results;
use crate::report::render::Report;
use crate::report::stats::{Estimate, RunResult};
use crate::report::suite::ShapingSection;

pub fn write(report: &mut Report, spec: &ShapingSection, results: &Results) {
    let rows: Vec<(&str, &[RunResult], &[RunResult])> = spec
        .costs
        .iter()
        .filter_map(|c| Some((c.cost.as_str(), results.get(&c.meta)?, results.get(&c.new)?)))
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        report.md,
        "## Car-SD: reward shaping\n\nThe same iterations for both; the meta-policy composes the basis policies of the linear-cost runs.\n\n| per-step cost | meta-policy return | new policy return | meta-policy success | new policy success |\n|---|---|---|---|---|"
    );
    let mut all = true;
    let mut measured = Vec::new();
    for (kind, meta, new) in rows {
        let e = |runs: &[RunResult], f: fn(&RunResult) -> f64| {
            Estimate::of(&runs.iter().map(f).collect::<Vec<_>>())
        };
        let (mr, nr) = (
            e(meta, RunResult::final_return),
            e(new, RunResult::final_return),
        );
        let (ms, ns) = (
            e(meta, RunResult::final_success),
            e(new, RunResult::final_success),
        );
        let _ = writeln!(
            report.md,
            "| {kind} | {} | {} | {:.1}% | {:.1}% |",
            mr.show(),
            nr.show(),
            100.0 * ms.mean,
            100.0 * ns.mean
        );
        all &= ms.mean > ns.mean && mr.mean > nr.mean;
        measured.push(format!(
            "{kind}: {:.1}% vs {:.1}%",
            100.0 * ms.mean,
            100.0 * ns.mean
        ));
        report.table(
            format!("shaping {kind}"),
            json!({ "meta_return": mr, "new_return": nr, "meta_success": ms, "new_success": ns }),
        );
    }
    report.md.push('\n');
    report.verdict(
        "Car-SD reward shaping: under every per-step cost the meta-policy beats the new policy trained as long (return and success)",
        Some(all),
        format!("success rates, meta vs new: {}", measured.join("; ")),
    );
}
