//! What a report is made of while it is written: the markdown, the claims with their
//! verdicts, the machine-readable tables, and the figures beside them; and how the
//! finished report is laid out in `report.md` and `report.json`.

use std::path::{Path, PathBuf};

use metapolicy_common::files::write_atomically;
use serde::Serialize;
use serde_json::{Value, json};

use super::stats::RunResult;
use super::verdict::{Finding, Outcome};
use crate::error::{Error, Result};
use crate::plots::SeedCurve;

/// A claim of the paper, what the seeds say of it, and what we measured.
#[derive(Debug, Serialize)]
pub struct Verdict {
    pub claim: String,
    /// `verdict` (holds, does_not_hold, inconclusive, not_measured) and, when not
    /// measured, `reason`.
    #[serde(flatten)]
    pub outcome: Outcome,
    /// Seeds (or runs, per `counted_over`) whose numbers agree with the claim, of
    /// `seeds` (claims decided seed by seed).
    pub seeds_agreeing: Option<usize>,
    pub seeds: Option<usize>,
    pub counted_over: &'static str,
    pub measured: String,
}

impl Verdict {
    /// The claims table's verdict cell.
    fn cell(&self) -> String {
        let seeds = match (self.seeds_agreeing, self.seeds) {
            (Some(k), Some(n)) => format!(" ({k}/{n} {})", self.counted_over),
            _ => String::new(),
        };
        match &self.outcome {
            Outcome::Holds => format!("holds{seeds}"),
            Outcome::DoesNotHold => format!("**does not hold**{seeds}"),
            Outcome::Inconclusive => format!("inconclusive{seeds}"),
            Outcome::NotMeasured(reason) if reason.starts_with("in quick mode") => {
                format!("not measured {reason}")
            }
            Outcome::NotMeasured(reason) => format!("not measured: {reason}"),
        }
    }
}

/// The report being written.
pub struct Report {
    pub md: String,
    pub verdicts: Vec<Verdict>,
    pub tables: serde_json::Map<String, Value>,
    /// A quick report: claims its short runs cannot reach are "not measured in
    /// quick mode".
    pub quick: bool,
    out: PathBuf,
}

impl Report {
    pub fn new(out: &Path, quick: bool) -> Report {
        Report {
            md: String::new(),
            verdicts: Vec::new(),
            tables: serde_json::Map::new(),
            quick,
            out: out.to_path_buf(),
        }
    }

    /// Records a claim's verdict.
    pub fn verdict(&mut self, claim: impl Into<String>, finding: Finding, measured: String) {
        let agreeing = finding.seeds_agreeing();
        let counted_over = finding.unit;
        self.verdicts.push(Verdict {
            claim: claim.into(),
            outcome: finding.outcome,
            seeds_agreeing: agreeing.map(|(k, _)| k),
            seeds: agreeing.map(|(_, n)| n),
            counted_over,
            measured,
        });
    }

    /// In quick mode, a claim about convergence at an experiment's budget: its runs
    /// have only a fraction of that budget, so it is not measured.
    pub fn needs_the_budget(&self) -> Option<Finding> {
        self.quick.then(|| {
            Finding::not_measured(
                "in quick mode (its runs have a fraction of the iterations the claim is about)",
            )
        })
    }

    /// Why a claim that needs `needed` iterations cannot be measured on runs of
    /// `ran`: in quick mode, "not measured in quick mode".
    pub fn too_short(&self, needed: usize, ran: usize) -> Finding {
        Finding::not_measured(if self.quick {
            format!("in quick mode (its runs stop at iteration {ran}; the claim needs {needed})")
        } else {
            format!("the runs stop at iteration {ran}; the claim needs {needed}")
        })
    }

    pub fn table(&mut self, name: impl Into<String>, value: Value) {
        self.tables.insert(name.into(), value);
    }

    /// Writes a figure beside the report.
    /// Writes the figure `file` (`.svg`) and its PNG; returns the PNG's name, which
    /// the markdown embeds (viewers that show no SVG show it).
    pub fn figure(&self, file: &str, svg: &str) -> Result<String> {
        crate::plots::png::write_svg_and_png(&self.out.join(file), svg)?;
        Ok(Path::new(file).with_extension("png").display().to_string())
    }

    /// Whether a file (e.g. a run's switching map) exists beside the report.
    pub fn has_file(&self, file: &str) -> bool {
        self.out.join(file).exists()
    }

