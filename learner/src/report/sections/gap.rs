//! The paper's second open question, measured: the optimality gap. A meta-policy's
//! best composite can be worse than the MDP's optimal policy; how much reward does
//! composing give up? Per domain, side by side on the same seeds (so the same
//! evaluation episodes): the meta-policy, the same run fine-tuned
//! (`[train.fine_tune]`: the composite distilled into one network over the domain's
//! actions, then more TRPO), and a long new-policy run from scratch.

use std::fmt::Write as _;

use serde::Deserialize;

use super::Results;
use crate::report::evidence::{LEVEL_WINDOW, time_to_level};
use crate::report::inference::censored::{Time, kaplan_meier_median};
use crate::report::question::Sample;
use crate::report::render::Report;
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::verdict::Finding;
use crate::run::summary::RunSummary;

/// `[[gap]]`: one domain's three methods.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GapSection {
    pub title: String,
    /// Meta-policy runs with `[train.fine_tune]` (both phases come from them).
    pub fine_tune: String,
    /// The long new-policy runs.
    pub new: String,
    /// "Closes the gap" allows the fine-tuned hierarchy this much less return than
    /// the long new policy (the non-inferiority margin, stated before the runs).
    pub margin: f64,
}

/// (evaluation return, (success rate, evaluation episodes), env steps) of a summary.
fn figures(s: &RunSummary) -> Option<(f64, (f64, usize), f64)> {
    let e = s.evaluation.as_ref()?;
    Some((
        e.average_return,
        (e.success_rate, e.episodes),
        s.env_steps as f64,
    ))
}

