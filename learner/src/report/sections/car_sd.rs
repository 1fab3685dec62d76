//! Car-SD (paper Fig. 4): the meta-policy against each basis policy alone, voting,
//! the transition estimator, UCB1's choice and the new policy; the learning curves;
//! and the claims about the ratio to the next best composition, the ordering, and
//! the exploration saved.

use serde_json::json;

use super::{Results, aggregates};
use crate::compare::Baselines;
use crate::error::Result;
use crate::plots::{Level, comparison_curves};
use crate::report::cells;
use crate::report::inference::Side;
use crate::report::inference::censored::kaplan_meier_median;
use crate::report::question::{Sample, Times};
use crate::report::render::{Report, seed_curve};
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::suite::CarSdSection;
use crate::report::verdict::Finding;
use metapolicy_common::evaluation::EvaluationSummary;

/// One seed's (success rate, evaluation episodes).
type SeedRate = (f64, usize);

/// (returns, (success rate, episodes)) of one baseline, indexed like the meta runs
/// (seed by seed): NaN where a run has no such baseline, so that pairs stay pairs.
fn baseline(
    runs: &[RunResult],
    pick: impl Fn(&Baselines) -> Option<&EvaluationSummary>,
) -> (Vec<f64>, Vec<SeedRate>) {
    runs.iter()
        .map(|r| r.summary.baselines.as_ref().and_then(&pick))
        .map(|e| {
            e.map_or((f64::NAN, (f64::NAN, 0)), |e| {
                (e.average_return, (e.success_rate, e.episodes))
            })
        })
        .unzip()
}

/// Each basis policy alone: (name, returns, rates), seed by seed.
type BasisAlone = (String, Vec<f64>, Vec<SeedRate>);

/// Each basis policy alone, from the meta runs' baselines.
fn basis_alone(meta: &[RunResult]) -> Vec<BasisAlone> {
    let names: Vec<String> = meta
        .first()
        .and_then(|r| r.summary.baselines.as_ref())
        .map(|b| b.basis_alone.iter().map(|a| a.name.clone()).collect())
        .unwrap_or_default();
    names
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            let (r, s) = baseline(meta, |b| b.basis_alone.get(i).map(|a| &a.evaluation));
            (name, r, s)
        })
        .collect()
}

/// The best basis policy alone: the better by mean return.
fn best_by_return(basis: &[BasisAlone]) -> Option<&BasisAlone> {
    basis
        .iter()
        .max_by(|a, b| Estimate::of(&a.1).mean.total_cmp(&Estimate::of(&b.1).mean))
}

/// The fixed compositions' returns of meta runs, seed by seed: what the calibration
/// compares with the paper's numbers.
pub(super) struct CompositionReturns {
    pub best_basis: Vec<f64>,
    pub voting: Vec<f64>,
    pub transition_estimator: Vec<f64>,
}

