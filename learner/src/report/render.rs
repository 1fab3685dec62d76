//! What a report is made of while it is written: the markdown, the claims with their
//! verdicts, the machine-readable tables, and the figures beside them; and how the
//! finished report is laid out in `report.md` and `report.json`.

use std::path::{Path, PathBuf};

use metapolicy_common::files::write_atomically;
use serde::Serialize;
use serde_json::{Value, json};

use super::evidence::{LEVEL_WINDOW, LevelRecord, time_to_level};
use super::inference::TestName;
use super::question::{Cite, Times};
use super::stats::{Estimate, RunResult};
use super::verdict::{Finding, Outcome, Part};
use crate::error::{Error, Result};
use crate::plots::SeedCurve;
use crate::probe::ProbeReading;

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
    /// The parts the claim was judged on: each a question, its values and the
    /// test's answer (see `verdict::Part`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<Part>,
    /// The part that decided it, by index into `parts`.
    pub deciding_part: Option<usize>,
    /// Holm-adjusted p-values of the parts' tests and of their opposite tests.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub adjusted: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub adjusted_opposite: Vec<f64>,
    /// Inconclusive: the seeds that would decide its deciding part.
    pub seeds_needed: Option<usize>,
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

    /// The claims table's test cell: the deciding part's test and p-value, the
    /// number of parts Holm adjusted over, and for an inconclusive claim the seeds
    /// that would decide it.
    fn test_cell(&self) -> String {
        let Some(part) = self.deciding_part.and_then(|i| self.parts.get(i)) else {
            return "—".into();
        };
        let r = &part.result;
        let p = |x: f64| {
            if x.is_nan() {
                "p —".to_string()
            } else if x < 0.0001 {
                "p < 0.0001".to_string()
            } else {
                format!("p = {x:.4}")
            }
        };
        let i = self.deciding_part.unwrap_or(0);
        let against = self.outcome == Outcome::DoesNotHold;
        let shown = if against {
            self.adjusted_opposite
                .get(i)
                .copied()
                .unwrap_or(r.p_opposite)
        } else {
            r.p_value
        };
        let mut cell = format!(
            "{}, {}{}",
            test_name(r.test),
            if against { "against: " } else { "" },
            p(shown)
        );
        if self.parts.len() > 1 {
            let over = if against {
                "Holm-adjusted over"
            } else {
                "the weakest of"
            };
            cell.push_str(&format!(
                " ({over} {} parts; decided by: {})",
                self.parts.len(),
                part.label
            ));
        }
        if self.outcome == Outcome::Inconclusive {
            cell.push_str(&match self.seeds_needed {
                Some(n) => format!("; needs ~{n} seeds"),
                None => "; no seed count decides it at this effect".to_string(),
            });
        }
        cell
    }
}

/// A test as the claims table names it.
pub fn test_name(t: TestName) -> &'static str {
    match t {
        TestName::OneSampleT => "one-sample t",
        TestName::SlopeT => "slope t",
        TestName::PairedT => "paired t",
        TestName::Welch => "Welch t",
        TestName::PairedEquivalence => "paired equivalence (TOST)",
        TestName::PairedNonInferiority => "paired non-inferiority",
        TestName::WelchNonInferiority => "Welch non-inferiority",
        TestName::Sign => "sign test",
        TestName::CensoredSign => "censored sign test",
        TestName::Gehan => "Gehan rank test",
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
    /// Levels the claims named, per (experiment, seed): written into the runs'
    /// records.
    levels: Vec<(String, u64, LevelRecord)>,
    out: PathBuf,
}

