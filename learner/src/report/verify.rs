//! `learner report --verify DIR`: every verdict of `DIR/report.json` recomputed from
//! the file alone. For each claim it puts each part's question again and compares
//! the answer with the one recorded, checks every value a part cites against the
//! run's record in `runs`, and judges the claim again from its parts (Holm, the
//! deciding part, the seeds needed, the seeds agreeing). Any difference names the
//! claim and what differs.
//!
//! It also recomputes every table cell that cites its runs (see [`super::cells`]:
//! the Car-SD table). What it cannot recompute from the file: the runs' records
//! themselves (read from the run directories), the `measured` texts, and the cells
//! of the other tables, which cite nothing yet.

use std::path::Path;

use serde::Deserialize;
use serde_json::Value;

use super::evidence::RunRecord;
use super::judge::{Part, agreement_by_seed, judge};
use super::question::{Cite, Question};
use crate::error::{Error, Result};

/// A claim's part as report.json holds it; the result is compared as written.
#[derive(Deserialize)]
struct StoredPart {
    label: String,
    seeds: Vec<u64>,
    from: Vec<Option<Cite>>,
    question: Question,
    result: Value,
}

/// What `--verify` found: claims checked and every difference.
#[derive(Debug, Default)]
pub struct Verified {
    pub claims: usize,
    pub parts: usize,
    /// Table cells recomputed from the runs they cite.
    pub cells: usize,
    pub differences: Vec<String>,
}

