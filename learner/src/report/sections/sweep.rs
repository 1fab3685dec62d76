//! A sweep over the number of basis policies (paper Figs. 3 and 5: distractors,
//! controllers): final return and success per point, iterations to reach each
//! reward level, and the claims that the meta-policy converges at every point and
//! that iterations-to-reach grow linearly.

use serde_json::{Value, json};

use super::Results;
use crate::error::Result;
use crate::plots::{SeedCurve, comparison_curves};
use crate::report::render::Report;
use crate::report::stats::{Estimate, Rate, RunResult, linear_fit, slope_interval};
use crate::report::suite::SweepSection;
use crate::report::verdict::{Finding, Outcome};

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
        "## {}\n\nIterations to reach each batch-return level (mean ± 95% CI over seeds; a seed that never reaches it counts at its budget, censored: the count says how many reached it).\n\n",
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
    // Per level: every seed's (x, iterations to reach, censored).
    let mut seed_points: Vec<Vec<(f64, f64, bool)>> = vec![Vec::new(); s.levels.len()];
    let mut table = Vec::new();
    for (x, runs) in &sweep {
        let r = Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>());
        let sr = Rate::of(
            &runs
                .iter()
                .map(RunResult::final_success_of)
                .collect::<Vec<_>>(),
        );
        let mut row = format!("| {x} | {} | {} |", r.show(), sr.show());
        let mut reach = Vec::new();
        for (k, l) in s.levels.iter().enumerate() {
            let its: Vec<(f64, bool)> = runs
                .iter()
                .map(|run| run.iterations_to_reach_censored(*l))
                .collect();
            let values: Vec<f64> = its.iter().map(|i| i.0).collect();
            let reached = its.iter().filter(|i| !i.1).count();
            let e = Estimate::of(&values);
            let bound = if reached < runs.len() { ">= " } else { "" };
            row.push_str(&format!(
                " {bound}{} ({reached}/{}) |",
                e.show(),
                runs.len()
            ));
            if !values.is_empty() {
                let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                curves[k].points.push([*x, e.mean, lo, hi]);
            }
            seed_points[k].extend(its.iter().map(|&(i, c)| (*x, i, c)));
            reach.push(json!({ "level": l, "iterations": e, "reached": reached }));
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

    // Recovered / converged: the final policy reaches the goal in >= 90% of the
    // evaluation episodes, seed by seed, at every point.
    let worst = sweep
        .iter()
        .flat_map(|(x, runs)| runs.iter().map(move |r| (*x, r.seed, r.final_success())))
        .min_by(|a, b| a.2.total_cmp(&b.2));
    let failing: Vec<String> = sweep
        .iter()
        .flat_map(|(x, runs)| {
            runs.iter()
                .filter(|r| r.final_success() < 0.9)
                .map(move |r| format!("{x} seed {}: {:.1}%", r.seed, 100.0 * r.final_success()))
        })
        .collect();
    report.verdict(
        s.converge_claim.clone(),
        report.needs_the_budget().unwrap_or_else(|| {
            Finding::every(
                &sweep
                    .iter()
                    .map(|(_, runs)| {
                        Finding::per_seed(runs.iter().map(|r| r.final_success() >= 0.9).collect())
                    })
                    .collect::<Vec<_>>(),
            )
        }),
        match worst {
            Some((x, seed, rate)) => format!(
                "lowest final success rate {:.1}% ({} {x}, seed {seed}); below 90%: {}",
                100.0 * rate,
                s.what,
                if failing.is_empty() {
                    "none".to_string()
                } else {
                    failing.join(", ")
                }
            ),
            None => "no runs".into(),
        },
    );
    // Linear growth: per level, the slope of iterations-to-reach on the number of
    // policies over every seed's point (its 95% interval clear of 0) and the means'
    // fit (R^2 >= 0.8). A censored seed makes a "holds" inconclusive.
    let mut fits = Vec::new();
    let mut findings = Vec::new();
    for (c, points) in curves.iter().zip(&seed_points) {
        let pts: Vec<(f64, f64)> = points.iter().map(|p| (p.0, p.1)).collect();
        let means: Vec<(f64, f64)> = c.points.iter().map(|p| (p[0], p[1])).collect();
        let censored = points.iter().filter(|p| p.2).count();
        match (slope_interval(&pts), linear_fit(&means)) {
            (Some((slope, ci)), Some((_, r2))) => {
                let outcome = if slope + ci <= 0.0 {
                    Outcome::DoesNotHold
                } else if slope - ci > 0.0 && r2 >= 0.8 {
                    Outcome::Holds
                } else {
                    Outcome::Inconclusive
                };
                findings.push(
                    Finding {
                        outcome,
                        seeds: Vec::new(),
                        unit: "seeds",
                    }
                    // Counts capped at the budget bend the fit either way.
                    .censored(censored, censored),
                );
                fits.push(format!(
                    "{}: slope {slope:.1} ± {ci:.1}/policy, R^2 of the means {r2:.2}, {censored} censored seed(s)",
                    c.label
                ));
            }
            _ => {
                findings.push(Finding::not_measured(format!(
                    "{}: too few sweep points for a fit",
                    c.label
                )));
                fits.push(format!("{}: too few sweep points for a fit", c.label));
            }
        }
    }
    let linear = report
        .needs_the_budget()
        .unwrap_or_else(|| Finding::all(&findings));
    report.verdict(s.linear_claim.clone(), linear, fits.join("; "));
    Ok(())
}