impl Report {
    pub fn new(out: &Path, quick: bool) -> Report {
        Report {
            md: String::new(),
            verdicts: Vec::new(),
            tables: serde_json::Map::new(),
            quick,
            levels: Vec::new(),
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
            parts: finding.parts,
            deciding_part: finding.deciding_part,
            adjusted: finding.adjusted,
            adjusted_opposite: finding.adjusted_opposite,
            seeds_needed: finding.seeds_needed,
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

    /// When each run of `experiment` reached `level` (named `name` in its record:
    /// the mean batch return over [`LEVEL_WINDOW`] iterations at or above it), in
    /// iterations and in env steps, each citing the record.
    pub fn times_to<'r>(
        &mut self,
        experiment: &str,
        runs: impl IntoIterator<Item = &'r RunResult>,
        name: &str,
        level: f64,
    ) -> (Times, Times) {
        let mut out = (Times::default(), Times::default());
        for r in runs {
            let (iterations, env_steps) = time_to_level(&r.progress, level, LEVEL_WINDOW);
            out.0.seeds.push(r.seed);
            out.0.times.push(iterations);
            out.1.seeds.push(r.seed);
            out.1.times.push(env_steps);
            let record = LevelRecord {
                name: name.to_string(),
                level,
                iterations,
                env_steps,
            };
            if !self
                .levels
                .iter()
                .any(|(e, s, l)| e == experiment && *s == r.seed && l.name == name)
            {
                self.levels.push((experiment.to_string(), r.seed, record));
            }
        }
        let cite = |what: &str| {
            Some(Cite {
                experiment: experiment.to_string(),
                field: format!("levels.{name}.{what}"),
            })
        };
        out.0.from = cite("iterations");
        out.1.from = cite("env_steps");
        out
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
        let mut runs = runs.to_vec();
        for r in &mut runs {
            r.levels = self
                .levels
                .iter()
                .filter(|(e, s, _)| *e == r.experiment && *s == r.seed)
                .map(|(_, _, l)| l.clone())
                .collect();
        }
        self.md
            .push_str("## Claims\n\n| claim | verdict | test | measured |\n|---|---|---|---|\n");
        for v in &self.verdicts {
            self.md.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                v.claim,
                v.cell(),
                v.test_cell(),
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
            "probe": header.probe_json(),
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
    /// The machine's speed at the report's start and end (`crate::probe`).
    pub probe: Option<(ProbeReading, ProbeReading)>,
}

impl ReportHeader {
    /// A header with no timings, for the report's own tests.
    #[cfg(test)]
    pub fn for_tests(quick: bool, seeds: u64) -> ReportHeader {
        ReportHeader {
            quick,
            seeds,
            seconds: 0.0,
            rollout_seconds: 0.0,
            update_seconds: 0.0,
            jobs: 1,
            made: 0,
            reused: 0,
            merged_from: 0,
            probe: None,
        }
    }

    /// The probe's readings and their mean, the report's unit of work.
    fn probe_unit(&self) -> Option<(ProbeReading, ProbeReading, f64)> {
        self.probe
            .map(|(start, end)| (start, end, (start.seconds() + end.seconds()) / 2.0))
    }

    /// The probe's readings and the wall time in probe units (null without them).
    fn probe_json(&self) -> serde_json::Value {
        match self.probe_unit() {
            None => serde_json::Value::Null,
            Some((start, end, unit)) => {
                json!({
                    "start": start,
                    "end": end,
                    "unit_seconds": unit,
                    "seconds_in_units": self.seconds / unit,
                })
            }
        }
    }

    /// The probe's line of the header (empty without it).
    fn probe_markdown(&self) -> String {
        let Some((start, end, unit)) = self.probe_unit() else {
            return String::new();
        };
        format!(
            "Machine speed (one TRPO update of the MLP and one of the GRU meta-policy at batch 4,000, {} threads, `learner/src/probe.rs`): {:.1} ms at the start, {:.1} ms at the end; this invocation took {:.0} probe units (wall clock over their mean), which compares with a report made on another day.\n\n",
            start.threads,
            start.seconds() * 1e3,
            end.seconds() * 1e3,
            self.seconds / unit
        )
    }

    /// The header under the suite's `title`.
    pub fn markdown(&self, title: &str) -> String {
        format!(
            "# {title}\n\n{} mode, {} seed(s) per experiment; {}this invocation made {} run(s) and reused {} finished ones in {:.0} s wall clock, {} run(s) at once. Summed over all runs (reused ones included): {:.0} s of rollouts and {:.0} s of TRPO updates; the rest is basis training and evaluation.\n\n{}",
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
            self.update_seconds,
            self.probe_markdown()
        )
    }
}

/// The definitions every table uses.
pub const DEFINITIONS: &str = "## Definitions (used for every method)\n\n\
- **Return**: undiscounted return of an episode; a method's return is the mean over the seeded evaluation episodes of its final policy, the same episodes for the meta-policy and the fixed baselines of a seed (200 unless the experiment's `train.evaluation_episodes` says otherwise).\n\
- **Reaching a level**: a level is fixed in the suite before the runs (the Car-SD exploration and sensing-noise claims; the bandit and sweep sections still derive theirs from the runs, as each says); a run reaches it at the first iteration at which the mean batch return of the last 10 iterations is at or above it (not a single lucky batch), with the env steps used up to and including that iteration. A run that never does is censored at its budget (its time is known only to be larger), and tables give Kaplan-Meier medians (\"> budget\" when more than half never reach it) with the runs that reached it.\n\
- **±**: 95% confidence interval of the mean over seeds (Student's t); the bands of the learning curves are the same interval, iteration by iteration.\n\
- **Success rates**: the mean of the seeds' own success rates (each over its evaluation episodes), with a 95% bootstrap interval over seeds in brackets (20,000 resamples of the seeds, as rliable's stratified bootstrap): its unit is the seed, not the episode.\n\
- **Verdicts** are decided by named tests at α = 0.05, one-sided in the claim's direction, each on one value per seed (report.json's `claims` keep every test's values, statistic, interval and p-value, and `learner report --verify DIR` recomputes them): the *paired t* test where runs are pairs (same seed, basis set and evaluation episodes: a meta-policy and its baselines), *Welch's t* test where they are not (two experiments), a *one-sample t* test against a fixed bound, the *sign* test for a claim each seed meets or not (5 of 5 seeds, 9 of 10), a *non-inferiority* test within the suite's margin for \"no worse\" and \"closes the gap\", for times to a level the *censored sign* test on pairs (a pair counts only when both of its bounds agree; an undecided pair counts against the claim) or *Gehan's* rank test on runs that are not pairs, and a *slope t* test for growth over a sweep. A claim **holds** when its test rejects, **does not hold** when the test the other way rejects, and is **inconclusive** otherwise, with the seeds that would decide it at the effect observed (two-sided, power 0.8). A claim of several parts holds when every part's test rejects at α (the intersection-union test), and does not hold when some part's opposite test rejects at its Holm-Bonferroni adjusted level; the claims table names the part that decided it. *Not measured* when the runs cannot measure it, or its reference is degenerate (a method at 0% success on every seed, or one that never rose above its first batch), with the reason.\n\n";
/// Mean over seeds of the batch return per iteration, with the 95% t interval of
/// that mean as its band (the mean alone where one seed ran), and the final
/// policies' evaluation return beside it.
pub fn seed_curve(label: &str, runs: &[RunResult]) -> SeedCurve {
    let len = runs.iter().map(|r| r.progress.len()).min().unwrap_or(0);
    let band = |e: Estimate| {
        let half = if e.ci95.is_finite() { e.ci95 } else { 0.0 };
        (e.mean, e.mean - half, e.mean + half)
    };
    let points = (0..len)
        .map(|k| {
            let v: Vec<f64> = runs.iter().map(|r| r.progress[k].average_return).collect();
            let (mean, lo, hi) = band(Estimate::of(&v));
            [k as f64 + 1.0, mean, lo, hi]
        })
        .collect();
    let finals = Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>());
    SeedCurve {
        label: label.into(),
        points,
        final_evaluation: finals.mean.is_finite().then(|| {
            let (mean, lo, hi) = band(finals);
            [mean, lo, hi]
        }),
    }
}