    /// Appends the claims table, then writes `report.md` and `report.json`.
    pub fn write(
        mut self,
        header: ReportHeader,
        skipped: &[super::plan::Skipped],
        runs: &[super::evidence::RunRecord],
    ) -> Result<()> {
        self.md
            .push_str("## Claims\n\n| claim | verdict | measured |\n|---|---|---|\n");
        for v in &self.verdicts {
            self.md.push_str(&format!(
                "| {} | {} | {} |\n",
                v.claim,
                v.cell(),
                v.measured
            ));
        }
        write_atomically(&self.out.join("report.md"), self.md.as_bytes())?;
        let mut json = json!({
            "quick": header.quick,
            "seeds": header.seeds,
            "seconds": header.seconds,
            "rollout_seconds": header.rollout_seconds,
            "update_seconds": header.update_seconds,
            "tables": self.tables,
            "claims": self.verdicts,
            "runs": runs,
        });
        if !skipped.is_empty() {
            json["skipped"] = json!(skipped);
        }
        let text = serde_json::to_string_pretty(&json)
            .map_err(|e| Error::parse("encoding report.json", e))?;
        write_atomically(&self.out.join("report.json"), text.as_bytes())?;
        Ok(())
    }
}

/// What the report's header says about the invocation.
#[derive(Clone, Copy, Debug)]
pub struct ReportHeader {
    pub quick: bool,
    pub seeds: u64,
    pub seconds: f64,
    pub rollout_seconds: f64,
    pub update_seconds: f64,
    pub jobs: usize,
    pub made: usize,
    pub reused: usize,
    /// Shards whose runs this report was written from (0: none).
    pub merged_from: usize,
}

impl ReportHeader {
    /// The header under the suite's `title`.
    pub fn markdown(&self, title: &str) -> String {
        format!(
            "# {title}\n\n{} mode, {} seed(s) per experiment; {}this invocation made {} run(s) and reused {} finished ones in {:.0} s wall clock, {} run(s) at once. Summed over all runs (reused ones included): {:.0} s of rollouts and {:.0} s of TRPO updates; the rest is basis training and evaluation.\n\n",
            if self.quick { "Quick" } else { "Full" },
            self.seeds,
            match self.merged_from {
                0 => String::new(),
                n => format!("its runs were gathered from {n} shards' directories (`--merge`); "),
            },
            self.made,
            self.reused,
            self.seconds,
            self.jobs,
            self.rollout_seconds,
            self.update_seconds
        )
    }
}

/// The definitions every table uses.
pub const DEFINITIONS: &str = "## Definitions (used for every method)\n\n\
- **Return**: undiscounted return of an episode; a method's return is the mean over the seeded evaluation episodes of its final policy, the same episodes for the meta-policy and the fixed baselines of a seed (200 unless the experiment's `train.evaluation_episodes` says otherwise).\n\
- **Iterations / env steps to reach R**: the first TRPO iteration whose training batch's average return is >= R, and the environment steps used up to and including it (the exploration it took).\n\
- **Converged**: reached 90% of the way from the first iteration's batch return to the final level (mean batch return of the last 10 iterations).\n\
- **±**: 95% confidence interval of the mean over seeds (Student's t); the bands in plots are the seeds' range. A run that never reaches a level counts at its budget (censored: the true count is higher), and the row says how many did.\n\
- **Success rates**: pooled over all seeds' evaluation episodes, with a Wilson 95% interval in brackets (it never leaves 0-100%; its unit is the episode, so seed-to-seed spread shows in the claims' seed counts instead).\n\
- **Verdicts**: *holds* when the seeds' 95% interval lies on the claim's side (for a comparison: of the seed-by-seed difference), or, for a claim each seed meets or not, when a one-sided sign test at α = 0.05 rejects that each seed meets it by a coin toss (5 of 5 seeds, 9 of 10); *does not hold* when the interval lies on the other side (or the sign test the other way rejects: 0 of 5, 1 of 10); *inconclusive* otherwise; *not measured* when the runs cannot measure it, with the reason. A claim over several experiments holds when each part holds and does not hold when any part does not; its count is then over all the parts' runs. A verdict that censored values lean towards (a censored count is truly higher) is only inconclusive.\n\n";

/// Mean and range over seeds of the batch return per iteration.
pub fn seed_curve(label: &str, runs: &[RunResult]) -> SeedCurve {
    let len = runs.iter().map(|r| r.progress.len()).min().unwrap_or(0);
    let points = (0..len)
        .map(|k| {
            let v: Vec<f64> = runs.iter().map(|r| r.progress[k].average_return).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            [k as f64 + 1.0, mean, lo, hi]
        })
        .collect();
    SeedCurve {
        label: label.into(),
        points,
    }
}
