//! rliable's aggregates (Agarwal et al., 2021) for the methods of one table: the
//! interquartile mean of return and of success with stratified bootstrap 95%
//! intervals, the probability that the first method improves on each other, and
//! the performance profiles of return as a figure. A table, JSON alike, and its
//! figure.

use std::fmt::Write as _;

use serde_json::json;

use crate::error::Result;
use crate::plots::{SeedCurve, comparison_curves};
use crate::report::inference::aggregates::{
    RESAMPLES, bootstrap_interval, improvement_interval, iqm, performance_profile,
    probability_of_improvement,
};
use crate::report::render::Report;

/// One method's per-seed scores.
pub struct Scores {
    pub name: String,
    pub returns: Vec<f64>,
    pub successes: Vec<f64>,
}

/// Points of a performance profile.
const PROFILE_POINTS: usize = 41;

/// Writes the aggregates of `methods` (the first is the one compared with the
/// others) as the table `name` and, when `figure` is given, the profiles into it.
pub fn write(
    report: &mut Report,
    name: &str,
    methods: &[Scores],
    figure: Option<(&str, &str)>,
) -> Result<()> {
    let finite = |v: &[f64]| {
        vec![
            v.iter()
                .copied()
                .filter(|x| x.is_finite())
                .collect::<Vec<f64>>(),
        ]
    };
    let methods: Vec<&Scores> = methods
        .iter()
        .filter(|m| !finite(&m.returns)[0].is_empty())
        .collect();
    let Some(first) = methods.first() else {
        return Ok(());
    };
    let _ = writeln!(
        report.md,
        "Aggregates over seeds as rliable computes them: interquartile mean (IQM) with a stratified bootstrap 95% interval ({RESAMPLES} resamples), and the probability that a seed of {} beats a seed of the other method (ties count one half).\n\n| method | IQM return | IQM success | P({} > method) |\n|---|---|---|---|",
        first.name, first.name
    );
    let mut rows = Vec::new();
    for m in &methods {
        let (r, s) = (finite(&m.returns), finite(&m.successes));
        let r_ci = bootstrap_interval(&r, iqm, RESAMPLES, 0);
        let s_ci = bootstrap_interval(&s, iqm, RESAMPLES, 0);
        let (poi, poi_ci) = if std::ptr::eq(*m, *first) {
            (f64::NAN, (f64::NAN, f64::NAN))
        } else {
            let x = finite(&first.returns);
            (
                probability_of_improvement(&x, &r),
                improvement_interval(&x, &r, RESAMPLES, 0),
            )
        };
        let _ = writeln!(
            report.md,
            "| {} | {:.2} [{:.2}, {:.2}] | {:.1}% [{:.1}, {:.1}] | {} |",
            m.name,
            iqm(&r),
            r_ci.0,
            r_ci.1,
            100.0 * iqm(&s),
            100.0 * s_ci.0,
            100.0 * s_ci.1,
            if poi.is_nan() {
                "—".to_string()
            } else {
                format!("{poi:.2} [{:.2}, {:.2}]", poi_ci.0, poi_ci.1)
            }
        );
        rows.push(json!({
            "method": m.name,
            "iqm_return": iqm(&r), "iqm_return_interval": [r_ci.0, r_ci.1],
            "iqm_success": iqm(&s), "iqm_success_interval": [s_ci.0, s_ci.1],
            "probability_of_improvement": if poi.is_nan() { None } else { Some(poi) },
            "probability_of_improvement_interval": if poi.is_nan() { None } else { Some([poi_ci.0, poi_ci.1]) },
        }));
    }
    report.table(name, json!(rows));
    let Some((file, title)) = figure else {
        report.md.push('\n');
        return Ok(());
    };
    // Thresholds over the range of every method's returns.
    let all: Vec<f64> = methods
        .iter()
        .flat_map(|m| finite(&m.returns)[0].clone())
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let taus: Vec<f64> = (0..PROFILE_POINTS)
        .map(|k| lo + (hi - lo) * k as f64 / (PROFILE_POINTS - 1) as f64)
        .collect();
    let curves: Vec<SeedCurve> = methods
        .iter()
        .map(|m| SeedCurve {
            final_evaluation: None,
            label: m.name.clone(),
            points: taus
                .iter()
                .zip(performance_profile(&finite(&m.returns), &taus))
                .map(|(t, p)| [*t, p, p, p])
                .collect(),
        })
        .collect();
    let png = report.figure(
        file,
        &comparison_curves(
            title,
            "return τ (final policy, evaluation episodes)",
            "share of seeds with return > τ",
            &curves,
            &[],
        ),
    )?;
    let _ = writeln!(report.md, "\n![{title}]({png})\n");
    Ok(())
}
