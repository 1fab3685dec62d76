//! A report spread over machines. `learner report --shard K/N` makes a
//! deterministic share of the suite's runs, chosen from the whole plan (never from
//! what happens to be finished) and balanced by each run's expected cost;
//! `learner report --merge DIR...` gathers the shards' run directories into its
//! `--out` and writes the report from them. Every run is deterministic, so the
//! merged report is the unsharded one.

use std::path::{Path, PathBuf};

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::networks::NetworkKind;

use serde::{Deserialize, Serialize};

use super::plan::{PlannedRun, Skipped};
use crate::error::{Error, Result};
use crate::record::{Record, RecordFile};

/// Shard `index` (0-based) of `count`, parsed from `K/N` (1-based, as a user counts).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// Most shards a split has (far more than any suite's runs).
const MAX_SHARDS: usize = 10_000;

impl Shard {
    /// `K/N` with 1 <= K <= N <= `MAX_SHARDS`.
    pub fn parse(text: &str) -> std::result::Result<Shard, String> {
        let bad = || format!("`{text}` is not K/N with 1 <= K <= N (e.g. 1/4)");
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || k > n {
            return Err(bad());
        }
        if n > MAX_SHARDS {
            return Err(format!("`{text}`: at most {MAX_SHARDS} shards"));
        }
        Ok(Shard {
            index: k - 1,
            count: n,
        })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index + 1, self.count)
    }
}

/// How much slower a GRU's step and update are than an MLP's, per env step (the
/// full report's runs: see `expected_cost`).
const RECURRENT_COST: f64 = 3.0;

/// A run's expected cost in MLP-env-step units: its TRPO iterations (the
/// fine-tuning's included) times its batch, a recurrent network weighted by
/// `RECURRENT_COST`. Only the ranking and the sums matter: they balance the shards.
pub fn expected_cost(cfg: &ExperimentConfig) -> f64 {
    let train = &cfg.train;
    let iterations = train.iterations + train.fine_tune.as_ref().map_or(0, |f| f.iterations);
    let weight = match train.network {
        NetworkKind::Gru => RECURRENT_COST,
        _ => 1.0,
    };
    (iterations * train.batch_size) as f64 * weight
}

/// Which runs of `plan` shard `shard` makes: longest expected cost first, each to
/// the shard with the least cost so far (ties: the lower shard, then plan order).
/// It depends on the plan alone, so every machine computes the same split.
pub fn share(plan: &[PlannedRun], shard: Shard) -> Vec<bool> {
    let mut order: Vec<usize> = (0..plan.len()).collect();
    let costs: Vec<f64> = plan.iter().map(|r| expected_cost(&r.run.config)).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]).then(a.cmp(&b)));
    let mut load = vec![0.0f64; shard.count];
    let mut mine = vec![false; plan.len()];
    for k in order {
        let lightest = (0..shard.count)
            .min_by(|&a, &b| load[a].total_cmp(&load[b]).then(a.cmp(&b)))
            .unwrap_or(0);
        load[lightest] += costs[k];
        mine[k] = lightest == shard.index;
    }
    mine
}

/// `shard.json` in a shard's `--out`, written once all of the shard's runs are
/// finished: what a merge checks it has.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    /// K of K/N (from 1).
    pub shard: usize,
    /// N.
    pub of: usize,
    /// The shard's runs, and how many of them this invocation made.
    pub runs: usize,
    pub made: usize,
    pub seconds: f64,
    /// Experiments whose environment did not start on the shard's machine: the
    /// merged report says so, as an unsharded one would.
    #[serde(default)]
    pub skipped: Vec<Skipped>,
}

impl Record for ShardRecord {
    const FILE: &'static str = "shard.json";
    const WHAT: &'static str = "shard record";
}

/// Checks that `shards` are the finished shards 1..N of one split, each once; the
/// experiments they skipped.
fn check_complete(shards: &[PathBuf]) -> Result<Vec<Skipped>> {
    let mut seen: Vec<(usize, usize, &Path)> = Vec::new();
    let mut skipped: Vec<Skipped> = Vec::new();
    for dir in shards {
        let file = RecordFile::<ShardRecord>::in_dir(dir);
        if !file.exists() {
            return Err(Error::invalid(
                "--merge",
                format!(
                    "{} has no shard.json: its shard has not finished (or it is not a shard's --out)",
                    dir.display()
                ),
            ));
        }
        let record = file.read()?;
        if let Some((_, _, other)) = seen.iter().find(|(k, _, _)| *k == record.shard) {
            return Err(Error::invalid(
                "--merge",
                format!(
                    "{} and {} are both shard {}",
                    other.display(),
                    dir.display(),
                    record.shard
                ),
            ));
        }
        seen.push((record.shard, record.of, dir));
        for s in record.skipped {
            match skipped.iter_mut().find(|k| k.experiment == s.experiment) {
                Some(k) => k.runs += s.runs,
                None => skipped.push(s),
            }
        }
    }
    let of = seen.first().map_or(0, |s| s.1);
    if let Some((k, n, dir)) = seen.iter().find(|s| s.1 != of) {
        return Err(Error::invalid(
            "--merge",
            format!(
                "{} is shard {k}/{n}, the others are of {of}: shards of one split only",
                dir.display()
            ),
        ));
    }
    let missing: Vec<String> = (1..=of)
        .filter(|k| !seen.iter().any(|s| s.0 == *k))
        .map(|k| format!("{k}/{of}"))
        .collect();
    if !missing.is_empty() {
        return Err(Error::invalid(
            "--merge",
            format!(
                "shard(s) {} missing: give every shard's --out",
                missing.join(", ")
            ),
        ));
    }
    Ok(skipped)
}

