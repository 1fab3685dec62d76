//! `[comparison]`: a meta-policy against every alternative a user would try on their
//! own domain (each basis policy alone, voting, the transition estimator, UCB1's
//! choice, a new policy trained as long), in return, success rate and the domain's
//! own per-episode measures (an external domain's collisions, distance, ...), with
//! the learning curves, the wall time, and verdicts on whether composing paid off.
//! Nothing in it is particular to one domain: the highway-env example's suite uses it.

use serde_json::json;

use super::Results;
use crate::compare::Baselines;
use crate::error::Result;
use crate::plots::{Level, comparison_curves};
use crate::report::question::{Cite, Sample};
use crate::report::render::{Report, seed_curve};
use crate::report::stats::{Estimate, Rate, RunResult};
use crate::report::suite::{ComparisonSection, MeasureColumn};
use crate::report::verdict::Finding;
use metapolicy_common::evaluation::EvaluationSummary;

/// One method's evaluations, seed by seed (`None` where a seed has none).
struct Method {
    name: String,
    seeds: Vec<Option<EvaluationSummary>>,
    /// Its return in report.json's runs: (experiment, field).
    cite: (String, String),
    seed_ids: Vec<u64>,
}

impl Method {
    /// A baseline of the meta runs (experiment `experiment`), `key` as
    /// `RunRecord::baselines` names it.
    fn of_baseline(
        name: impl Into<String>,
        (experiment, key): (&str, &str),
        meta: &[RunResult],
        pick: impl Fn(&Baselines) -> Option<&EvaluationSummary>,
    ) -> Method {
        Method {
            name: name.into(),
            seeds: meta
                .iter()
                .map(|r| r.summary.baselines.as_ref().and_then(&pick).cloned())
                .collect(),
            cite: (experiment.into(), format!("baselines.{key}.return")),
            seed_ids: meta.iter().map(|r| r.seed).collect(),
        }
    }

    fn of_runs(name: impl Into<String>, experiment: &str, runs: &[RunResult]) -> Method {
        Method {
            name: name.into(),
            seeds: runs.iter().map(|r| r.summary.evaluation.clone()).collect(),
            cite: (experiment.into(), "final_return".into()),
            seed_ids: runs.iter().map(|r| r.seed).collect(),
        }
    }

    /// Its returns as a sample citing the runs' records.
    fn return_sample(&self) -> Sample {
        Sample {
            seeds: self.seed_ids.clone(),
            values: self.returns(),
            from: Some(Cite {
                experiment: self.cite.0.clone(),
                field: self.cite.1.clone(),
            }),
        }
    }

    /// Per seed: `f` of its evaluation, NaN where it has none.
    fn per_seed(&self, f: impl Fn(&EvaluationSummary) -> f64) -> Vec<f64> {
        self.seeds
            .iter()
            .map(|e| e.as_ref().map_or(f64::NAN, &f))
            .collect()
    }

    fn returns(&self) -> Vec<f64> {
        self.per_seed(|e| e.average_return)
    }

    fn measure(&self, name: &str) -> Vec<f64> {
        self.per_seed(|e| {
            e.measures
                .iter()
                .find(|m| m.name == name)
                .map_or(f64::NAN, |m| m.mean)
        })
    }

    fn rate(&self) -> Rate {
        let seeds: Vec<(f64, usize)> = self
            .seeds
            .iter()
            .flatten()
            .map(|e| (e.success_rate, e.episodes))
            .collect();
        Rate::of(&seeds)
    }

    fn ran(&self) -> bool {
        self.seeds.iter().any(Option::is_some)
    }
}

/// A measure's estimate as its column shows it (a rate in percent).
fn show_measure(column: &MeasureColumn, values: &[f64]) -> String {
    let scale = if column.percent { 100.0 } else { 1.0 };
    let scaled: Vec<f64> = values.iter().map(|v| scale * v).collect();
    let e = Estimate::of(&scaled);
    if column.percent && e.mean.is_finite() {
        format!("{} %", e.show())
    } else {
        e.show()
    }
}

/// The measures the runs' final evaluations report.
fn measure_names(runs: &[RunResult]) -> Vec<String> {
    runs.iter()
        .find_map(|r| r.summary.evaluation.as_ref())
        .map(|e| e.measures.iter().map(|m| m.name.clone()).collect())
        .unwrap_or_default()
}

