//! A sweep over the number of basis policies (paper Figs. 3 and 5: distractors,
//! controllers): final return and success per point, iterations to reach each
//! reward level, and the claims that the meta-policy converges at every point and
//! that iterations-to-reach grow linearly.

use serde_json::{Value, json};

use super::Results;
use crate::error::Result;
use crate::plots::{SeedCurve, comparison_curves};
use crate::report::render::Report;
use crate::report::stats::{Estimate, RunResult, linear_fit};
use crate::report::suite::SweepSection;

pub fn write(report: &mut Report, s: &SweepSection, results: &Results) -> Result<()> {
    let sweep: Vec<(f64, &[RunResult])> = s
        .points
        .iter()
        .filter_map(|p| results.get(&p.experiment).map(|r| (f64::from(p.x), r)))
        .collect();
    if sweep.is_empty() {
        return Ok(());
    }
    report.md.push_str(&format!(
        "## {}\n\nIterations to reach each batch-return level (mean ± 95% CI over seeds; seeds that never reach it are left out and counted).\n\n",
        s.title
    ));
    let mut header = format!("| {} | final return | success rate |", s.what);
    let mut rule = "|---|---|---|".to_string();
    for l in &s.levels {
        header.push_str(&format!(" iterations to {l} |"));
        rule.push_str("---|");
    }
    report.md.push_str(&format!("{header}\n{rule}\n"));
    let mut curves: Vec<SeedCurve> = s
        .levels
        .iter()
        .map(|l| SeedCurve {
            label: format!("iterations to reach {l}"),
            points: Vec::new(),
        })
        .collect();
    let mut table = Vec::new();
    for (x, runs) in &sweep {
        let r = Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>());
        let sr = Estimate::of(
            &runs
                .iter()
                .map(RunResult::final_success)
                .collect::<Vec<_>>(),
        );
        let mut row = format!("| {x} | {} | {:.1}% |", r.show(), 100.0 * sr.mean);
        let mut reach = Vec::new();
        for (k, l) in s.levels.iter().enumerate() {
            let its: Vec<f64> = runs
                .iter()
                .filter_map(|run| run.to_reach(*l).map(|(i, _)| i))
                .collect();
            let e = Estimate::of(&its);
            row.push_str(&format!(" {} ({}/{}) |", e.show(), its.len(), runs.len()));
            if its.len() == runs.len() && !its.is_empty() {
                let lo = its.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = its.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                curves[k].points.push([*x, e.mean, lo, hi]);
            }
            reach.push(json!({ "level": l, "iterations": e, "reached": its.len() }));
        }
        report.md.push_str(&format!("{row}\n"));
        table.push(json!({ "x": x, "return": r, "success_rate": sr, "to_reach": reach }));
    }
    report.table(s.title.clone(), Value::Array(table));
    report.figure(
        &s.file,
        &comparison_curves(
            &s.title,
            &s.what,
            "TRPO iterations to reach the level",
            &curves,
            &[],
        ),
    )?;
    report
        .md
        .push_str(&format!("\n![{}]({})\n\n", s.title, s.file));

    // Recovered / converged: every point's final policy reaches the goal in >= 90% of
    // the evaluation episodes.
    let worst = sweep
        .iter()
        .map(|(x, runs)| {
            let sr = Estimate::of(
                &runs
                    .iter()
                    .map(RunResult::final_success)
                    .collect::<Vec<_>>(),
            );
            (*x, sr.mean)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((f64::NAN, f64::NAN));
    report.verdict(
        s.converge_claim.clone(),
        Some(worst.1 >= 0.9),
        format!(
            "lowest final success rate {:.1}% (with {})",
            100.0 * worst.1,
            worst.0
        ),
    );
    let mut fits = Vec::new();
    let mut all_linear = true;
    for c in &curves {
        let pts: Vec<(f64, f64)> = c.points.iter().map(|p| (p[0], p[1])).collect();
        match linear_fit(&pts) {
            Some((slope, r2)) => {
                all_linear &= slope > 0.0 && r2 >= 0.8;
                fits.push(format!("{}: slope {slope:.1}/policy, R^2 {r2:.2}", c.label));
            }
            None => {
                all_linear = false;
                fits.push(format!(
                    "{}: reached by every seed at only {} sweep points",
                    c.label,
                    pts.len()
                ));
            }
        }
    }
    report.verdict(s.linear_claim.clone(), Some(all_linear), fits.join("; "));
    Ok(())
}