/// What a merge gathered: how many runs it copied, and the experiments the shards
/// skipped (their runs are in no shard).
pub struct Gathered {
    pub copied: usize,
    pub skipped: Vec<Skipped>,
}

/// Copies each run of `plan` not finished in `out` from the first of `shards` (each
/// a finished shard's `--out`, all the shards of one split) that finished it with
/// the same config; a run no shard has, of an experiment no shard skipped, is an
/// error naming it. Every run is found before `out` is made or anything copied, so a
/// merge that fails leaves nothing behind.
pub fn gather(plan: &[PlannedRun], shards: &[PathBuf], out: &Path) -> Result<Gathered> {
    if let Some(missing) = shards.iter().find(|s| !s.is_dir()) {
        return Err(Error::invalid(
            "--merge",
            format!("{} is not a directory (a shard's --out)", missing.display()),
        ));
    }
    let skipped = check_complete(shards)?;
    let mut copies = Vec::new();
    for r in plan.iter().filter(|r| !r.reusable) {
        let relative = r
            .dir()
            .strip_prefix(out)
            .map_err(|_| Error::invalid("--merge", format!("{} is outside --out", r.name)))?;
        let results = r.run.config.results_toml();
        let mut found = None;
        for dir in shards.iter().map(|s| s.join(relative)) {
            let same = ExperimentConfig::load(&dir.join("config.toml"))
                .is_ok_and(|done| done.results_toml() == results);
            if same && crate::run::summary::is_finished_intact(&dir)? {
                found = Some(dir);
                break;
            }
        }
        let Some(source) = found else {
            if skipped.iter().any(|s| s.experiment == r.name) {
                continue;
            }
            return Err(Error::invalid(
                "--merge",
                format!(
                    "no shard finished {} seed {} ({} under any of {}): did every shard run to the end?",
                    r.name,
                    r.seed,
                    relative.display(),
                    shards
                        .iter()
                        .map(|s| s.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        };
        copies.push((source, r.dir()));
    }
    std::fs::create_dir_all(out)
        .map_err(|e| Error::io(format!("creating {}", out.display()), e))?;
    for (source, run) in &copies {
        copy_dir(source, run)?;
    }
    Ok(Gathered {
        copied: copies.len(),
        skipped,
    })
}

/// Copies the directory `from` to `to` (replacing what was there), files and
/// subdirectories; through a temporary sibling, so a stopped merge leaves no
/// half-copied run that looks finished.
fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    let io = |what: String| move |e| Error::io(what, e);
    let partial = to.with_extension("merging");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(format!("removing {}", partial.display())))?;
    }
    copy_tree(from, &partial)?;
    if to.exists() {
        std::fs::remove_dir_all(to).map_err(io(format!("removing {}", to.display())))?;
    }
    std::fs::rename(&partial, to).map_err(io(format!("moving into {}", to.display())))
}

fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    let io = |what: String| move |e| Error::io(what, e);
    std::fs::create_dir_all(to).map_err(io(format!("creating {}", to.display())))?;
    for entry in std::fs::read_dir(from).map_err(io(format!("reading {}", from.display())))? {
        let entry = entry.map_err(io(format!("reading {}", from.display())))?;
        let (source, target) = (entry.path(), to.join(entry.file_name()));
        let kind = entry
            .file_type()
            .map_err(io(format!("reading {}", source.display())))?;
        if kind.is_dir() {
            copy_tree(&source, &target)?;
        } else {
            std::fs::copy(&source, &target).map_err(io(format!(
                "copying {} to {}",
                source.display(),
                target.display()
            )))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Shard;

    #[test]
    fn shards_are_k_of_n_counted_from_one() {
        assert_eq!(Shard::parse("1/2"), Ok(Shard { index: 0, count: 2 }));
        assert_eq!(Shard::parse("3/3").unwrap().to_string(), "3/3");
        for bad in ["0/2", "3/2", "2", "a/b", "1/0", "-1/2", ""] {
            let err = Shard::parse(bad).unwrap_err();
            assert!(err.contains("K/N"), "{bad}: {err}");
        }
        let err = Shard::parse("1/18446744073709551615").unwrap_err();
        assert!(err.contains("at most 10000 shards"), "{err}");
    }
}