/// Reads `dir/report.json` and recomputes it.
pub fn verify(dir: &Path) -> Result<Verified> {
    let path = dir.join("report.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let json: Value = serde_json::from_str(&text)
        .map_err(|e| Error::parse(format!("reading {}", path.display()), e))?;
    verify_json(&json).map_err(|m| Error::invalid(path.display().to_string(), m))
}

/// Recomputes a parsed report.json; `Err` when it is not laid out as one.
pub fn verify_json(json: &Value) -> std::result::Result<Verified, String> {
    let runs = json.get("runs").ok_or(
        "it has no `runs`: a report written before per-run records (issue 30); write it again from its runs",
    )?;
    let runs: Vec<RunRecord> = serde_json::from_value(runs.clone())
        .map_err(|e| format!("its runs cannot be read: {e}"))?;
    let claims = json
        .get("claims")
        .and_then(Value::as_array)
        .ok_or("it has no claims")?;
    let mut found = Verified::default();
    for claim in claims {
        let name = claim
            .get("claim")
            .and_then(Value::as_str)
            .unwrap_or("(unnamed claim)")
            .to_string();
        let mut differ = |what: String| found.differences.push(format!("{name}: {what}"));
        let stored: Vec<StoredPart> = match claim.get("parts") {
            None => Vec::new(),
            Some(p) => match serde_json::from_value(p.clone()) {
                Ok(p) => p,
                Err(e) => {
                    differ(format!("its parts cannot be read: {e}"));
                    continue;
                }
            },
        };
        let mut parts = Vec::new();
        for (k, p) in stored.into_iter().enumerate() {
            let part = Part::new(p.label.clone(), p.seeds.clone(), p.from.clone(), p.question);
            let answer = serde_json::to_value(&part.result).unwrap_or(Value::Null);
            if answer != p.result {
                differ(format!(
                    "part {k} ({}): the test gives {answer}, report.json says {}",
                    p.label, p.result
                ));
            }
            for problem in cited(&part, &runs) {
                differ(format!("part {k} ({}): {problem}", p.label));
            }
            parts.push(part);
        }
        found.parts += parts.len();
        let outcome = claim.get("verdict").and_then(Value::as_str).unwrap_or("");
        let reason = claim.get("reason").and_then(Value::as_str);
        let unmeasured = (outcome == "not_measured").then_some(reason).flatten();
        let judged = judge(&parts, unmeasured);
        let again = serde_json::to_value(&judged.outcome).unwrap_or(Value::Null);
        if again.get("verdict").and_then(Value::as_str) != Some(outcome) {
            differ(format!(
                "its parts decide {}, report.json says {outcome}",
                again.get("verdict").and_then(Value::as_str).unwrap_or("?")
            ));
        }
        let stored_usize = |key: &str| claim.get(key).and_then(Value::as_u64).map(|v| v as usize);
        if !parts.is_empty() && stored_usize("deciding_part") != judged.deciding_part {
            differ(format!(
                "the deciding part is {:?}, report.json says {:?}",
                judged.deciding_part,
                stored_usize("deciding_part")
            ));
        }
        if stored_usize("seeds_needed") != judged.seeds_needed {
            differ(format!(
                "the seeds needed are {:?}, report.json says {:?}",
                judged.seeds_needed,
                stored_usize("seeds_needed")
            ));
        }
        let floats = |key: &str| -> Vec<Value> {
            claim
                .get(key)
                .and_then(Value::as_array)
                .cloned()
                .unwrap_or_default()
        };
        let json = |v: &[f64]| -> Vec<Value> { v.iter().map(|x| serde_json::json!(x)).collect() };
        if !parts.is_empty()
            && (json(&judged.adjusted) != floats("adjusted")
                || json(&judged.adjusted_opposite) != floats("adjusted_opposite"))
        {
            differ("its Holm-adjusted p-values differ".into());
        }
        if let Some(k) = agreeing(claim, &parts)
            && stored_usize("seeds_agreeing") != Some(k)
        {
            differ(format!(
                "{k} seeds agree, report.json says {:?}",
                stored_usize("seeds_agreeing")
            ));
        }
        found.claims += 1;
    }
    let tables = json.get("tables").cloned().unwrap_or(Value::Null);
    let (cells, problems) = super::cells::check(&tables, &runs);
    found.cells = cells;
    found.differences.extend(problems);
    Ok(found)
}

/// The count of seeds (or runs) agreeing with the claim, from its parts as the
/// claim counted them: `None` where it counted none.
fn agreeing(claim: &Value, parts: &[Part]) -> Option<usize> {
    claim.get("seeds_agreeing")?.as_u64()?;
    let each: Vec<Vec<bool>> = parts.iter().map(|p| p.question.agreement()).collect();
    let count = |v: &[bool]| v.iter().filter(|a| **a).count();
    if claim.get("counted_over").and_then(Value::as_str) == Some("runs") {
        return Some(each.iter().map(|v| count(v)).sum());
    }
    Some(count(&agreement_by_seed(parts)))
}

/// Every value of `part` that cites a run field and differs from the run's record.
fn cited(part: &Part, runs: &[RunRecord]) -> Vec<String> {
    let mut problems = Vec::new();
    let record = |cite: &Cite, seed: u64| {
        runs.iter()
            .find(|r| r.experiment == cite.experiment && r.seed == seed)
    };
    let mut check = |cite: &Cite, seeds: &[u64], values: Vec<Value>| {
        for (seed, v) in seeds.iter().zip(values) {
            let Some(r) = record(cite, *seed) else {
                problems.push(format!("no run {} seed {seed} in runs", cite.experiment));
                continue;
            };
            let in_runs = match r.time(&cite.field) {
                Some(t) => serde_json::to_value(t).ok(),
                None => r.field(&cite.field).map(|x| serde_json::json!(x)),
            };
            if in_runs.as_ref() != Some(&v) {
                problems.push(format!(
                    "seed {seed}'s value {v} is not {}'s {} in runs ({})",
                    cite.experiment,
                    cite.field,
                    in_runs.map_or("absent".into(), |x| x.to_string())
                ));
            }
        }
    };
    let json = |v: &[f64]| v.iter().map(|x| serde_json::json!(x)).collect::<Vec<_>>();
    let times = |v: &[super::inference::censored::Time]| {
        v.iter()
            .map(|t| serde_json::to_value(t).unwrap_or(Value::Null))
            .collect::<Vec<_>>()
    };
    // The samples a question reads, with the seeds of each.
    let samples: Vec<(usize, usize, Vec<Value>)> = match &part.question {
        Question::Mean { values, .. } => vec![(0, 0, json(values))],
        Question::PairedDifference { a, b, .. }
        | Question::NoWorse {
            a, b, paired: true, ..
        }
        | Question::Equivalent { a, b, .. } => vec![(0, 0, json(a)), (1, 0, json(b))],
        Question::Difference { a, b, .. }
        | Question::NoWorse {
            a,
            b,
            paired: false,
            ..
        } => vec![(0, 0, json(a)), (1, a.len(), json(b))],
        Question::SoonerPaired { a, b, .. } => vec![(0, 0, times(a)), (1, 0, times(b))],
        Question::Sooner { a, b, .. } => vec![(0, 0, times(a)), (1, a.len(), times(b))],
        Question::EachSeed { .. } | Question::Slope { .. } => Vec::new(),
    };
    for (k, offset, values) in samples {
        if let Some(Some(cite)) = part.from.get(k) {
            let seeds = part.seeds.get(offset..).unwrap_or_default();
            check(cite, seeds, values);
        }
    }
    problems.extend(complete(part, runs));
    problems
}

/// Whether a part read every seed its cited samples have in `runs`: a seed left
/// out of a sample (and the answer rewritten to match) is a difference too. Pairs
/// read the seeds both sides have; a pair with a derived side is not checked.
fn complete(part: &Part, runs: &[RunRecord]) -> Option<String> {
    let present = |cite: &Cite| -> Vec<u64> {
        let mut seeds: Vec<u64> = runs
            .iter()
            .filter(|r| r.experiment == cite.experiment)
            .filter(|r| {
                r.time(&cite.field).is_some() || r.field(&cite.field).is_some_and(f64::is_finite)
            })
            .map(|r| r.seed)
            .collect();
        seeds.sort_unstable();
        seeds
    };
    let sorted = |s: &[u64]| {
        let mut s = s.to_vec();
        s.sort_unstable();
        s
    };
    let from = |k: usize| part.from.get(k).cloned().flatten();
    let (expected, read): (Vec<u64>, Vec<u64>) = match &part.question {
        Question::Mean { .. } => (present(&from(0)?), sorted(&part.seeds)),
        Question::PairedDifference { .. }
        | Question::NoWorse { paired: true, .. }
        | Question::Equivalent { .. }
        | Question::SoonerPaired { .. } => {
            let (a, b) = (present(&from(0)?), present(&from(1)?));
            let both: Vec<u64> = a.into_iter().filter(|s| b.contains(s)).collect();
            (both, sorted(&part.seeds))
        }
        Question::Difference { a, .. }
        | Question::NoWorse {
            a, paired: false, ..
        } => {
            let split = a.len().min(part.seeds.len());
            return [(0, &part.seeds[..split]), (1, &part.seeds[split..])]
                .into_iter()
                .find_map(|(k, seeds)| {
                    let cite = from(k)?;
                    let want = present(&cite);
                    (want != sorted(seeds)).then(|| {
                        format!(
                            "it reads seeds {seeds:?} of {}'s {}, the runs have {want:?}",
                            cite.experiment, cite.field
                        )
                    })
                });
        }
        Question::Sooner { a, .. } => {
            let split = a.len().min(part.seeds.len());
            let cite = from(0)?;
            (present(&cite), sorted(&part.seeds[..split]))
        }
        Question::EachSeed { .. } | Question::Slope { .. } => return None,
    };
    (expected != read).then(|| format!("it reads seeds {read:?}, its runs have {expected:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::evidence::RunRecord;
    use crate::report::question::Sample;
    use crate::report::render::{Report, ReportHeader};
    use crate::report::stats::RunResult;
    use crate::report::stats::tests::run_with_returns;
    use crate::report::verdict::Finding;
    use metapolicy_common::evaluation::EvaluationSummary;

    /// A report of one claim, "meta > base", over five seeds of experiment `m`.
    fn written() -> (tempfile::TempDir, Value) {
        let runs: Vec<RunResult> = (0..5u64)
            .map(|s| {
                let mut r = run_with_returns(&[0.0, 1.0]);
                r.seed = s;
                r.summary.evaluation = Some(EvaluationSummary {
                    episodes: 10,
                    success_rate: 0.5,
                    average_return: 10.0 + s as f64,
                    std_return: 0.0,
                    average_steps: 1.0,
                    measures: Vec::new(),
                });
                r
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let mut report = Report::new(dir.path(), true);
        let meta = Sample::of("m", &runs, "final_return");
        let base = Sample::derived(&runs, vec![9.0, 9.5, 11.0, 12.5, 13.0]);
        let other = Sample::derived(&runs, vec![0.0; 5]);
        report.verdict(
            "meta > base",
            Finding::all(vec![
                Finding::greater("meta > base", &meta, &base),
                Finding::at_least("meta >= 0", &meta, 0.0),
                Finding::greater("meta > zero", &meta, &other),
            ]),
            "measured".into(),
        );
        report.verdict("quick", Finding::not_measured("in quick mode"), "—".into());
        let records: Vec<RunRecord> = runs.iter().map(|r| RunRecord::of("m", r)).collect();
        let header = ReportHeader::for_tests(true, 5);
        report.write(header, &[], &records).unwrap();
        let text = std::fs::read_to_string(dir.path().join("report.json")).unwrap();
        (dir, serde_json::from_str(&text).unwrap())
    }

    #[test]
    fn a_written_report_verifies_and_one_changed_number_names_its_claim() {
        let (dir, json) = written();
        let found = verify(dir.path()).unwrap();
        assert!(found.differences.is_empty(), "{:?}", found.differences);
        assert_eq!((found.claims, found.parts), (2, 3));

        // A run's return changed: the part citing it no longer matches runs.
        let mut changed = json.clone();
        changed["runs"][2]["final_return"] = serde_json::json!(12.5);
        let d = verify_json(&changed).unwrap().differences;
        assert!(
            d.iter()
                .any(|d| d.starts_with("meta > base: part 0 (meta > base): seed 2's value 12.0")),
            "{d:?}"
        );
        // A value in a question changed: the recorded answer no longer follows.
        let mut changed = json.clone();
        changed["claims"][0]["parts"][0]["question"]["b"][0] = serde_json::json!(9.25);
        let d = verify_json(&changed).unwrap().differences;
        assert!(
            d.iter()
                .any(|d| d.contains("part 0 (meta > base): the test gives")),
            "{d:?}"
        );
        // A p-value changed.
        let mut changed = json.clone();
        changed["claims"][0]["parts"][1]["result"]["p_value"] = serde_json::json!(0.5);
        let d = verify_json(&changed).unwrap().differences;
        assert!(
            d.iter().any(|d| d.starts_with("meta > base: part 1")),
            "{d:?}"
        );
        // The verdict changed.
        let mut changed = json.clone();
        let verdict = changed["claims"][0]["verdict"]
            .as_str()
            .unwrap()
            .to_string();
        changed["claims"][0]["verdict"] = serde_json::json!(if verdict == "holds" {
            "inconclusive"
        } else {
            "holds"
        });
        let d = verify_json(&changed).unwrap().differences;
        assert!(
            d.iter()
                .any(|d| d.starts_with("meta > base: its parts decide")),
            "{d:?}"
        );
        // A seed dropped from a part, its answer rewritten to match: the runs
        // still have that seed.
        let mut changed = json.clone();
        let part = &mut changed["claims"][0]["parts"][1];
        part["seeds"].as_array_mut().unwrap().pop();
        part["question"]["values"].as_array_mut().unwrap().pop();
        let q: Question = serde_json::from_value(part["question"].clone()).unwrap();
        part["result"] = serde_json::to_value(q.answer()).unwrap();
        let d = verify_json(&changed).unwrap().differences;
        assert!(
            d.iter()
                .any(|d| d
                    .starts_with("meta > base: part 1 (meta >= 0): it reads seeds [0, 1, 2, 3]")),
            "{d:?}"
        );
        // A claim's agreeing seeds changed.
        let mut changed = json.clone();
        changed["claims"][0]["seeds_agreeing"] = serde_json::json!(1);
        assert_eq!(verify_json(&changed).unwrap().differences.len(), 1);
        // Not a report at all: an error, not a panic.
        assert!(verify_json(&serde_json::json!({"runs": 3})).is_err());
        let old = verify_json(&serde_json::json!({"claims": []})).unwrap_err();
        assert!(old.contains("no `runs`"), "{old}");
        assert!(verify_json(&serde_json::json!({"runs": []})).is_err());
    }
}
