//! Sensing noise on Car-SD (paper Fig. 4): the meta-policy (GRU, MLP) against the
//! new policy (GRU, MLP) at each noise magnitude, the basis policies each level had,
//! and the paper's five statements about them.

use std::fmt::Write as _;

use serde_json::json;

use super::{BasisCells, Results};
use crate::error::Result;
use crate::plots::comparison_curves;
use crate::report::inference::Side;
use crate::report::inference::censored::{Time, kaplan_meier_median};
use crate::report::question::{Sample, Times};
use crate::report::render::{Report, seed_curve};
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::suite::{NoiseLevel, NoiseSection};
use crate::report::verdict::Finding;

/// A Kaplan-Meier median of iterations, or "> budget".
fn show_median(m: Option<f64>) -> String {
    m.map_or("> budget".into(), |m| format!("{m:.0}"))
}

pub fn write(report: &mut Report, spec: &NoiseSection, results: &Results) -> Result<()> {
    // Levels: those that have all four methods, smallest first.
    let mut levels: Vec<&NoiseLevel> = spec
        .levels
        .iter()
        .filter(|l| l.methods().iter().all(|(_, _, e)| results.get(e).is_some()))
        .collect();
    levels.sort_by_key(|l| l.percent);
    if levels.is_empty() {
        return Ok(());
    }
    let (at, new_iterations) = (spec.paper_meta_converged_at, spec.paper_new_iterations);
    let window = (at.saturating_sub(9).max(1), at);
    let _ = writeln!(
        report.md,
        "## Car-SD with sensing noise (paper Fig. 4)\n\n\
With probability 0.5 a step's observation gets Gaussian noise whose standard deviation is the given share of each state dimension's half-range (x, y: 2 m; speed: 0.3 m/s; heading: pi rad); rewards and dynamics use the true state. The Car-SD setting is the first version's (slip (0, +0.05), 30 degrees; the calibration's v1), not the calibrated one. \
The basis policies are GRUs that TRPO trained on the noisy D1 and D2 maps (`basis.kind = \"trpo\"`). Batch 4,000 steps, step size 0.001, as in the paper. \
The paper gives no numbers here, only that the meta-policy converges in ~{at} iterations while the new policy has not converged after {new_iterations}, that a memory-less (MLP) meta-policy converges faster than a GRU one, and that history-dependent policies gain as the noise grows. \
Where our numbers differ, so does our setting: the paper does not say how its GRU basis policies were trained (ours: 100 TRPO iterations, step size 0.01, 30% exploring starts), how well two recurrent policies compose depends on their training seed (the basis table below), and a basis policy that is not acting follows the executed action. The new policies' Car-SD task is the SPEC's (9 actions, reward of SPEC 3.2), on which a TRPO MLP with 4,000-step batches can learn without the basis policies.\n\n\
| noise | method | iterations | return (final policy) | success | converged at iteration (Kaplan-Meier median) | batch return, iterations {}-{} | batch return, last 10 iterations |\n|---|---|---|---|---|---|---|---|",
        window.0, window.1
    );
    /// One method at one level: estimates over seeds and the seeds' values.
    struct Row {
        final_return: Estimate,
        success: Rate,
        /// The Kaplan-Meier median of iterations to the level (`None`: more than
        /// half never reached it).
        converged: Option<f64>,
        by_paper_convergence: Estimate,
        last_10: Estimate,
        /// Per seed.
        returns: Vec<f64>,
        successes: Vec<f64>,
        /// Iterations to the suite's level, censored at the budget.
        converged_at: Times,
        window: Sample,
        last_10s: Sample,
        /// Iterations its runs made.
        iterations: usize,
        runs: Vec<RunResult>,
    }
    let mut rows: Vec<Vec<Row>> = Vec::new();
    let mut plots = Vec::new();
    for level in &levels {
        let pct = level.percent;
        let mut curves = Vec::new();
        let mut level_rows = Vec::new();
        for (method, label, experiment) in level.methods() {
            let runs = results.get(experiment).unwrap_or_default();
            let iterations = runs.iter().map(|r| r.progress.len()).min().unwrap_or(0);
            // Per seed first; the row's estimates are made from these.
            let returns: Vec<f64> = runs.iter().map(RunResult::final_return).collect();
            let (converged_at, _) = report.times_to(experiment, runs, "noise level", spec.level);
            // Only runs that reached the window's end have a value there.
            let in_window: Vec<f64> = runs
                .iter()
                .map(|r| {
                    if r.progress.len() >= window.1 {
                        r.batch_return_over(window.0, window.1)
                    } else {
                        f64::NAN
                    }
                })
                .collect();
            let last_10s = Sample::of(experiment, runs, "final_batch_return");
            let converged = kaplan_meier_median(&converged_at.times);
            let row = Row {
                final_return: Estimate::of(&returns),
                success: Rate::of(
                    &runs
                        .iter()
                        .map(RunResult::final_success_of)
                        .collect::<Vec<_>>(),
                ),
                converged,
                by_paper_convergence: Estimate::of(&in_window),
                last_10: Estimate::of(&last_10s.values),
                returns,
                successes: runs.iter().map(RunResult::final_success).collect(),
                converged_at,
                window: Sample::derived(runs, in_window),
                last_10s,
                iterations,
                runs: runs.to_vec(),
            };
            let _ = writeln!(
                report.md,
                "| {pct}% | {label} | {iterations} | {} | {} | {} | {} | {} |",
                row.final_return.show(),
                row.success.show(),
                show_median(row.converged),
                row.by_paper_convergence.show(),
                row.last_10.show()
            );
            report.table(
                format!("noise {pct}% {method}"),
                json!({
                    "final_return": row.final_return, "success": row.success,
                    "converged_at": row.converged,
                    format!("batch_return_{}_{}", window.0, window.1): row.by_paper_convergence,
                    "batch_return_last_10": row.last_10,
                }),
            );
            curves.push(seed_curve(label, runs));
            level_rows.push(row);
        }
        let file = format!("noise_{pct:02}.svg");
        let png = report.figure(
            &file,
            &comparison_curves(
                &format!("Car-SD, sensing noise {pct}% of each half-range"),
                "TRPO iteration (batch of 4,000 steps)",
                "average return per episode (undiscounted)",
                &curves,
                &[],
            ),
        )?;
        plots.push(format!("![noise {pct}%]({png})\n"));
        rows.push(level_rows);
    }
    report.md.push('\n');
    report.md.push_str(&plots.join("\n"));
    // What the meta-policies had to work with: the GRU basis policies of each level.
    report.md.push_str("\nThe basis policies of each level, over 200 seeded episodes (SPEC 3.2's conditions: each >= 90% on its own map, < 40% alone on the split task, >= 90% composed region by region):\n\n| noise | D1 policy: own map / split task | D2 policy: own map / split task | region-matched composition | conditions |\n|---|---|---|---|---|\n");
    for level in &levels {
        let pct = level.percent;
        let Some(b) = results
            .get(&level.meta_gru)
            .and_then(|runs| runs.first())
            .and_then(|r| r.basis.as_ref())
        else {
            continue;
        };
        let cells = BasisCells::of(b);
        let _ = writeln!(
            report.md,
            "| {pct}% | {} | {} | {} | {} |",
            cells.policy(0),
            cells.policy(1),
            cells.composed,
            if cells.conditions_hold {
                "hold"
            } else {
                "**do not all hold**"
            }
        );
    }
    report.md.push('\n');
    let (meta_gru, meta_mlp, new_gru, new_mlp) = (0, 1, 2, 3);
    let show_levels = |f: &dyn Fn(&[Row]) -> String| {
        levels
            .iter()
            .zip(&rows)
            .map(|(level, r)| format!("{}%: {}", level.percent, f(r)))
            .collect::<Vec<_>>()
            .join("; ")
    };

    // 1. The meta-policy converges in about `at` iterations, to a policy that succeeds:
    //    seed by seed, at every level, for both meta-policies.
    let converges = |r: &Row, label: String| -> Finding {
        Finding::per_seed(
            label,
            &r.runs,
            r.converged_at
                .times
                .iter()
                .zip(&r.successes)
                .map(|(c, s)| {
                    matches!(c, Time::Reached(t) if *t <= spec.converged_by as f64) && *s >= 0.9
                })
                .collect(),
        )
    };
    report.verdict(
        format!("Sensing noise: the meta-policy (GRU and MLP) converges in ~{at} iterations (its 10-iteration mean batch return reaches {:.1} by iteration {}, final success >= 90%) at every magnitude", spec.level, spec.converged_by),
        report.needs_the_budget().unwrap_or_else(|| Finding::every(
            levels
                .iter()
                .zip(&rows)
                .flat_map(|(l, r)| {
                    [
                        converges(&r[meta_gru], format!("GRU meta-policy, {}%", l.percent)),
                        converges(&r[meta_mlp], format!("MLP meta-policy, {}%", l.percent)),
                    ]
                })
                .collect::<Vec<_>>(),
        )),
        show_levels(&|r| {
            format!(
                "GRU at {} ({}), MLP at {} ({})",
                show_median(r[meta_gru].converged),
                r[meta_gru].success.show(),
                show_median(r[meta_mlp].converged),
                r[meta_mlp].success.show()
            )
        }),
    );
    // 2. After many more iterations the new policy is still below the meta-policy at
    //    `at`: each new policy's last 10 iterations against each meta-policy's window,
    //    seed by seed. Runs that stop before the window cannot say.
    let shortest = rows
        .iter()
        .flat_map(|r| [r[meta_gru].iterations, r[meta_mlp].iterations])
        .min()
        .unwrap_or(0);
    let behind = if shortest < window.1 {
        report.too_short(window.1, shortest)
    } else {
        // Different experiments: not pairs (Welch).
        let names = ["GRU meta", "MLP meta", "GRU new", "MLP new"];
        Finding::every(
            levels
                .iter()
                .zip(&rows)
                .flat_map(|(l, r)| {
                    [meta_gru, meta_mlp].into_iter().flat_map(move |m| {
                        [new_gru, new_mlp].into_iter().map(move |n| {
                            Finding::greater_unpaired(
                                format!("{} > {}, {}%", names[m], names[n], l.percent),
                                &r[m].window,
                                &r[n].last_10s,
                            )
                        })
                    })
                })
                .collect::<Vec<_>>(),
        )
    };
    report.verdict(
        format!("Sensing noise: the new policy (GRU and MLP) after {new_iterations} iterations is still below the meta-policy after {at} (batch return of its last 10 iterations < the meta-policies' over iterations {}-{})", window.0, window.1),
        behind,
        show_levels(&|r| {
            format!(
                "new {} / {} vs meta {} / {} (GRU / MLP)",
                r[new_gru].last_10.show(),
                r[new_mlp].last_10.show(),
                r[meta_gru].by_paper_convergence.show(),
                r[meta_mlp].by_paper_convergence.show()
            )
        }),
    );
    // 3. The paper's surprise: the memory-less meta-policy converges faster: its
    //    iterations to the level against the GRU one's, two experiments whose runs
    //    are not pairs (Gehan's test, censored runs scored by their bounds).
    report.verdict(
        "Sensing noise: a memory-less (MLP) meta-policy converges faster than a GRU one at every magnitude",
        report.needs_the_budget().unwrap_or_else(|| Finding::every(
            levels
                .iter()
                .zip(&rows)
                .map(|(l, r)| {
                    Finding::sooner(
                        format!("MLP before GRU, {}%", l.percent),
                        &r[meta_mlp].converged_at,
                        &r[meta_gru].converged_at,
                        Side::Greater,
                    )
                })
                .collect::<Vec<_>>(),
        )),
        show_levels(&|r| {
            format!(
                "MLP at {} vs GRU at {}",
                show_median(r[meta_mlp].converged),
                show_median(r[meta_gru].converged)
            )
        }),
    );
    // 4 and 5: what grows with the noise, from the smallest magnitude to the largest,
    //    seed by seed.
    let (low, high) = (&rows[0], &rows[rows.len() - 1]);
    // Seed i of every method (the methods of a level share its seeds 0..n).
    let per_seed = |r: &[Row], f: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let n = r.iter().map(|m| m.returns.len()).min().unwrap_or(0);
        (0..n).map(f).collect()
    };
    let gru_gain = |r: &[Row]| per_seed(r, &|i| r[new_gru].returns[i] - r[new_mlp].returns[i]);
    let quick = report.quick;
    let one_level = || {
        Finding::not_measured(if quick {
            "in quick mode (one noise level ran)".to_string()
        } else {
            "one noise level ran".to_string()
        })
    };
    // Seed i's difference of two experiments' independent runs; the two levels'
    // differences are not pairs either (Welch).
    let grows = |f: &dyn Fn(&[Row]) -> Vec<f64>| {
        let (h, l) = (f(high), f(low));
        let sample = |v: Vec<f64>, r: &[Row]| Sample::derived(&r[new_gru].runs[..v.len()], v);
        let (h, l) = (sample(h, high), sample(l, low));
        Finding::all(vec![
            Finding::greater_unpaired("larger at the largest magnitude", &h, &l),
            Finding::at_least("positive at the largest magnitude", &h, 0.0),
        ])
    };
    let finding = if levels.len() > 1 {
        grows(&gru_gain)
    } else {
        one_level()
    };
    report.verdict(
        "Sensing noise: a history-dependent (GRU) new policy gains on a memory-less one as the noise grows (its return lead is larger, and positive, at the largest magnitude)",
        finding,
        show_levels(&|r| format!("GRU - MLP return {}", Estimate::of(&gru_gain(r)).show())),
    );
    let meta_lead = |r: &[Row]| {
        per_seed(r, &|i| {
            r[meta_gru].returns[i].max(r[meta_mlp].returns[i])
                - r[new_gru].returns[i].max(r[new_mlp].returns[i])
        })
    };
    let finding = if levels.len() > 1 {
        grows(&meta_lead)
    } else {
        one_level()
    };
    report.verdict(
        "Sensing noise: the meta-policy's lead over the new policy grows with the noise (best meta minus best new return, seed by seed: larger at the largest magnitude than at the smallest, and positive there)",
        finding,
        show_levels(&|r| format!("lead {}", Estimate::of(&meta_lead(r)).show())),
    );
    Ok(())
}
