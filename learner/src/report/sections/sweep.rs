//! A sweep over the number of basis policies (paper Figs. 3 and 5: distractors,
//! controllers): final return and success per point, iterations to reach each
//! reward level, and the claims that the meta-policy converges at every point and
//! that iterations-to-reach grow linearly.

use serde_json::{Value, json};

use super::Results;
use crate::error::Result;
use crate::plots::{SeedCurve, sweep_curves};
use crate::report::inference::Side as InferenceSide;
use crate::report::inference::censored::{Time, kaplan_meier_median};
use crate::report::question::Question;
use crate::report::render::Report;
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::suite::SweepSection;
use crate::report::verdict::{Finding, Part};

pub fn write(report: &mut Report, s: &SweepSection, results: &Results) -> Result<()> {
    let sweep: Vec<(f64, &[RunResult])> = s
        .points
        .iter()
        .filter_map(|p| results.get(&p.experiment).map(|r| (f64::from(p.x), r)))
        .collect();
    let names: Vec<&str> = s
        .points
        .iter()
        .filter(|p| results.get(&p.experiment).is_some())
        .map(|p| p.experiment.as_str())
        .collect();
    if sweep.is_empty() {
        return Ok(());
    }
    let levels = sweep_levels(s, &sweep);
    report.md.push_str(&format!(
        "## {}\n\nIterations to reach each batch-return level (the first iteration at which the mean batch return of the last 10 reaches it; Kaplan-Meier median over seeds, \"> budget\" when half never reach it, with the runs that reached it).{}\n\n",
        s.title,
        relative_levels_note(s, &sweep)
    ));
    let mut header = format!("| {} | final return | success rate |", s.what);
    let mut rule = "|---|---|---|".to_string();
    for l in &levels {
        header.push_str(&format!(" iterations to {l} |"));
        rule.push_str("---|");
    }
    report.md.push_str(&format!("{header}\n{rule}\n"));
    let mut curves: Vec<SeedCurve> = levels
        .iter()
        .map(|l| SeedCurve {
            final_evaluation: None,
            label: format!("iterations to reach {l}"),
            points: Vec::new(),
        })
        .collect();
    // Per level: every run's (x, seed, iterations to reach it).
    let mut seed_points: Vec<Vec<(f64, u64, Time)>> = vec![Vec::new(); levels.len()];
    let mut table = Vec::new();
    for ((x, runs), experiment) in sweep.iter().zip(&names) {
        let r = Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>());
        let sr = Rate::of(
            &runs
                .iter()
                .map(RunResult::final_success_of)
                .collect::<Vec<_>>(),
        );
        let mut row = format!("| {x} | {} | {} |", r.show(), sr.show());
        let mut reach = Vec::new();
        for (k, l) in levels.iter().enumerate() {
            let (its, _) = report.times_to(experiment, *runs, &format!("sweep level {l}"), *l);
            let reached: Vec<f64> = its
                .times
                .iter()
                .filter_map(|t| match t {
                    Time::Reached(i) => Some(*i),
                    Time::NotBy(_) => None,
                })
                .collect();
            let median = kaplan_meier_median(&its.times);
            row.push_str(&format!(
                " {} ({}/{}) |",
                median.map_or("> budget".into(), |m| format!("{m:.0}")),
                reached.len(),
                runs.len()
            ));
            if let Some(m) = median {
                let lo = reached.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = reached.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                curves[k].points.push([*x, m, lo, hi]);
            }
            seed_points[k].extend(its.seeds.iter().zip(&its.times).map(|(s, t)| (*x, *s, *t)));
            reach
                .push(json!({ "level": l, "median_iterations": median, "reached": reached.len() }));
        }
        report.md.push_str(&format!("{row}\n"));
        table.push(json!({ "x": x, "return": r, "success_rate": sr, "to_reach": reach }));
    }
    report.table(s.title.clone(), Value::Array(table));
    let png = report.figure(
        &s.file,
        &sweep_curves(
            &s.title,
            &s.what,
            "TRPO iterations to reach the level",
            &curves,
        ),
    )?;
    report.md.push_str(&format!("\n![{}]({png})\n\n", s.title));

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
                .map(move |r| {
                    format!(
                        "{x} seed {}: {:.1}% ({})",
                        r.seed,
                        100.0 * r.final_success(),
                        r.converged_to()
                    )
                })
        })
        .collect();
    report.verdict(
        s.converge_claim.clone(),
        report.needs_the_budget().unwrap_or_else(|| {
            Finding::every(
                sweep
                    .iter()
                    .map(|(x, runs)| {
                        Finding::per_seed(
                            format!("{} {x}", s.what),
                            runs,
                            runs.iter().map(|r| r.final_success() >= 0.9).collect(),
                        )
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
    // Linear growth: per level, the least-squares slope of iterations-to-reach on
    // the number of policies over the runs that reached it (the slope's t test,
    // Holm over the levels). A run that never reached the level is left out: the
    // recovery claim above counts it, and its time is not known.
    let mut fits = Vec::new();
    let mut findings = Vec::new();
    for (c, points) in curves.iter().zip(&seed_points) {
        let reached: Vec<(f64, u64, f64)> = points
            .iter()
            .filter_map(|&(x, seed, t)| match t {
                Time::Reached(i) => Some((x, seed, i)),
                Time::NotBy(_) => None,
            })
            .collect();
        let censored = points.len() - reached.len();
        let f = Finding::of(Part::new(
            format!("slope, {}", c.label),
            reached.iter().map(|p| p.1).collect(),
            Vec::new(),
            Question::Slope {
                x: reached.iter().map(|p| p.0).collect(),
                y: reached.iter().map(|p| p.2).collect(),
                side: InferenceSide::Greater,
            },
        ));
        let r = f.parts.first().map(|p| p.result.clone());
        fits.push(match r {
            Some(r) if r.estimate.is_finite() => format!(
                "{}: slope {:.1} [{:.1}, {:.1}]/policy over {} runs ({censored} never reached it)",
                c.label, r.estimate, r.interval.0, r.interval.1, r.n
            ),
            _ => format!("{}: too few runs reached it for a fit", c.label),
        });
        findings.push(f);
    }
    let linear = report
        .needs_the_budget()
        .unwrap_or_else(|| Finding::all(findings));
    report.verdict(s.linear_claim.clone(), linear, fits.join("; "));
    Ok(())
}

/// The sweep's reward levels: as given, or its fractions of the way from the initial
/// return to the achievable one (see [`SweepSection::fractions`]).
fn sweep_levels(s: &SweepSection, sweep: &[(f64, &[RunResult])]) -> Vec<f64> {
    if s.fractions.is_empty() {
        return s.levels.clone();
    }
    let (initial, achievable) = reference_returns(sweep);
    s.fractions
        .iter()
        // To the cent, so that the table's headers stay short.
        .map(|f| ((initial + f * (achievable - initial)) * 100.0).round() / 100.0)
        .collect()
}

/// (mean first-iteration batch return of every run, best point's mean final level).
fn reference_returns(sweep: &[(f64, &[RunResult])]) -> (f64, f64) {
    let first: Vec<f64> = sweep
        .iter()
        .flat_map(|(_, runs)| runs.iter().filter_map(|r| r.progress.first()))
        .map(|p| p.average_return)
        .collect();
    let achievable = sweep
        .iter()
        .map(|(_, runs)| {
            Estimate::of(&runs.iter().map(RunResult::final_level).collect::<Vec<_>>()).mean
        })
        .filter(|m| m.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    (Estimate::of(&first).mean, achievable)
}

/// For fractional levels, how they were set.
fn relative_levels_note(s: &SweepSection, sweep: &[(f64, &[RunResult])]) -> String {
    if s.fractions.is_empty() {
        return String::new();
    }
    let (initial, achievable) = reference_returns(sweep);
    let fractions: Vec<String> = s
        .fractions
        .iter()
        .map(|f| format!("{:.0}%", 100.0 * f))
        .collect();
    format!(
        " The levels are {} of the way from the initial return {initial:.2} (first iteration, mean of every run) to the achievable {achievable:.2} (the best point's mean final level).",
        fractions.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::stats::tests::run_with_returns as run;

    #[test]
    fn fractional_levels_run_from_the_initial_return_to_the_best_final_level() {
        // Two points, runs starting at -100 and -60 (initial: -80). Final level = the
        // mean of the last 10 rows, here both: a's runs -50 and -30 (mean -40), b's
        // -40 and -20 (mean -30, the achievable). Half of the way: -55; all: -30.
        let a = [run(&[-100.0, 0.0]), run(&[-60.0, 0.0])];
        let b = [run(&[-100.0, 20.0]), run(&[-60.0, 20.0])];
        let sweep: Vec<(f64, &[RunResult])> = vec![(1.0, &a), (2.0, &b)];
        let s = SweepSection {
            title: "t".into(),
            file: "f.svg".into(),
            what: "w".into(),
            levels: Vec::new(),
            fractions: vec![0.5, 1.0],
            converge_claim: String::new(),
            linear_claim: String::new(),
            points: Vec::new(),
        };
        assert_eq!(reference_returns(&sweep), (-80.0, -30.0));
        assert_eq!(sweep_levels(&s, &sweep), vec![-55.0, -30.0]);
        let given = SweepSection {
            levels: vec![1.0],
            fractions: Vec::new(),
            ..s
        };
        assert_eq!(sweep_levels(&given, &sweep), vec![1.0]);
    }
}
