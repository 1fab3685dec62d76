//! The paper's first open question, measured: a meta-policy that UCB1 best-in-set
//! initialises (`train.init = "bandit"`) against the plain one, pair by pair (the
//! same domain, basis policies and seeds). Does it begin no worse than the best basis
//! policy alone, and does it converge no slower?

use std::fmt::Write as _;

use serde::Deserialize;

use super::Results;
use crate::report::inference::Side as InferenceSide;
use crate::report::inference::censored::kaplan_meier_median;
use crate::report::question::{Sample, Times};
use crate::report::render::Report;
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::verdict::Finding;

/// `[bandit]`: the pairs of experiments to set side by side.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BanditSection {
    pub pairs: Vec<BanditPair>,
    /// "No slower" allows the bandit run this many env steps more than its plain
    /// pair (the non-inferiority margin, stated before the runs).
    pub margin_env_steps: f64,
}

/// One setting: the plain meta-policy and the bandit-initialised one.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BanditPair {
    /// What the row calls the setting, e.g. "Car-Barrier, 3 distractors".
    pub label: String,
    pub plain: String,
    /// Its runs, or the plain one's, must evaluate each basis policy alone
    /// (`compare.baselines`: the same episodes of the same seed either way, so once
    /// is enough).
    pub bandit: String,
}

impl BanditSection {
    pub fn experiments(&self) -> impl Iterator<Item = &str> {
        self.pairs
            .iter()
            .flat_map(|p| [p.plain.as_str(), p.bandit.as_str()])
    }
}

/// A seed's baselines: the bandit-initialised run's, else the plain one's (the same
/// evaluation episodes and basis policies).
fn baselines<'a>(pair: &(&'a RunResult, &'a RunResult)) -> Option<&'a crate::compare::Baselines> {
    pair.1
        .summary
        .baselines
        .as_ref()
        .or(pair.0.summary.baselines.as_ref())
}

/// Of a seed: the best basis policy alone's evaluation return and the 95% half-width
/// of that mean over its episodes.
fn best_basis_alone(pair: &(&RunResult, &RunResult)) -> Option<(f64, f64)> {
    let b = baselines(pair)?;
    b.basis_alone
        .iter()
        .map(|b| {
            let e = &b.evaluation;
            let n = e.episodes.max(1) as f64;
            (e.average_return, 1.96 * e.std_return / n.sqrt())
        })
        .filter(|(r, _)| r.is_finite())
        .max_by(|a, b| a.0.total_cmp(&b.0))
}

/// A side of a seed's (plain, bandit-initialised) pair.
type Side = for<'x> fn(&'x (&'x RunResult, &'x RunResult)) -> &'x RunResult;

/// A seed's (plain, bandit-initialised) pair, each side.
fn plain_run<'a>(pair: &(&'a RunResult, &'a RunResult)) -> &'a RunResult {
    pair.0
}

fn bandit_run<'a>(pair: &(&'a RunResult, &'a RunResult)) -> &'a RunResult {
    pair.1
}

fn first_return(run: &RunResult) -> f64 {
    run.progress.first().map_or(f64::NAN, |p| p.average_return)
}

/// The runs of both experiments of `pair`, matched by seed.
fn matched<'a>(
    pair: &BanditPair,
    results: &'a Results,
) -> Option<Vec<(&'a RunResult, &'a RunResult)>> {
    let plain = results.get(&pair.plain)?;
    let bandit = results.get(&pair.bandit)?;
    let m: Vec<_> = plain
        .iter()
        .filter_map(|p| bandit.iter().find(|b| b.seed == p.seed).map(|b| (p, b)))
        .collect();
    (!m.is_empty()).then_some(m)
}