pub(super) fn composition_returns(meta: &[RunResult]) -> CompositionReturns {
    let basis = basis_alone(meta);
    CompositionReturns {
        best_basis: best_by_return(&basis)
            .map(|b| b.1.clone())
            .unwrap_or_default(),
        voting: baseline(meta, |b| b.voting.as_ref()).0,
        transition_estimator: baseline(meta, |b| Some(&b.transition_estimator)).0,
    }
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
    let meta_return = returns(meta);
    let basis = basis_alone(meta);
    let best = best_by_return(&basis);
    let voting = baseline(meta, |b| b.voting.as_ref());
    let estimator = baseline(meta, |b| Some(&b.transition_estimator));
    let meta_iterations = meta.first().map_or(0, |r| r.progress.len());
    let new_iterations = new.and_then(|n| n.first()).map_or(0, |r| r.progress.len());

    report.md.push_str("## Car-SD: meta-policy vs the baselines (paper Fig. 4)\n\n| method | paper's return | our return | our success rate |\n|---|---|---|---|\n");
    // Each row cites the run fields it is computed from (report.json's runs).
    let episodes = |runs: &[RunResult]| -> Vec<usize> {
        runs.iter().map(|r| r.final_success_of().1).collect()
    };
    let mut row = |name: &str,
                   paper: String,
                   (experiment, runs): (&str, &[RunResult]),
                   field: &str| {
        let (return_field, success_field) = match field {
            "" => ("final_return".to_string(), "final_success".to_string()),
            key => (
                format!("baselines.{key}.return"),
                format!("baselines.{key}.success"),
            ),
        };
        let r = Sample::of(experiment, runs, &return_field);
        let s = Sample::of(experiment, runs, &success_field);
        let rate_of = Rate::of(
            &s.values
                .iter()
                .copied()
                .zip(episodes(runs))
                .collect::<Vec<_>>(),
        );
        report.md.push_str(&format!(
            "| {name} | {paper} | {} | {} |\n",
            Estimate::of(&r.values).show(),
            rate_of.show()
        ));
        report.table(
            name,
            json!({ "paper": paper, "return": cells::estimate(&r), "success_rate": cells::rate(&s, &episodes(runs)) }),
        );
    };
    let meta_of = (spec.meta.as_str(), meta);
    for (name, _, _) in &basis {
        let paper_value = if Some(name) == best.map(|b| &b.0) {
            format!("{:.2} (best)", paper.best_basis)
        } else {
            String::new()
        };
        row(
            &format!("basis policy {name} alone"),
            paper_value,
            meta_of,
            &format!("basis:{name}"),
        );
    }
    row("voting", format!("{:.2}", paper.voting), meta_of, "voting");
    row(
        "transition estimator",
        format!("{:.2}", paper.transition_estimator),
        meta_of,
        "transition_estimator",
    );
    row(
        "UCB1 best-in-set (its choice)",
        String::new(),
        meta_of,
        "ucb_choice",
    );
    if let (Some(n), Some(new_name)) = (new, spec.new.as_deref()) {
        row(
            &format!("new policy, {new_iterations} iterations"),
            format!("{:.2} ({} iterations)", paper.new, paper.new_iterations),
            (new_name, n),
            "",
        );
    }
    row(
        &format!("meta-policy (MLP), {meta_iterations} iterations"),
        format!("{:.2} ({} iterations)", paper.meta, paper.meta_iterations),
        meta_of,
        "",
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
    let png = report.figure(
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
        .push_str(&format!("\n![Car-SD learning curves]({png})\n\n"));

    // rliable's aggregates of the table's methods, and their performance profiles.
    let scores = |name: &str, r: &Sample, s: &Sample| aggregates::Scores {
        name: name.into(),
        returns: r.values.clone(),
        successes: s.values.clone(),
    };
    let f = |name: &str| Sample::of(&spec.meta, meta, name);
    let mut methods = vec![scores(
        "meta-policy",
        &f("final_return"),
        &f("final_success"),
    )];
    for (label, key) in [
        ("voting", "voting"),
        ("transition estimator", "transition_estimator"),
        ("UCB1 choice", "ucb_choice"),
    ] {
        methods.push(scores(
            label,
            &f(&format!("baselines.{key}.return")),
            &f(&format!("baselines.{key}.success")),
        ));
    }
    if let Some((name, _, _)) = best {
        methods.push(scores(
            &format!("best basis alone ({name})"),
            &f(&format!("baselines.basis:{name}.return")),
            &f(&format!("baselines.basis:{name}.success")),
        ));
    }
    if let (Some(n), Some(new_name)) = (new, spec.new.as_deref()) {
        let g = |field: &str| Sample::of(new_name, n, field);
        methods.push(scores(
            "new policy",
            &g("final_return"),
            &g("final_success"),
        ));
    }
    aggregates::write(
        report,
        "Car-SD aggregates",
        &methods,
        Some((
            "car_sd_profiles.svg",
            "Car-SD: performance profiles of the final return",
        )),
    )?;

    // Claim 1: the meta-policy's return is a multiple of the next best composition's,
    // seed by seed (meta_i - r x next_i > 0, paired: the same evaluation episodes).
    let field = |name: &str| Sample::of(&spec.meta, meta, name);
    let best_returns = best.map_or_else(Sample::default, |b| {
        field(&format!("baselines.basis:{}.return", b.0))
    });
    let compositions = [
        ("voting", field("baselines.voting.return")),
        (
            "transition estimator",
            field("baselines.transition_estimator.return"),
        ),
        ("best basis alone", best_returns.clone()),
        ("UCB1 choice", field("baselines.ucb_choice.return")),
    ];
    let (next_name, next_values) = compositions
        .iter()
        .filter(|c| c.1.mean().is_finite())
        .max_by(|a, b| a.1.mean().total_cmp(&b.1.mean()))
        .map_or(("none", Sample::default()), |c| (c.0, c.1.clone()));
    let next = next_values.mean();
    let ratio = meta_return.mean / next;
    let min_ratio = spec.claims.min_ratio;
    let meta_sample = field("final_return");
    report.verdict(
        format!(
            "Car-SD: the meta-policy's return is >= {min_ratio}x the next best composition's (paper: {:.2} / {:.2} = {:.2}x)",
            paper.meta,
            paper.voting,
            paper.meta / paper.voting
        ),
        if next > 0.0 {
            Finding::greater(
                format!("meta-policy > {min_ratio} x {next_name}"),
                &meta_sample,
                &next_values.scaled(min_ratio),
            )
        } else {
            Finding::not_measured(format!(
                "the next best composition ({next_name}) returns {next:.2} <= 0, so there is no ratio"
            ))
        },
        if next > 0.0 {
            format!(
                "{} / {} ({next_name}) = {ratio:.2}x",
                meta_return.show(),
                Estimate::of(&next_values.values).show()
            )
        } else {
            format!("the meta-policy returns {}", meta_return.show())
        },
    );
    // Claim 2: meta > voting > best basis (the paper's Fig. 4), in return and in
    // success rate, each step seed by seed, Holm over the two steps.
    // The best basis policy alone by success rate (it need not be the best by return).
    let best_rates = basis
        .iter()
        .map(|b| field(&format!("baselines.basis:{}.success", b.0)))
        .max_by(|a, b| a.mean().total_cmp(&b.mean()))
        .unwrap_or_default();
    let orderings = [
        (
            "return",
            [
                meta_sample.clone(),
                field("baselines.voting.return"),
                best_returns.clone(),
            ],
            1.0,
            "",
        ),
        (
            "success rate",
            [
                field("final_success"),
                field("baselines.voting.success"),
                best_rates,
            ],
            100.0,
            "%",
        ),
    ];
    for (what, [m, v, b], scale, unit) in orderings {
        report.verdict(
            format!("Car-SD: meta-policy > voting > best basis policy alone, in {what}"),
            Finding::all(vec![
                Finding::greater(format!("meta-policy > voting ({what})"), &m, &v),
                Finding::greater(format!("voting > best basis alone ({what})"), &v, &b),
            ]),
            format!(
                "{:.2}{unit} > {:.2}{unit} > {:.2}{unit} (means)",
                scale * m.mean(),
                scale * v.mean(),
                scale * b.mean()
            ),
        );
    }
    // Claim 3: a level with much less exploration: env steps to the suite's level
    // (a 10-iteration window's mean batch return), the two experiments' runs not
    // pairs: Gehan's test of meta's times before (1 - saving) x the new policy's,
    // censored runs scored by their bounds.
    if let Some(n) = new {
        let new_name = spec.new.as_deref().unwrap_or("new");
        let level = spec.claims.exploration_level;
        let (_, m) = report.times_to(&spec.meta, meta, "exploration", level);
        let (_, nw) = report.times_to(new_name, n, "exploration", level);
        let bound = spec.claims.exploration_saving;
        let median = |t: &Times| {
            kaplan_meier_median(&t.times).map_or("> budget".to_string(), |m| format!("{m:.0}"))
        };
        report.verdict(
            format!(
                "Car-SD: the meta-policy reaches the level {level:.2} with >= {:.0}% less exploration (env steps) than the new policy",
                100.0 * bound
            ),
            Finding::sooner(
                format!("meta-policy's steps before {:.2} x the new policy's", 1.0 - bound),
                &m,
                &nw.scaled(1.0 - bound),
                Side::Greater,
            ),
            format!(
                "Kaplan-Meier median env steps to {level:.2}: meta-policy {} ({}/{} seeds reach it), new policy {} ({}/{})",
                median(&m),
                m.times.len() - m.censored(),
                m.times.len(),
                median(&nw),
                nw.times.len() - nw.censored(),
                nw.times.len(),
            ),
        );
    }
    // Runs of the meta-policy that did not learn the composition, and what they learned.
    let failing: Vec<String> = meta
        .iter()
        .filter(|r| r.final_success() < 0.9)
        .map(|r| {
            format!(
                "seed {} ({:.1}% success; {})",
                r.seed,
                100.0 * r.final_success(),
                r.converged_to()
            )
        })
        .collect();
    if !failing.is_empty() {
        report.md.push_str(&format!(
            "Meta-policy runs below 90% success: {}.\n\n",
            failing.join(", ")
        ));
    }
    report.md.push_str(&format!(
        "Meta-policy: {}. {} A failing policy that hits a wall early loses less than one that wanders for 500 steps, which is why returns and success rates can rank the failing baselines differently.\n\n",
        super::runs_seeds_sets(meta),
        spec.setting
    ));
    Ok(())
}
