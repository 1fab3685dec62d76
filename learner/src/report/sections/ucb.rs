//! UCB1 best-in-set with distractors (from a Car-Barrier meta-policy run's
//! baselines): how many env steps before it settles on the viable policy.

use std::fmt::Write as _;

use super::Results;
use crate::report::render::Report;
use crate::report::stats::Estimate;
use crate::report::suite::UcbSection;
use crate::report::verdict::Finding;

pub fn write(report: &mut Report, spec: &UcbSection, results: &Results) {
    let Some(runs) = results.get(&spec.experiment) else {
        return;
    };
    // A run whose UCB1 never settled counts as not settling in time (it is not
    // left out), and so does one without baselines.
    let settled: Vec<(f64, usize)> = runs
        .iter()
        .map(|r| {
            let u = r.summary.baselines.as_ref().map(|b| &b.ucb);
            u.and_then(|u| Some((u.steps_to_settle? as f64, u.settled_on?)))
                .unwrap_or((f64::NAN, usize::MAX))
        })
        .collect();
    if runs.iter().all(|r| r.summary.baselines.is_none()) {
        return;
    }
    // Steps over the runs that settled (NaN: never).
    let steps = Estimate::of(&settled.iter().map(|s| s.0).collect::<Vec<_>>());
    // The viable policy is the first basis policy; the distractors follow it.
    let correct = settled.iter().filter(|s| s.1 == 0).count();
    let d = runs
        .iter()
        .filter_map(|r| r.summary.baselines.as_ref())
        .map(|b| b.basis_alone.len().saturating_sub(1))
        .max()
        .unwrap_or(0);
    let _ = writeln!(
        report.md,
        "## UCB1 best-in-set with {d} distractors (Car-Barrier)\n\nEach episode one policy acts throughout, chosen by UCB1; *settled* is the env steps before the first episode from which UCB1 plays the policy with the best mean return in >= 90% of the remaining episodes. It settled on the viable policy in {correct} of {} seeds, after {} env steps.\n",
        settled.len(),
        steps.show()
    );
    report.verdict(
        format!(
            "UCB1 best-in-set with {d} distractors applies the correct policy within ~{} steps (<= {})",
            spec.paper_steps, spec.steps_bound
        ),
        Finding::per_seed(
            "seeds settling on the viable policy in time",
            runs,
            settled
                .iter()
                .map(|s| s.1 == 0 && s.0 <= spec.steps_bound as f64)
                .collect(),
        ),
        format!(
            "settled on the viable policy in {correct}/{} seeds after {:.0} steps on average",
            settled.len(),
            steps.mean
        ),
    );
}