pub fn write(report: &mut Report, spec: &GapSection, results: &Results) {
    let (Some(tuned), Some(new)) = (results.get(&spec.fine_tune), results.get(&spec.new)) else {
        return;
    };
    // Seed by seed: (meta, fine-tuned, new), each (return, success, steps).
    type Figures = (f64, (f64, usize), f64);
    let rows: Vec<(u64, Figures, Figures, Figures)> = tuned
        .iter()
        .filter_map(|t: &RunResult| {
            let meta = figures(&t.summary)?;
            let ft = t.summary.fine_tune.as_ref()?;
            let (r, s, steps) = figures(&ft.run)?;
            // The fine-tuned hierarchy's exploration: the meta-policy's, then its own
            // (the demonstrations' included).
            let fine = (r, s, meta.2 + steps);
            let n = new.iter().find(|n| n.seed == t.seed)?;
            Some((t.seed, meta, fine, figures(&n.summary)?))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    let column = |pick: fn(&(u64, Figures, Figures, Figures)) -> &Figures| {
        let f: Vec<&Figures> = rows.iter().map(pick).collect();
        (
            f.iter().map(|x| x.0).collect::<Vec<f64>>(),
            f.iter().map(|x| x.1).collect::<Vec<(f64, usize)>>(),
            f.iter().map(|x| x.2).collect::<Vec<f64>>(),
        )
    };
    let meta = column(|r| &r.1);
    let fine = column(|r| &r.2);
    let long = column(|r| &r.3);
    let iterations = |name: &str| {
        results
            .get(name)
            .and_then(|r| r.first())
            .map_or(0, |r| r.summary.iterations)
    };
    let ft_iterations = tuned
        .first()
        .and_then(|t| t.summary.fine_tune.as_ref())
        .map_or(0, |f| f.run.iterations);
    // Only the seeds of the table (a fine-tuned run and a new one).
    let in_rows = |seed: u64| rows.iter().any(|r| r.0 == seed);
    let agreement: Vec<f64> = tuned
        .iter()
        .filter(|t| in_rows(t.seed))
        .filter_map(|t| t.summary.fine_tune.as_ref()?.distill.agreement)
        .collect();
    let episodes = tuned
        .iter()
        .find_map(|t| t.summary.evaluation.as_ref())
        .map_or(0, |e| e.episodes);
    let _ = writeln!(
        report.md,
        "## Future work: the optimality gap, {}\n\n\
         The paper's second open question: how much reward does composing give up against learning from scratch? *Meta-policy*: {} TRPO iterations over the fixed basis policies. *Fine-tuned*: the same runs, then the composite distilled into one network over the domain's actions (behaviour cloning on the composite's own episodes; the student's most likely action is the composite's on {} of their steps) and {} more TRPO iterations of that network. *New policy*: {} iterations from scratch. Returns on the run seed's {} evaluation episodes (the same for the three), ± over {} seeds; env steps are each method's whole exploration (the fine-tuned one's includes the meta-policy's and the demonstrations').\n\n\
         | method | return | success rate | env steps |\n|---|---|---|---|",
        spec.title,
        iterations(&spec.fine_tune),
        if agreement.is_empty() {
            "—".to_string()
        } else {
            format!("{:.1}%", 100.0 * Estimate::of(&agreement).mean)
        },
        ft_iterations,
        iterations(&spec.new),
        episodes,
        rows.len(),
    );
    for (name, (r, s, steps)) in [
        ("meta-policy", &meta),
        ("fine-tuned hierarchy", &fine),
        ("new policy (long run)", &long),
    ] {
        let _ = writeln!(
            report.md,
            "| {name} | {} | {} | {:.0} |",
            Estimate::of(r).show(),
            Rate::of(s).show(),
            Estimate::of(steps).mean
        );
        report.table(
            format!("gap: {}: {name}", spec.title),
            serde_json::json!({
                "return": Estimate::of(r),
                "success_rate": Rate::of(s),
                "env_steps": Estimate::of(steps),
            }),
        );
    }
    // The exploration the new policy needed to do as well as the meta-policy: env
    // steps until the mean of 10 consecutive batches reached the meta-policy's
    // final batch level (its last 10 iterations'), seed by seed.
    let reached: Vec<Time> = tuned
        .iter()
        .filter(|t| in_rows(t.seed))
        .filter_map(|t| {
            let n = new.iter().find(|n| n.seed == t.seed)?;
            Some(time_to_level(&n.progress, t.final_level(), LEVEL_WINDOW).1)
        })
        .collect();
    let reached_count = reached.iter().filter(|r| !r.is_censored()).count();
    let _ = writeln!(
        report.md,
        "\nThe new policy's 10-iteration mean batch return reached the meta-policy's final batch level (mean of its last 10 iterations, seed by seed) after {} env steps (Kaplan-Meier median; {reached_count}/{} seeds reached it); the meta-policy used {:.0}.",
        kaplan_meier_median(&reached)
            .map_or("more than its budget".to_string(), |m| format!("{m:.0}")),
        reached.len(),
        Estimate::of(&meta.2).mean,
    );
    let gap = |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x - y).collect() };
    let _ = writeln!(
        report.md,
        "\nGap (seed by seed, ± over seeds): new policy - meta-policy {}; new policy - fine-tuned {}; fine-tuned - meta-policy {}.\n",
        Estimate::of(&gap(&long.0, &meta.0)).show(),
        Estimate::of(&gap(&long.0, &fine.0)).show(),
        Estimate::of(&gap(&fine.0, &meta.0)).show(),
    );
    // The long new policy is the optimum's stand-in: one that never succeeds, or
    // never rose, measures no gap.
    let reference: Vec<RunResult> = new.iter().filter(|n| in_rows(n.seed)).cloned().collect();
    let failed = crate::report::verdict::degenerate_reference("the long new policy", &reference);
    let quick_mode = report.needs_the_budget();
    let judged = |f: &dyn Fn() -> Finding, needs_reference: bool| -> Finding {
        if let Some(quick) = quick_mode.clone() {
            return quick;
        }
        match (&failed, needs_reference) {
            (Some(reason), true) => Finding::not_measured(reason.clone()),
            _ => f(),
        }
    };
    let meta_sample = Sample::of(&spec.fine_tune, tuned, "final_return");
    let fine_sample = Sample::of(&spec.fine_tune, tuned, "fine_tuned.return");
    let long_sample = Sample::of(&spec.new, new, "final_return");
    // On returns alone: a failed new policy still has a return to compare.
    let gives_up = judged(
        &|| Finding::greater("long new policy > meta-policy", &long_sample, &meta_sample),
        false,
    );
    report.verdict(
        format!(
            "{}: composing gives up reward (the long new policy returns more than the meta-policy)",
            spec.title
        ),
        gives_up,
        format!("new - meta {}", Estimate::of(&gap(&long.0, &meta.0)).show()),
    );
    let tuned_more = judged(
        &|| Finding::greater("fine-tuned > meta-policy", &fine_sample, &meta_sample),
        false,
    );
    report.verdict(
        format!(
            "{}: fine-tuning the hierarchy returns more than the meta-policy",
            spec.title
        ),
        tuned_more,
        format!(
            "fine-tuned - meta {}",
            Estimate::of(&gap(&fine.0, &meta.0)).show()
        ),
    );
    let margin = spec.margin;
    let closes = judged(
        &|| {
            Finding::no_worse(
                format!("fine-tuned >= long new policy - {margin}"),
                &fine_sample,
                &long_sample,
                margin,
            )
        },
        true,
    );
    report.verdict(
        format!(
            "{}: fine-tuning closes the gap (the fine-tuned hierarchy returns no less than the long new policy, margin {margin})",
            spec.title
        ),
        closes,
        format!(
            "fine-tuned - new {}",
            Estimate::of(&gap(&fine.0, &long.0)).show()
        ),
    );
}
