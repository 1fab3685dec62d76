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

/// The rates alone, one per seed.
fn rates(seeds: &[SeedRate]) -> Vec<f64> {
    seeds.iter().map(|s| s.0).collect()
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
    let successes = |runs: &[RunResult]| -> Vec<SeedRate> {
        runs.iter().map(RunResult::final_success_of).collect()
    };
    let meta_returns: Vec<f64> = meta.iter().map(RunResult::final_return).collect();
    let meta_successes = successes(meta);
    let meta_return = returns(meta);
    let basis = basis_alone(meta);
    let best = best_by_return(&basis);
    let voting = baseline(meta, |b| b.voting.as_ref());
    let estimator = baseline(meta, |b| Some(&b.transition_estimator));
    let ucb = baseline(meta, |b| b.ucb_choice.as_ref());
    let meta_iterations = meta.first().map_or(0, |r| r.progress.len());
    let new_iterations = new.and_then(|n| n.first()).map_or(0, |r| r.progress.len());

    report.md.push_str("## Car-SD: meta-policy vs the baselines (paper Fig. 4)\n\n| method | paper's return | our return | our success rate |\n|---|---|---|---|\n");
    let mut row = |name: &str, paper: String, r: Estimate, s: Rate| {
        report.md.push_str(&format!(
            "| {name} | {paper} | {} | {} |\n",
            r.show(),
            s.show()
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
            Rate::of(s),
        );
    }
    row(
        "voting",
        format!("{:.2}", paper.voting),
        Estimate::of(&voting.0),
        Rate::of(&voting.1),
    );
    row(
        "transition estimator",
        format!("{:.2}", paper.transition_estimator),
        Estimate::of(&estimator.0),
        Rate::of(&estimator.1),
    );
    row(
        "UCB1 best-in-set (its choice)",
        String::new(),
        Estimate::of(&ucb.0),
        Rate::of(&ucb.1),
    );
    if let Some(n) = new {
        row(
            &format!("new policy, {new_iterations} iterations"),
            format!("{:.2} ({} iterations)", paper.new, paper.new_iterations),
            returns(n),
            Rate::of(&successes(n)),
        );
    }
    row(
        &format!("meta-policy (MLP), {meta_iterations} iterations"),
        format!("{:.2} ({} iterations)", paper.meta, paper.meta_iterations),
        meta_return,
        Rate::of(&meta_successes),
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

    // Claim 1: the meta-policy's return is a multiple of the next best composition's,
    // seed by seed (meta_i - r x next_i > 0).
    let best_returns = best.map(|b| b.1.clone()).unwrap_or_default();
    let compositions = [
        ("voting", &voting.0),
        ("transition estimator", &estimator.0),
        ("best basis alone", &best_returns),
        ("UCB1 choice", &ucb.0),
    ];
    let (next_name, next_values) = compositions
        .iter()
        .filter(|c| Estimate::of(c.1).mean.is_finite())
        .max_by(|a, b| Estimate::of(a.1).mean.total_cmp(&Estimate::of(b.1).mean))
        .map_or(("none", Vec::new()), |c| (c.0, c.1.clone()));
    let next = Estimate::of(&next_values).mean;
    let ratio = meta_return.mean / next;
    let min_ratio = spec.claims.min_ratio;
    let scaled: Vec<f64> = next_values.iter().map(|v| min_ratio * v).collect();
    report.verdict(
        format!(
            "Car-SD: the meta-policy's return is >= {min_ratio}x the next best composition's (paper: {:.2} / {:.2} = {:.2}x)",
            paper.meta,
            paper.voting,
            paper.meta / paper.voting
        ),
        if next > 0.0 {
            Finding::greater(&meta_returns, &scaled)
        } else {
            Finding::not_measured(format!(
                "the next best composition ({next_name}) returns {next:.2} <= 0, so there is no ratio"
            ))
        },
        if next > 0.0 {
            format!(
                "{} / {} ({next_name}) = {ratio:.2}x",
                meta_return.show(),
                Estimate::of(&next_values).show()
            )
        } else {
            format!("the meta-policy returns {}", meta_return.show())
        },
    );
    // Claim 2: meta > voting > best basis (the paper's Fig. 4), in return and in
    // success rate, each step seed by seed.
    // The best basis policy alone by success rate (it need not be the best by return).
    let best_rates = basis
        .iter()
        .map(|b| rates(&b.2))
        .max_by(|a, b| Estimate::of(a).mean.total_cmp(&Estimate::of(b).mean))
        .unwrap_or_default();
    let orderings = [
        (
            "return",
            [meta_returns.clone(), voting.0.clone(), best_returns.clone()],
            1.0,
            "",
        ),
        (
            "success rate",
            [rates(&meta_successes), rates(&voting.1), best_rates],
            100.0,
            "%",
        ),
    ];
    for (what, [m, v, b], scale, unit) in orderings {
        let mean = |x: &[f64]| scale * Estimate::of(x).mean;
        report.verdict(
            format!("Car-SD: meta-policy > voting > best basis policy alone, in {what}"),
            Finding::all(&[Finding::greater(&m, &v), Finding::greater(&v, &b)]),
            format!(
                "{:.2}{unit} > {:.2}{unit} > {:.2}{unit} (means)",
                mean(&m),
                mean(&v),
                mean(&b)
            ),
        );
    }
    // Claim 3: the new policy's final reward with much less exploration: each meta
    // seed's steps to reach it against the new policy's mean; a seed that never
    // reaches it counts at its budget (censored).
    if let Some(n) = new {
        let target = Estimate::of(&n.iter().map(RunResult::final_level).collect::<Vec<_>>()).mean;
        let steps = |runs: &[RunResult]| -> (Vec<f64>, usize) {
            let v: Vec<(f64, bool)> = runs
                .iter()
                .map(|r| r.steps_to_reach_censored(target))
                .collect();
            (
                v.iter().map(|x| x.0).collect(),
                v.iter().filter(|x| x.1).count(),
            )
        };
        let ((m, m_censored), (nw, nw_censored)) = (steps(meta), steps(n));
        let nw_mean = Estimate::of(&nw).mean;
        let savings: Vec<f64> = m.iter().map(|s| 1.0 - s / nw_mean).collect();
        let bound = spec.claims.exploration_saving;
        // mean(meta) <= (1 - bound) mean(new), the two experiments' runs unpaired: a
        // censored meta seed (its true count higher) leans towards "holds", a censored
        // new one towards "does not hold".
        let allowed: Vec<f64> = nw.iter().map(|s| (1.0 - bound) * s).collect();
        report.verdict(
            format!(
                "Car-SD: the meta-policy reaches the new policy's final reward with >= {:.0}% less exploration (env steps)",
                100.0 * bound
            ),
            Finding::greater_unpaired(&allowed, &m).censored(m_censored, nw_censored),
            format!(
                "new policy's final level {target:.2}: meta-policy {} steps ({}/{} seeds reach it), new policy {} steps ({}/{}): {:.0}% less",
                Estimate::of(&m).show(),
                meta.len() - m_censored,
                meta.len(),
                Estimate::of(&nw).show(),
                n.len() - nw_censored,
                n.len(),
                100.0 * Estimate::of(&savings).mean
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
    let seeds: Vec<String> = meta.iter().map(|r| r.seed.to_string()).collect();
    report.md.push_str(&format!(
        "Seeds {}. {} A failing policy that hits a wall early loses less than one that wanders for 500 steps, which is why returns and success rates can rank the failing baselines differently.\n\n",
        seeds.join(", "),
        spec.setting
    ));
    Ok(())
}
