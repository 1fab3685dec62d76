//! `learner report --config configs/paper/all.toml [--quick] [--out DIR]`: runs the
//! paper's experiments over several seeds and writes a self-contained report
//! (`report.md` with SVG plots, and `report.json`) that puts this system's numbers
//! next to the paper's and gives each claim a verdict.
//!
//! - [`suite`]: the suite file: experiments, seeds, and each section's experiments
//!   and paper numbers;
//! - [`plan`]: the runs, reused or carried out `--jobs` at once;
//! - [`shard`]: a share of the runs for one machine (`--shard K/N`), and the
//!   shards' runs gathered into one report (`--merge DIR...`);
//! - [`stats`]: the statistics every table uses (with their definitions);
//! - [`inference`]: the named tests verdicts are decided by, and rliable's
//!   aggregates;
//! - [`cells`]: table cells that cite the run fields they are computed from;
//! - [`evidence`]: every run's own numbers, in report.json's `runs`;
//! - [`question`]: a claim's part as a test and the per-seed values it reads;
//! - [`verdict`]: a claim's finding, built from parts by the sections;
//! - [`judge`]: a claim judged from its parts (Holm across them), one rule for
//!   the report and `--verify`;
//! - [`verify`]: `--verify DIR`, every verdict recomputed from report.json;
//! - [`render`]: the report being written, and its files;
//! - `sections/`: one file per section family.
//!
//! Runs already finished with the same config are reused, so a stopped report
//! continues where it was.

pub mod cells;
pub mod evidence;
pub mod inference;
pub mod judge;
pub mod plan;
pub mod question;
pub mod render;
mod sections;
pub mod shard;
pub mod stats;
pub mod suite;
pub mod verdict;
pub mod verify;

use std::path::Path;
use std::time::Instant;

use tracing::info;

use self::render::{DEFINITIONS, Report, ReportHeader};
use self::sections::Results;
use self::stats::RunResult;
use self::suite::Suite;
use crate::basis::train::BasisSummary;
use crate::error::{Error, Result};
use crate::record::RecordFile;
use crate::run::progress::ProgressFile;
use crate::run::summary::SummaryFile;
use crate::stop::Stop;

/// How `learner report` runs the suite.
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// Fewer seeds and iterations (the suite's `[quick]`), for CI.
    pub quick: bool,
    /// Runs at once. Each TRPO update is single-threaded, so one run per core keeps
    /// every core busy; results do not depend on it (every run is deterministic).
    pub jobs: usize,
    /// Serve remote workers on this address: one port for every run going, each
    /// new session to the run with the fewest remote workers; workers reconnect
    /// from one run to the next.
    pub listen: Option<String>,
    /// `--set`: applied to every experiment's config.
    pub overrides: metapolicy_common::config::Overrides,
    /// `--check`: validate and print the plan, run nothing.
    pub check: bool,
    /// `--shard K/N`: make this share of the runs and write no report.
    pub shard: Option<shard::Shard>,
    /// `--merge DIR...`: the shards' `--out` directories (absolute), whose runs the
    /// report is written from.
    pub merge: Vec<std::path::PathBuf>,
}

