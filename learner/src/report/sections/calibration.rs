//! Car-SD calibration: the same comparison (each basis policy alone, voting, the
//! transition estimator, the new policy, the meta-policy) under several settings of
//! the slip, the steering bias and the per-step cost, set against the paper's five
//! numbers. The setting nearest them among those whose basis policies meet SPEC 3.2's
//! conditions (each >= 90% on its own map and < 40% alone on the split task, the
//! region-matched composition >= 90%) is the one the Car-SD section should use; the
//! others stay as named variants.

use std::fmt::Write as _;

use serde_json::json;

use super::car_sd::composition_returns;
use super::{BasisCells, Results};
use crate::report::render::Report;
use crate::report::stats::{Estimate, RunResult};
use crate::report::suite::{CalibrationSection, CarSdPaper};

/// One setting's measurements.
struct Point<'a> {
    setting: &'a str,
    /// Best basis alone, voting, transition estimator, new policy, meta-policy.
    returns: [Estimate; 5],
    /// Own-map and split-task success of each basis policy, and the region-matched
    /// composition's.
    basis: String,
    /// Whether the conditions the calibration must keep hold.
    conditions_hold: bool,
    /// Seeds of the meta-policy runs.
    seeds: usize,
    /// Root mean square of (our mean - the paper's), over the five numbers.
    distance: f64,
}

/// Writes the table; `used` is the meta-policy experiment the Car-SD section shows.
pub fn write(
    report: &mut Report,
    spec: &CalibrationSection,
    paper: &CarSdPaper,
    used: &str,
    results: &Results,
) {
    let targets = [
        paper.best_basis,
        paper.voting,
        paper.transition_estimator,
        paper.new,
        paper.meta,
    ];
    let points: Vec<(Point, bool)> = spec
        .points
        .iter()
        .filter_map(|p| {
            let meta = results.get(&p.meta)?;
            let new = results.get(&p.new)?;
            let c = composition_returns(meta);
            let finals = |runs: &[RunResult]| {
                Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>())
            };
            let returns = [
                Estimate::of(&c.best_basis),
                Estimate::of(&c.voting),
                Estimate::of(&c.transition_estimator),
                finals(new),
                finals(meta),
            ];
            let (basis, conditions_hold) = basis_conditions(meta);
            let distance = (returns
                .iter()
                .zip(&targets)
                .map(|(e, t)| (e.mean - t).powi(2))
                .sum::<f64>()
                / targets.len() as f64)
                .sqrt();
            Some((
                Point {
                    setting: &p.setting,
                    returns,
                    basis,
                    conditions_hold,
                    seeds: meta.len(),
                    distance,
                },
                p.meta == used,
            ))
        })
        .collect();
    if points.is_empty() {
        return;
    }
    let nearest = points
        .iter()
        .enumerate()
        .filter(|(_, (p, _))| p.conditions_hold && p.distance.is_finite())
        .min_by(|a, b| a.1.0.distance.total_cmp(&b.1.0.distance))
        .map(|(i, _)| i);
    let shown = points.iter().position(|(_, used)| *used);
    let choice = match (nearest, shown) {
        (Some(n), Some(s)) if n == s => {
            "It is the setting the Car-SD section above shows.".to_string()
        }
        (Some(_), Some(s)) => format!(
            "The Car-SD section above shows *{}*, which these runs do not find nearest.",
            points[s].0.setting
        ),
        (None, _) => "No setting tried keeps the conditions.".to_string(),
        (Some(_), None) => String::new(),
    };
    let _ = writeln!(
        report.md,
        "## Car-SD calibration\n\n\
Returns (mean ± 95% CI over each setting's seeds; the new policy and the meta-policy at the Car-SD section's iterations) under each setting, against the paper's. \
*Distance* is the root mean square of (our mean - the paper's) over the five numbers; the nearest setting whose basis policies keep SPEC 3.2's conditions (each >= 90% on its own map and < 40% alone on the split task, the region-matched composition >= 90%) is marked. {choice} \
Basis policies: success on their own map / alone on the split task, then the region-matched composition, over the basis evaluation's seeded episodes.\n\n\
| setting | seeds | basis D1, D2; region-matched | best basis alone | voting | transition estimator | new policy | meta-policy | distance |\n|---|---|---|---|---|---|---|---|---|\n\
| the paper |  |  | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |  |",
        targets[0], targets[1], targets[2], targets[3], targets[4]
    );
    for (i, (p, _)) in points.iter().enumerate() {
        let cells: Vec<String> = p.returns.iter().map(Estimate::show).collect();
        let mark = if Some(i) == nearest { " (nearest)" } else { "" };
        let basis = if p.conditions_hold {
            p.basis.clone()
        } else {
            format!("{} (**conditions do not hold**)", p.basis)
        };
        let _ = writeln!(
            report.md,
            "| {}{mark} | {} | {basis} | {} | {} |",
            p.setting,
            p.seeds,
            cells.join(" | "),
            if p.distance.is_finite() {
                format!("{:.2}", p.distance)
            } else {
                "—".into()
            }
        );
        report.table(
            format!("calibration {}", p.setting),
            json!({
                "best_basis": p.returns[0],
                "voting": p.returns[1],
                "transition_estimator": p.returns[2],
                "new": p.returns[3],
                "meta": p.returns[4],
                "distance": p.distance,
                "seeds": p.seeds,
                "conditions_hold": p.conditions_hold,
                "nearest": Some(i) == nearest,
            }),
        );
    }
    report.md.push('\n');
}

