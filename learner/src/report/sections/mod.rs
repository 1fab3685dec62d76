//! The report's sections, one file per family, each driven by its entry in the suite
//! file; an experiment that no section names gets a plain learning curve here.

mod aggregates;
mod bandit;
mod calibration;
mod car_sd;
mod comparison;
mod gap;
mod noise;
mod noise_regime;
mod shaping;
mod stitched;
mod sweep;
mod ucb;

use std::fmt::Write as _;

pub use bandit::BanditSection;
pub use gap::GapSection;

use super::render::{Report, seed_curve};
use super::stats::{Estimate, RunResult};
use super::suite::Suite;
use crate::error::Result;
use crate::plots::comparison_curves;

/// A set of basis policies as table cells: per policy "own map / split task"
/// success, the region-matched composition's, and whether every condition it was
/// checked against (SPEC 3.2 / 3.4, as recorded when it was made) holds.
pub(crate) struct BasisCells {
    pub policies: Vec<String>,
    pub composed: String,
    pub conditions_hold: bool,
}

impl BasisCells {
    pub fn of(b: &crate::basis::train::BasisSummary) -> BasisCells {
        let rate = |v: Option<&metapolicy_common::evaluation::EvaluationSummary>| {
            v.map_or("—".into(), |e| format!("{:.1}%", 100.0 * e.success_rate))
        };
        BasisCells {
            policies: b
                .policies
                .iter()
                .map(|p| {
                    format!(
                        "{} / {}",
                        rate(Some(&p.own_map)),
                        rate(p.mixed_task.as_ref())
                    )
                })
                .collect(),
            composed: rate(b.region_matched_composition.as_ref()),
            conditions_hold: !b.criteria.is_empty() && b.all_hold(),
        }
    }

    /// Policy `k`'s cell ("— / —" past the last).
    pub fn policy(&self, k: usize) -> &str {
        self.policies.get(k).map_or("— / —", String::as_str)
    }
}

/// "10 runs, seeds 0, 1, ..., 1 basis set (4f1c...)": what a table's figures are
/// over. Runs of one basis set measure TRPO's variance, not the basis policies'.
pub(crate) fn runs_seeds_sets(runs: &[RunResult]) -> String {
    let seeds: Vec<String> = runs.iter().map(|r| r.seed.to_string()).collect();
    let mut sets: Vec<&str> = runs.iter().filter_map(|r| r.basis_set.as_deref()).collect();
    sets.sort_unstable();
    sets.dedup();
    let sets = match sets.len() {
        0 => "no basis set".to_string(),
        1 => format!("1 basis set ({})", sets[0]),
        n => format!("{n} basis sets ({})", sets.join(", ")),
    };
    format!("{} runs, seeds {}, {sets}", runs.len(), seeds.join(", "))
}

/// Every finished run, by experiment, in the suite's order (experiments `--quick`
/// skipped are absent).
pub struct Results(pub Vec<(String, Vec<RunResult>)>);

impl Results {
    /// The runs of experiment `name`, if it ran.
    pub fn get(&self, name: &str) -> Option<&[RunResult]> {
        self.0
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, r)| r.as_slice())
    }
}

/// Writes every section of `suite` that has runs, in the report's order.
pub fn write_all(report: &mut Report, suite: &Suite, results: &Results) -> Result<()> {
    if let Some(spec) = &suite.car_sd {
        car_sd::write(report, spec, results)?;
    }
    if let (Some(spec), Some(car_sd)) = (&suite.calibration, &suite.car_sd) {
        calibration::write(report, spec, &car_sd.paper, &car_sd.meta, results);
    }
    for spec in &suite.sweep {
        sweep::write(report, spec, results)?;
    }
    if let Some(spec) = &suite.noise {
        noise::write(report, spec, results)?;
    }
    if let Some(spec) = &suite.noise_regime {
        noise_regime::write(report, spec, results);
    }
    if let Some(spec) = &suite.shaping {
        shaping::write(report, spec, results);
    }
    if let Some(spec) = &suite.ucb {
        ucb::write(report, spec, results);
    }
    if let Some(spec) = &suite.stitched {
        stitched::write(report, spec, results);
    }
    for spec in &suite.comparison {
        comparison::write(report, spec, results)?;
    }
    if let Some(spec) = &suite.bandit {
        bandit::write(report, spec, results);
    }
    for spec in &suite.gap {
        gap::write(report, spec, results);
    }
    let named = suite.section_experiments();
    for (name, runs) in results
        .0
        .iter()
        .filter(|(n, _)| !named.contains(&n.as_str()))
    {
        generic(report, name, runs)?;
    }
    Ok(())
}

/// An experiment no section names: its learning curve and final return.
fn generic(report: &mut Report, name: &str, runs: &[RunResult]) -> Result<()> {
    let file = format!("{name}.svg");
    let png = report.figure(
        &file,
        &comparison_curves(
            name,
            "TRPO iteration",
            "batch average return per episode",
            &[seed_curve(name, runs)],
            &[],
        ),
    )?;
    let r: Vec<f64> = runs.iter().map(RunResult::final_return).collect();
    let _ = writeln!(
        report.md,
        "## {name}\n\nFinal return {} over {} seeds.\n\n![{name}]({png})\n",
        Estimate::of(&r).show(),
        runs.len()
    );
    Ok(())
}