pub fn write(report: &mut Report, spec: &ComparisonSection, results: &Results) -> Result<()> {
    let Some(meta) = results.get(&spec.meta) else {
        return Ok(());
    };
    let new = spec.new.as_deref().and_then(|n| results.get(n));
    let basis_names: Vec<String> = meta
        .iter()
        .find_map(|r| r.summary.baselines.as_ref())
        .map(|b| b.basis_alone.iter().map(|a| a.name.clone()).collect())
        .unwrap_or_default();
    let basis: Vec<Method> = basis_names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            Method::of_baseline(
                format!("{name} alone"),
                (&spec.meta, &format!("basis:{name}")),
                meta,
                |b| b.basis_alone.get(i).map(|a| &a.evaluation),
            )
        })
        .collect();
    let voting = Method::of_baseline("voting", (&spec.meta, "voting"), meta, |b| {
        b.voting.as_ref()
    });
    let estimator = Method::of_baseline(
        "transition estimator",
        (&spec.meta, "transition_estimator"),
        meta,
        |b| Some(&b.transition_estimator),
    );
    let ucb = Method::of_baseline(
        "UCB1 best-in-set (its choice)",
        (&spec.meta, "ucb_choice"),
        meta,
        |b| b.ucb_choice.as_ref(),
    );
    let iterations = |runs: &[RunResult]| runs.first().map_or(0, |r| r.progress.len());
    let new_method = new.map(|n| {
        Method::of_runs(
            format!("new policy, {} iterations", iterations(n)),
            spec.new.as_deref().unwrap_or_default(),
            n,
        )
    });
    let meta_method = Method::of_runs(
        format!("meta-policy, {} iterations", iterations(meta)),
        &spec.meta,
        meta,
    );

    // The table: one row per method, its columns over the seeds.
    let mut md = format!(
        "## {}\n\n{} Meta-policy: {}.\n\n| method | return | success rate |",
        spec.title,
        spec.setting,
        super::runs_seeds_sets(meta)
    );
    for c in &spec.measures {
        md.push_str(&format!(" {} |", c.label));
    }
    md.push_str(&format!(
        "\n|---|---|---|{}\n",
        "---|".repeat(spec.measures.len())
    ));
    let rows: Vec<&Method> = basis
        .iter()
        .chain([&voting, &estimator, &ucb])
        .chain(new_method.as_ref())
        .chain([&meta_method])
        .filter(|m| m.ran())
        .collect();
    for m in &rows {
        let ret = Estimate::of(&m.returns());
        let rate = m.rate();
        md.push_str(&format!(
            "| {} | {} | {} |",
            m.name,
            ret.show(),
            rate.show()
        ));
        let mut measures = serde_json::Map::new();
        for c in &spec.measures {
            let v = m.measure(&c.name);
            md.push_str(&format!(" {} |", show_measure(c, &v)));
            measures.insert(c.name.clone(), json!(Estimate::of(&v)));
        }
        md.push('\n');
        report.table(
            format!("{}: {}", spec.title, m.name),
            json!({ "return": ret, "success_rate": rate, "measures": measures }),
        );
    }
    md.push_str(&format!(
        "\nMeans over {} seeds with 95% t intervals (each seed: {} evaluation episodes, the same episodes for every method of that seed); success rates pooled over the episodes with Wilson intervals.\n\n",
        meta.len(),
        meta.first()
            .and_then(|r| r.summary.evaluation.as_ref())
            .map_or(0, |e| e.episodes)
    ));
    for c in &spec.measures {
        if rows
            .iter()
            .all(|m| m.measure(&c.name).iter().all(|v| !v.is_finite()))
        {
            md.push_str(&format!(
                "No run reports a measure named `{}` (the domain's names: {}).\n\n",
                c.name,
                measure_names(meta).join(", ")
            ));
        }
    }
    report.md.push_str(&md);

    // The learning curves, with the fixed compositions as levels.
    let mut curves = vec![seed_curve("meta-policy", meta)];
    if let Some(n) = new {
        curves.push(seed_curve("new policy", n));
    }
    // The best by mean return, of those that returned anything.
    let best = basis
        .iter()
        .map(|m| (Estimate::of(&m.returns()).mean, m))
        .filter(|(mean, _)| mean.is_finite())
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, m)| m);
    let mut levels: Vec<Level> = Vec::new();
    for m in best.into_iter().chain([&voting]) {
        let value = Estimate::of(&m.returns()).mean;
        if value.is_finite() {
            levels.push(Level {
                label: m.name.clone(),
                value,
            });
        }
    }
    let png = report.figure(
        &spec.file,
        &comparison_curves(
            &spec.title,
            "TRPO iteration",
            "batch average return per episode (undiscounted)",
            &curves,
            &levels,
        ),
    )?;
    report.md.push_str(&format!("![{}]({png})\n\n", spec.title));

    // Where the time went.
    let seconds = |runs: &[RunResult]| {
        Estimate::of(&runs.iter().map(|r| r.summary.seconds).collect::<Vec<_>>())
    };
    let steps = |runs: &[RunResult]| {
        Estimate::of(
            &runs
                .iter()
                .map(|r| r.summary.env_steps as f64)
                .collect::<Vec<_>>(),
        )
    };
    report.md.push_str(&format!(
        "Training took {} s per meta-policy run ({} env steps){}; the final evaluation and the baselines come after it (the report's total time is at its top).\n\n",
        seconds(meta).show(),
        steps(meta).show(),
        new.map_or(String::new(), |n| format!(
            " and {} s per new-policy run ({} env steps)",
            seconds(n).show(),
            steps(n).show()
        ))
    ));

    // The verdicts: did composing pay off, seed by seed on the same episodes?
    let meta_returns = meta_method.returns();
    let meta_sample = meta_method.return_sample();
    if let Some(best) = best {
        report.verdict(
            format!(
                "{}: the meta-policy's return > the best basis policy alone ({})",
                spec.name, best.name
            ),
            Finding::greater(
                format!("meta-policy > {}", best.name),
                &meta_sample,
                &best.return_sample(),
            ),
            format!(
                "{} vs {}",
                Estimate::of(&meta_returns).show(),
                Estimate::of(&best.returns()).show()
            ),
        );
    }
    for other in [&voting, &ucb].into_iter().filter(|m| m.ran()) {
        report.verdict(
            format!("{}: the meta-policy's return > {}", spec.name, other.name),
            Finding::greater(
                format!("meta-policy > {}", other.name),
                &meta_sample,
                &other.return_sample(),
            ),
            format!(
                "{} vs {}",
                Estimate::of(&meta_returns).show(),
                Estimate::of(&other.returns()).show()
            ),
        );
    }
    if let Some(n) = &new_method {
        // Different experiments: their seeds are not pairs.
        report.verdict(
            format!(
                "{}: the meta-policy's return > the new policy's, trained as long",
                spec.name
            ),
            Finding::greater_unpaired("meta-policy > new policy", &meta_sample, &n.return_sample()),
            format!(
                "{} vs {}",
                Estimate::of(&meta_returns).show(),
                Estimate::of(&n.returns()).show()
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::evidence::RunRecord;
    use crate::report::render::ReportHeader;
    use crate::report::stats::tests::run_with_returns;
    use metapolicy_common::composition::ucb::UcbTrace;

    fn evaluation(average_return: f64, success_rate: f64) -> EvaluationSummary {
        EvaluationSummary {
            episodes: 20,
            success_rate,
            average_return,
            std_return: 1.0,
            average_steps: 10.0,
            measures: Vec::new(),
        }
    }

    /// Meta runs far above each baseline on 5 seeds: every paired claim holds, its
    /// parts cite the runs' fields, and the written report verifies.
    #[test]
    fn the_claims_cite_the_baselines_they_compare_with_and_verify() {
        let meta: Vec<RunResult> = (0..5u64)
            .map(|s| {
                let mut r = run_with_returns(&[0.0, 1.0]);
                r.seed = s;
                r.summary.evaluation = Some(evaluation(50.0 + s as f64, 0.9));
                r.summary.baselines = Some(Baselines {
                    basis_alone: vec![crate::compare::BasisAlone {
                        name: "keep".into(),
                        evaluation: evaluation(10.0 + 0.5 * s as f64, 0.1),
                    }],
                    voting: Some(evaluation(20.0 - 0.3 * s as f64, 0.2)),
                    transition_estimator: evaluation(5.0, 0.0),
                    ucb: UcbTrace {
                        chosen: Vec::new(),
                        returns: Vec::new(),
                        steps: Vec::new(),
                        steps_to_settle: None,
                        settled_on: None,
                    },
                    ucb_choice: Some(evaluation(11.0 + 0.2 * s as f64, 0.1)),
                });
                r
            })
            .collect();
        let spec = ComparisonSection {
            title: "T".into(),
            name: "T".into(),
            file: "t.svg".into(),
            setting: "a test".into(),
            meta: "m".into(),
            new: None,
            measures: Vec::new(),
        };
        let dir = tempfile::tempdir().unwrap();
        let mut report = Report::new(dir.path(), false);
        let results = Results(vec![("m".into(), meta.clone())]);
        write(&mut report, &spec, &results).unwrap();
        assert!(
            report.md.contains("5 runs, seeds 0, 1, 2, 3, 4"),
            "{}",
            report.md
        );
        assert_eq!(report.verdicts.len(), 3);
        for v in &report.verdicts {
            assert_eq!(
                v.outcome,
                crate::report::verdict::Outcome::Holds,
                "{}",
                v.claim
            );
            let cites: Vec<String> = v.parts[0]
                .from
                .iter()
                .map(|c| c.as_ref().unwrap().field.clone())
                .collect();
            assert_eq!(cites[0], "final_return");
            assert!(cites[1].starts_with("baselines."), "{cites:?}");
        }
        let records: Vec<RunRecord> = meta.iter().map(|r| RunRecord::of("m", r)).collect();
        let header = ReportHeader::for_tests(false, 5);
        report.write(header, &[], &records).unwrap();
        let found = crate::report::verify::verify(dir.path()).unwrap();
        assert!(found.differences.is_empty(), "{:?}", found.differences);
        assert_eq!(found.parts, 3);
    }
}
