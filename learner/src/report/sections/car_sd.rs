//! Car-SD (paper Fig. 4): the meta-policy against each basis policy alone, voting,
//! the transition estimator, UCB1's choice and the new policy; the learning curves;
//! and the claims about the ratio to the next best composition, the ordering, and
//! the exploration saved.

use serde_json::json;

use super::Results;
use crate::compare::Baselines;
use crate::error::Result;
use crate::plots::{Level, comparison_curves};
use crate::report::render::{Report, seed_curve};
use crate::report::stats::{Estimate, RunResult};
use crate::report::suite::CarSdSection;
use metapolicy_common::evaluation::EvaluationSummary;

/// (returns, success rates) of one baseline over the meta runs that have it.
fn baseline(
    runs: &[RunResult],
    pick: impl Fn(&Baselines) -> Option<&EvaluationSummary>,
) -> (Vec<f64>, Vec<f64>) {
    runs.iter()
        .filter_map(|r| r.summary.baselines.as_ref())
        .filter_map(pick)
        .map(|e| (e.average_return, e.success_rate))
        .unzip()
}

pub fn write(report: &mut Report, spec: &CarSdSection, results: &Results) -> Result<()> {
    let Some(meta) = results.get(&spec.meta) else {
        return Ok(());
    };
    let new = spec.new.as_deref().and_then(|n| results.get(n));
    let paper = &spec.paper;
    let returns = |runs: &[RunResult]| {
        Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>())
    };
    let successes = |runs: &[RunResult]| {
        Estimate::of(
            &runs
                .iter()
                .map(RunResult::final_success)
                .collect::<Vec<_>>(),
        )
    };
    let (meta_return, meta_success) = (returns(meta), successes(meta));
    // Each basis policy alone; the best is the better by mean return.
    let basis_names: Vec<String> = meta
        .first()
        .and_then(|r| r.summary.baselines.as_ref())
        .map(|b| b.basis_alone.iter().map(|a| a.name.clone()).collect())
        .unwrap_or_default();
    let basis: Vec<(String, Vec<f64>, Vec<f64>)> = basis_names
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            let (r, s) = baseline(meta, |b| b.basis_alone.get(i).map(|a| &a.evaluation));
            (name, r, s)
        })
        .collect();
    let best = basis
        .iter()
        .max_by(|a, b| Estimate::of(&a.1).mean.total_cmp(&Estimate::of(&b.1).mean));
    let voting = baseline(meta, |b| b.voting.as_ref());
    let estimator = baseline(meta, |b| Some(&b.transition_estimator));
    let ucb = baseline(meta, |b| b.ucb_choice.as_ref());
    let meta_iterations = meta.first().map_or(0, |r| r.progress.len());
    let new_iterations = new.and_then(|n| n.first()).map_or(0, |r| r.progress.len());

    report.md.push_str("## Car-SD: meta-policy vs the baselines (paper Fig. 4)\n\n| method | paper's return | our return | our success rate |\n|---|---|---|---|\n");
    let mut row = |name: &str, paper: String, r: Estimate, s: Estimate| {
        report.md.push_str(&format!(
            "| {name} | {paper} | {} | {} |\n",
            r.show(),
            s.percent().show() + " %"
        ));
        report.table(
            name,
            json!({ "paper": paper, "return": r, "success_rate": s }),
        );
    };
    for (name, r, s) in &basis {
        let paper_value = if Some(name) == best.map(|b| &b.0) {
            format!("{:.2} (best)", paper.best_basis)
        } else {
            String::new()
        };
        row(
            &format!("basis policy {name} alone"),
            paper_value,
            Estimate::of(r),
            Estimate::of(s),
        );
    }
    row(
        "voting",
        format!("{:.2}", paper.voting),
        Estimate::of(&voting.0),
        Estimate::of(&voting.1),
    );
    row(
        "transition estimator",
        format!("{:.2}", paper.transition_estimator),
        Estimate::of(&estimator.0),
        Estimate::of(&estimator.1),
    );
    row(
        "UCB1 best-in-set (its choice)",
        String::new(),
        Estimate::of(&ucb.0),
        Estimate::of(&ucb.1),
    );
    if let Some(n) = new {
        row(
            &format!("new policy, {new_iterations} iterations"),
            format!("{:.2} ({} iterations)", paper.new, paper.new_iterations),
            returns(n),
            successes(n),
        );
    }
    row(
        &format!("meta-policy (MLP), {meta_iterations} iterations"),
        format!("{:.2} ({} iterations)", paper.meta, paper.meta_iterations),
        meta_return,
        meta_success,
    );

    // The learning curves, with the fixed baselines as levels.
    let mut curves = vec![seed_curve("meta-policy", meta)];
    if let Some(n) = new {
        curves.push(seed_curve("new policy", n));
    }
    let mut levels: Vec<Level> = Vec::new();
    if let Some((name, r, _)) = best {
        levels.push(Level {
            label: format!("best basis alone ({name})"),
            value: Estimate::of(r).mean,
        });
    }
    levels.push(Level {
        label: "voting".into(),
        value: Estimate::of(&voting.0).mean,
    });
    levels.push(Level {
        label: "transition estimator".into(),
        value: Estimate::of(&estimator.0).mean,
    });
    report.figure(
        "car_sd_curves.svg",
        &comparison_curves(
            "Car-SD: batch average return while training",
            "TRPO iteration (batch of 1,000 steps)",
            "average return per episode (undiscounted)",
            &curves,
            &levels,
        ),
    )?;
    report
        .md
        .push_str("\n![Car-SD learning curves](car_sd_curves.svg)\n\n");

    // Claim 1: the meta-policy's return is a multiple of the next best composition's.
    let best_return = best.map_or(f64::NAN, |b| Estimate::of(&b.1).mean);
    let compositions = [
        ("voting", Estimate::of(&voting.0).mean),
        ("transition estimator", Estimate::of(&estimator.0).mean),
        ("best basis alone", best_return),
        ("UCB1 choice", Estimate::of(&ucb.0).mean),
    ];
    let (next_name, next) = compositions
        .iter()
        .filter(|c| c.1.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .copied()
        .unwrap_or(("none", f64::NAN));
    let ratio = meta_return.mean / next;
    let min_ratio = spec.claims.min_ratio;
    report.verdict(
        format!(
            "Car-SD: the meta-policy's return is >= {min_ratio}x the next best composition's (paper: {:.2} / {:.2} = {:.2}x)",
            paper.meta,
            paper.voting,
            paper.meta / paper.voting
        ),
        (next > 0.0).then_some(ratio >= min_ratio),
        if next > 0.0 {
            format!("{:.2} / {next:.2} ({next_name}) = {ratio:.2}x", meta_return.mean)
        } else {
            format!(
                "the next best composition ({next_name}) returns {next:.2} <= 0: no ratio; the meta-policy returns {:.2}",
                meta_return.mean
            )
        },
    );
    // Claim 2: meta > voting > best basis (the paper's Fig. 4), in return and in
    // success rate.
    let best_success = best.map_or(f64::NAN, |b| Estimate::of(&b.2).mean);
    let orderings = [
        (
            "return",
            [meta_return.mean, Estimate::of(&voting.0).mean, best_return],
            1.0,
            "",
        ),
        (
            "success rate",
            [
                meta_success.mean,
                Estimate::of(&voting.1).mean,
                best_success,
            ],
            100.0,
            "%",
        ),
    ];
    for (what, [m, v, b], scale, unit) in orderings {
        report.verdict(
            format!("Car-SD: meta-policy > voting > best basis policy alone, in {what}"),
            Some(m > v && v > b),
            format!(
                "{:.2}{unit} > {:.2}{unit} > {:.2}{unit}",
                m * scale,
                v * scale,
                b * scale
            ),
        );
    }
    // Claim 3: the new policy's final reward with much less exploration.
    if let Some(n) = new {
        let target = Estimate::of(&n.iter().map(RunResult::final_level).collect::<Vec<_>>()).mean;
        let steps = |runs: &[RunResult]| -> Vec<f64> {
            runs.iter()
                .map(|r| r.to_reach(target).map_or(f64::NAN, |(_, s)| s))
                .collect()
        };
        let (m, nw) = (Estimate::of(&steps(meta)), Estimate::of(&steps(n)));
        let reached = meta.iter().filter(|r| r.to_reach(target).is_some()).count();
        let saving = 1.0 - m.mean / nw.mean;
        let bound = spec.claims.exploration_saving;
        report.verdict(
            format!(
                "Car-SD: the meta-policy reaches the new policy's final reward with >= {:.0}% less exploration (env steps)",
                100.0 * bound
            ),
            (m.mean.is_finite() && nw.mean.is_finite()).then_some(saving >= bound),
            format!(
                "new policy's final level {target:.2}: meta-policy {:.0} steps ({reached}/{} seeds reach it), new policy {:.0} steps: {:.0}% less",
                m.mean,
                meta.len(),
                nw.mean,
                100.0 * saving
            ),
        );
        let conv = |runs: &[RunResult]| {
            Estimate::of(
                &runs
                    .iter()
                    .map(|r| r.converged_at().unwrap_or(f64::NAN))
                    .collect::<Vec<_>>(),
            )
        };
        report.md.push_str(&format!(
            "Converged (definition above) after {} iterations for the meta-policy and {} for the new policy.\n\n",
            conv(meta).show(),
            conv(n).show()
        ));
    }
    let seeds: Vec<String> = meta.iter().map(|r| r.seed.to_string()).collect();
    report.md.push_str(&format!(
        "Seeds {}. Our Car-SD rewards (SPEC 3.2): -0.01 x distance to the goal per step, +100 at the goal, -10 for a wall (which ends the episode), horizon 500 steps. A failing policy that hits a wall early loses less than one that wanders for 500 steps, which is why returns and success rates can rank the failing baselines differently.\n\n",
        seeds.join(", ")
    ));
    Ok(())
}