pub fn write(report: &mut Report, spec: &BanditSection, results: &Results) {
    let rows: Vec<_> = spec
        .pairs
        .iter()
        .filter_map(|p| Some((p, matched(p, results)?)))
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        report.md,
        "## Future work: a bandit-initialised meta-policy\n\n\
         The paper's first open question: will composing ever begin worse than the best basis policy? With `train.init = \"bandit\"`, UCB1 best-in-set plays whole episodes for `train.bandit.steps` env steps (in the env steps below), then the meta-policy starts with its output layer leaning on the bandit's choice (probability `train.bandit.probability` at every state, the rest spread over the other basis policies). *Best basis alone*: the best of the basis policies on the run's evaluation episodes (± over seeds). *First iteration*: the first training batch's mean return. *Level*: 90% of the way from the plain meta-policy's first-iteration return to its final level (mean batch return of the last 10 iterations), means over seeds; iterations and env steps until the mean batch return of 10 consecutive iterations reaches it, as Kaplan-Meier medians with the runs that reached it. Verdicts: *begins no worse*: the one-sample t test that (bandit-initialised first-iteration return - (best basis alone - its 95% half-width over its episodes)) is above 0; *converges no slower*: the censored sign test that the bandit run reaches the level within `margin_env_steps` of its plain pair, a pair counting only when both of its bounds agree (an undecided pair counts against).\n"
    );
    let _ = writeln!(
        report.md,
        "| setting | seeds | bandit's choice = best basis | best basis alone | first iteration, bandit | first iteration, plain | level | iterations to level, bandit / plain | env steps to level, bandit / plain | final success, bandit / plain (each at its budget) |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for (pair, runs) in rows {
        let best: Vec<Option<(f64, f64)>> = runs.iter().map(best_basis_alone).collect();
        let best_return: Vec<f64> = best.iter().map(|b| b.map_or(f64::NAN, |b| b.0)).collect();
        let first_bandit: Vec<f64> = runs.iter().map(|(_, b)| first_return(b)).collect();
        let first_plain: Vec<f64> = runs.iter().map(|(p, _)| first_return(p)).collect();
        let correct = runs
            .iter()
            .zip(&best)
            .filter(|(pair, best)| {
                let chosen = pair.1.summary.bandit.as_ref().map(|s| s.choice);
                let alone = baselines(pair).map(|bl| &bl.basis_alone);
                match (chosen, alone, best) {
                    (Some(c), Some(alone), Some(best)) => alone
                        .get(c)
                        .is_some_and(|e| e.evaluation.average_return == best.0),
                    _ => false,
                }
            })
            .count();
        let plain_first = Estimate::of(&first_plain).mean;
        let plain_final = Estimate::of(
            &runs
                .iter()
                .map(|(p, _)| p.final_level())
                .collect::<Vec<_>>(),
        )
        .mean;
        let level = plain_first + 0.9 * (plain_final - plain_first);
        // Per seed: iterations and env steps to the level (a 10-iteration window's
        // mean batch return), censored at the budget.
        let name = format!("bandit level ({})", pair.label);
        let (it_b, st_b) = report.times_to(&pair.bandit, runs.iter().map(|r| r.1), &name, level);
        let (it_p, st_p) = report.times_to(&pair.plain, runs.iter().map(|r| r.0), &name, level);
        let shown = |t: &Times| {
            let median =
                kaplan_meier_median(&t.times).map_or("> budget".to_string(), |m| format!("{m:.0}"));
            format!(
                "{median} ({}/{})",
                t.times.len() - t.censored(),
                t.times.len()
            )
        };
        let success = |of: Side| {
            let rates: Vec<(f64, usize)> = runs.iter().map(|r| of(r).final_success_of()).collect();
            Rate::of(&rates).show()
        };
        let budget = |run: &RunResult| run.summary.iterations;
        let _ = writeln!(
            report.md,
            "| {} | {} | {correct}/{} | {} | {} | {} | {level:.2} | {} / {} | {} / {} | {} / {} ({} / {} iterations) |",
            pair.label,
            runs.len(),
            runs.len(),
            Estimate::of(&best_return).show(),
            Estimate::of(&first_bandit).show(),
            Estimate::of(&first_plain).show(),
            shown(&it_b),
            shown(&it_p),
            shown(&st_b),
            shown(&st_p),
            success(bandit_run),
            success(plain_run),
            budget(runs[0].1),
            budget(runs[0].0),
        );
        let medians = |t: &Times| kaplan_meier_median(&t.times);
        report.table(
            format!("bandit: {}", pair.label),
            serde_json::json!({
                "seeds": runs.len(),
                "choice_is_best_basis": correct,
                "best_basis_alone": Estimate::of(&best_return),
                "first_iteration_bandit": Estimate::of(&first_bandit),
                "first_iteration_plain": Estimate::of(&first_plain),
                "level": level,
                "iterations_to_level_bandit": medians(&it_b),
                "iterations_to_level_plain": medians(&it_p),
                "env_steps_to_level_bandit": medians(&st_b),
                "env_steps_to_level_plain": medians(&st_p),
            }),
        );
        // Begins no worse: first - (best - its half-width), seed by seed.
        let margin: Vec<f64> = first_bandit
            .iter()
            .zip(&best)
            .map(|(f, b)| b.map_or(f64::NAN, |(r, ci)| f - (r - ci)))
            .collect();
        let bandit_runs: Vec<RunResult> = runs.iter().map(|r| r.1.clone()).collect();
        let begins = if margin.iter().all(|m| !m.is_finite()) {
            Finding::not_measured(
                "no seed has both a first iteration and each basis policy alone evaluated",
            )
        } else {
            Finding::at_least(
                "first iteration - (best basis alone - its half-width)",
                &Sample::derived(&bandit_runs, margin),
                0.0,
            )
        };
        report.verdict(
            format!(
                "{}: a bandit-initialised meta-policy begins no worse than the best basis policy",
                pair.label
            ),
            begins,
            format!(
                "first iteration {} vs best basis alone {}",
                Estimate::of(&first_bandit).show(),
                Estimate::of(&best_return).show()
            ),
        );
        // Converges no slower: the bandit run reaches the level no later than its
        // plain pair + the suite's margin, pair by pair from the bounds.
        let no_slower = match report.needs_the_budget() {
            Some(f) => f,
            None => Finding::sooner_paired(
                format!(
                    "bandit's env steps <= plain's + {:.0}",
                    spec.margin_env_steps
                ),
                &st_b,
                &st_p,
                spec.margin_env_steps,
                InferenceSide::Greater,
            ),
        };
        report.verdict(
            format!(
                "{}: a bandit-initialised meta-policy converges no slower (env steps to the level, its bandit's included)",
                pair.label
            ),
            no_slower,
            format!(
                "Kaplan-Meier median env steps to the level, bandit / plain: {} / {}",
                shown(&st_b),
                shown(&st_p)
            ),
        );
    }
    report.md.push('\n');
}
