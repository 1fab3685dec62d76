//! Table cells that cite the runs they are computed from: a cell is the figure
//! (an [`Estimate`] of a return, a [`Rate`] of success) with the run field and the
//! seeds behind it, so that `learner report --verify` recomputes the figure from
//! report.json's `runs` rather than trusting it.

use serde_json::{Value, json};

use super::evidence::RunRecord;
use super::question::{Cite, Sample};
use super::stats::{Estimate, Rate};

/// The mean ± t interval of `sample`, citing it.
pub fn estimate(sample: &Sample) -> Value {
    let mut v = json!(Estimate::of(&sample.values));
    cite(&mut v, sample);
    v
}

/// The success rate of `sample` over seeds, `episodes` each (the runs' own
/// evaluation episodes), citing it.
pub fn rate(sample: &Sample, episodes: &[usize]) -> Value {
    let seeds: Vec<(f64, usize)> = sample
        .values
        .iter()
        .copied()
        .zip(episodes.iter().copied())
        .collect();
    let mut v = json!(Rate::of(&seeds));
    cite(&mut v, sample);
    v
}

fn cite(v: &mut Value, sample: &Sample) {
    if let Some(from) = &sample.from {
        v["from"] = json!(from);
        v["of_seeds"] = json!(sample.seeds);
    }
}

/// The cells of `tables` that cite the runs, and each that differs from what the
/// runs give, named by its table.
pub fn check(tables: &Value, runs: &[RunRecord]) -> (usize, Vec<String>) {
    let mut found = (0, Vec::new());
    if let Some(tables) = tables.as_object() {
        for (name, table) in tables {
            walk(name, table, runs, &mut found);
        }
    }
    found
}

fn walk(table: &str, v: &Value, runs: &[RunRecord], found: &mut (usize, Vec<String>)) {
    match v {
        Value::Object(map) => {
            if let (Some(from), Some(seeds)) = (map.get("from"), map.get("of_seeds")) {
                found.0 += 1;
                if let Some(problem) = recompute(v, from, seeds, runs) {
                    found.1.push(format!("table {table}: {problem}"));
                }
                return;
            }
            for child in map.values() {
                walk(table, child, runs, found);
            }
        }
        Value::Array(items) => items.iter().for_each(|c| walk(table, c, runs, found)),
        _ => {}
    }
}

/// The cell `v` recomputed from `runs`; `Some(problem)` when it differs.
fn recompute(v: &Value, from: &Value, seeds: &Value, runs: &[RunRecord]) -> Option<String> {
    let Ok(from) = serde_json::from_value::<Cite>(from.clone()) else {
        return Some(format!("its source {from} cannot be read"));
    };
    let Ok(seeds) = serde_json::from_value::<Vec<u64>>(seeds.clone()) else {
        return Some("its seeds cannot be read".into());
    };
    let mut values = Vec::new();
    let mut episodes = Vec::new();
    for s in &seeds {
        let Some(r) = runs
            .iter()
            .find(|r| r.experiment == from.experiment && r.seed == *s)
        else {
            return Some(format!("no run {} seed {s} in runs", from.experiment));
        };
        values.push(r.field(&from.field).unwrap_or(f64::NAN));
        episodes.push(r.evaluation_episodes);
    }
    let sample = Sample {
        seeds,
        values,
        from: Some(from.clone()),
    };
    let again = if v.get("lower").is_some() {
        rate(&sample, &episodes)
    } else {
        estimate(&sample)
    };
    (again != *v).then(|| {
        format!(
            "the cell of {}'s {} is {v}, the runs give {again}",
            from.experiment, from.field
        )
    })
}