/// Runs the suite at `suite_path` and writes the report into `out`.
pub fn run(suite_path: &Path, options: &ReportOptions, out: &Path, stop: &Stop) -> Result<()> {
    let started = Instant::now();
    let suite = Suite::load(suite_path)?;
    let seeds = if options.quick {
        suite.quick.seeds
    } else {
        suite.seeds
    };
    let make_plan = || plan::plan(&suite, suite_path, options.quick, &options.overrides, out);
    let mut plan = make_plan()?;
    let mut merged_skipped = None;
    if !options.merge.is_empty() && !options.check {
        let gathered = shard::gather(&plan, &options.merge, out)?;
        info!(
            copied = gathered.copied,
            shards = options.merge.len(),
            "runs gathered from the shards"
        );
        // A merge makes no run: what no shard made, a shard skipped.
        plan = make_plan()?;
        plan.retain(|r| r.reusable);
        merged_skipped = Some(gathered.skipped);
    }
    if let Some(s) = options.shard {
        let mine = shard::share(&plan, s);
        plan = plan
            .into_iter()
            .zip(mine)
            .filter_map(|(r, m)| m.then_some(r))
            .collect();
    }
    if options.check {
        print!("{}", plan::describe(&plan, out));
        return Ok(());
    }
    std::fs::create_dir_all(out)
        .map_err(|e| Error::io(format!("creating {}", out.display()), e))?;
    let jobs = options.jobs.max(1);
    let record = RecordFile::<shard::ShardRecord>::in_dir(out);
    if options.shard.is_some() && record.exists() {
        // Written again once this invocation finished every run of the shard.
        std::fs::remove_file(record.path())
            .map_err(|e| Error::io(format!("removing {}", record.path().display()), e))?;
    }
    let (plan, skipped) = match merged_skipped {
        Some(skipped) => (plan, skipped),
        None => plan::without_unavailable(plan)?,
    };
    // A shard writes no report, so it reads no probe.
    let threads = metapolicy_common::evaluation::available_threads();
    let probe_start = match options.shard {
        None => Some(crate::probe::measure(threads)?),
        Some(_) => None,
    };
    let made = plan::execute(&plan, jobs, options.listen.as_deref(), stop)?;
    if let Some(s) = options.shard {
        record.write(&shard::ShardRecord {
            shard: s.index + 1,
            of: s.count,
            runs: plan.len(),
            made,
            seconds: started.elapsed().as_secs_f64(),
            skipped: skipped.clone(),
        })?;
        info!(
            shard = %s,
            runs = plan.len(),
            made,
            seconds = started.elapsed().as_secs_f64(),
            "shard finished: write the report with `learner report --merge` over every shard's --out"
        );
        return Ok(());
    }

    let mut results = Results(
        suite
            .experiment
            .iter()
            .map(|e| (e.name.clone(), Vec::new()))
            .collect(),
    );
    let (mut rollout_seconds, mut update_seconds) = (0.0, 0.0);
    for r in &plan {
        let summary = SummaryFile::in_dir(r.dir()).read()?;
        rollout_seconds += summary.rollout_seconds;
        update_seconds += summary.update_seconds;
        let basis_summary = r.dir().join("basis_summary.json");
        results.0[r.experiment].1.push(RunResult {
            seed: r.seed,
            summary,
            progress: ProgressFile::in_dir(r.dir()).read()?,
            basis: RecordFile::<BasisSummary>::at(basis_summary).read().ok(),
            basis_set: crate::basis::set_name(&r.run)?,
        });
    }
    // Experiments `--quick` skipped.
    results.0.retain(|(_, runs)| !runs.is_empty());
    let probe_end = crate::probe::measure(threads)?;
    let probe = probe_start.map(|start| (start, probe_end));
    let header = ReportHeader {
        quick: options.quick,
        seeds,
        seconds: started.elapsed().as_secs_f64(),
        rollout_seconds,
        update_seconds,
        jobs,
        made,
        reused: plan.len() - made,
        merged_from: options.merge.len(),
        probe,
    };
    let mut report = Report::new(out, options.quick);
    report.md.push_str(&header.markdown(&suite.title));
    if !options.quick {
        report.md.push_str(&more_seeds(&suite));
    }
    report.md.push_str(&skipped_experiments(&skipped));
    report.md.push_str(DEFINITIONS);
    sections::write_all(&mut report, &suite, &results)?;
    report.write(header, &skipped, &evidence::records(&results))?;
    info!(report = %out.join("report.md").display(), seconds = header.seconds, "report written");
    Ok(())
}

/// What the report could not run here, and why.
fn skipped_experiments(skipped: &[plan::Skipped]) -> String {
    if skipped.is_empty() {
        return String::new();
    }
    let mut text = String::from(
        "**Skipped**: experiments whose environment's server did not start on this machine (is its Python side installed, and its `python3` on PATH?); their other seeds, if any finished earlier, are reported below.\n\n",
    );
    for s in skipped {
        text.push_str(&format!(
            "- {} ({} run(s) not made): {}\n",
            s.experiment, s.runs, s.reason
        ));
    }
    text.push('\n');
    text
}

/// The experiments a full report runs over another number of seeds than the suite's.
fn more_seeds(suite: &Suite) -> String {
    let other: Vec<String> = suite
        .experiment
        .iter()
        .filter_map(|e| {
            e.seeds
                .filter(|&n| n != suite.seeds)
                .map(|n| format!("{} ({n})", e.name))
        })
        .collect();
    if other.is_empty() {
        return String::new();
    }
    format!(
        "Experiments run over another number of seeds than the suite's {}: {}.\n\n",
        suite.seeds,
        other.join(", ")
    )
}