/// The basis policies' success rates as a cell, and whether SPEC 3.2's conditions
/// (as recorded when they were made) hold: from the first run, since the basis seed
/// is the experiment's.
fn basis_conditions(meta: &[RunResult]) -> (String, bool) {
    let Some(b) = meta.first().and_then(|r| r.basis.as_ref()) else {
        return ("—".into(), false);
    };
    let cells = BasisCells::of(b);
    (
        format!("{}; {}", cells.policies.join(", "), cells.composed),
        cells.conditions_hold,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::train::BasisSummary;
    use crate::compare::Baselines;
    use crate::report::stats::tests::run_with_returns;
    use crate::report::suite::CalibrationPoint;
    use metapolicy_common::evaluation::EvaluationSummary;

    fn evaluation(ret: f64) -> EvaluationSummary {
        EvaluationSummary {
            episodes: 200,
            success_rate: (ret / 100.0).clamp(0.0, 1.0),
            average_return: ret,
            std_return: 0.0,
            average_steps: 100.0,
            measures: Vec::new(),
        }
    }

    /// Five seeds of a setting whose baselines return `[best, voting, estimator]`
    /// and whose meta-policy returns `meta`, its region-matched composition
    /// succeeding at `composed`.
    fn meta_runs(fixed: [f64; 3], meta: f64, composed: f64) -> Vec<RunResult> {
        meta_runs_alone(fixed, meta, composed, 0.0)
    }

    /// As `meta_runs`, each basis policy alone succeeding at `alone` on the split task.
    fn meta_runs_alone(fixed: [f64; 3], meta: f64, composed: f64, alone: f64) -> Vec<RunResult> {
        (0..5)
            .map(|seed| {
                let mut r = run_with_returns(&[0.0; 10]);
                r.seed = seed;
                r.summary.evaluation = Some(evaluation(meta));
                r.summary.baselines = Some(
                    serde_json::from_value::<Baselines>(serde_json::json!({
                        "basis_alone": [
                            { "name": "d1", "evaluation": evaluation(fixed[0] - 10.0) },
                            { "name": "d2", "evaluation": evaluation(fixed[0]) },
                        ],
                        "voting": evaluation(fixed[1]),
                        "transition_estimator": evaluation(fixed[2]),
                        "ucb": { "chosen": [], "returns": [], "steps": [],
                                 "steps_to_settle": null, "settled_on": null },
                        "ucb_choice": null,
                    }))
                    .unwrap(),
                );
                r.basis = Some(
                    serde_json::from_value::<BasisSummary>(serde_json::json!({
                        "domain": "car-sd", "seed": 1, "evaluation_episodes": 200,
                        "policies": [
                            { "name": "d1", "file": "d1.json", "kind": "rbf-q",
                              "training_seconds": 1.0, "own_map": evaluation(100.0),
                              "mixed_task": evaluation(100.0 * alone) },
                            { "name": "d2", "file": "d2.json", "kind": "rbf-q",
                              "training_seconds": 1.0, "own_map": evaluation(100.0),
                              "mixed_task": evaluation(100.0 * alone) },
                        ],
                        "region_matched_composition": evaluation(100.0 * composed),
                        // As basis training records SPEC 3.2's conditions.
                        "criteria": [
                            { "what": "own map", "measured": 1.0, "bound": 0.9, "holds": true },
                            { "what": "alone", "measured": alone, "bound": 0.4, "holds": alone < 0.4 },
                            { "what": "composed", "measured": composed, "bound": 0.9,
                              "holds": composed >= 0.9 },
                        ],
                        "total_seconds": 1.0,
                    }))
                    .unwrap(),
                );
                r
            })
            .collect()
    }

    fn new_runs(ret: f64) -> Vec<RunResult> {
        (0..5)
            .map(|seed| {
                let mut r = run_with_returns(&[0.0; 10]);
                r.seed = seed;
                r.summary.evaluation = Some(evaluation(ret));
                r
            })
            .collect()
    }

    #[test]
    fn the_nearest_setting_is_marked_only_among_those_keeping_the_basis_conditions() {
        let paper = CarSdPaper {
            best_basis: 10.0,
            voting: 30.0,
            transition_estimator: 10.0,
            new: 90.0,
            new_iterations: 500,
            meta: 90.0,
            meta_iterations: 100,
        };
        let point = |name: &str| CalibrationPoint {
            setting: name.into(),
            meta: format!("{name}-meta"),
            new: format!("{name}-new"),
        };
        let spec = CalibrationSection {
            points: vec![
                point("far"),
                point("exact-but-broken"),
                point("robust-alone"),
                point("near"),
            ],
        };
        let results = Results(vec![
            ("far-meta".into(), meta_runs([-5.0, -10.0, 0.0], 99.0, 1.0)),
            ("far-new".into(), new_runs(99.0)),
            // The paper's numbers exactly, but its composition fails SPEC 3.2.
            (
                "exact-but-broken-meta".into(),
                meta_runs([10.0, 30.0, 10.0], 90.0, 0.5),
            ),
            ("exact-but-broken-new".into(), new_runs(90.0)),
            ("near-meta".into(), meta_runs([5.0, 25.0, 5.0], 95.0, 0.95)),
            // Nearer, but a basis policy alone solves the split task half the time.
            (
                "robust-alone-meta".into(),
                meta_runs_alone([8.0, 28.0, 8.0], 92.0, 1.0, 0.5),
            ),
            ("robust-alone-new".into(), new_runs(92.0)),
            ("near-new".into(), new_runs(95.0)),
        ]);
        let dir = tempfile::tempdir().unwrap();
        let mut report = Report::new(dir.path(), false);
        write(&mut report, &spec, &paper, "far-meta", &results);
        let md = &report.md;
        let row = |name: &str| {
            md.lines()
                .find(|l| l.starts_with(&format!("| {name}")))
                .unwrap_or_else(|| panic!("no row {name} in {md}"))
                .to_string()
        };
        assert!(row("near").contains("(nearest)"), "{md}");
        assert!(!row("far").contains("(nearest)"), "{md}");
        let robust = row("robust-alone");
        assert!(!robust.contains("(nearest)") && robust.contains("conditions do not hold"));
        let broken = row("exact-but-broken");
        assert!(!broken.contains("(nearest)") && broken.contains("conditions do not hold"));
        // Distance 0 where every number is the paper's; sqrt(5 x 25) / sqrt(5) = 5
        // where each is 5 away.
        assert!(broken.ends_with("| 0.00 |"), "{broken}");
        assert!(row("near").ends_with("| 5.00 |"), "{}", row("near"));
        // The section says when the Car-SD section shows another setting.
        assert!(
            md.contains("shows *far*, which these runs do not find nearest"),
            "{md}"
        );
    }
}
