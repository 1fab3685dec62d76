//! `learner report --config configs/paper/all.toml [--quick] [--out DIR]`: runs the
//! paper's experiments over several seeds and writes a self-contained report
//! (`report.md` with SVG plots, and `report.json`) that puts this system's numbers
//! next to the paper's and gives each claim a verdict.
//!
//! Definitions used for every method:
//! - *return*: the undiscounted return of an episode; a method's return is the mean
//!   over the 200 seeded evaluation episodes of its final policy (`summary.json`).
//! - *iterations (env steps) to reach R*: the first iteration whose training batch's
//!   average return is >= R, and the env steps used up to and including it.
//! - *converged*: reached 90% of the way from the first iteration's batch return to
//!   the final level (the mean batch return of the last 10 iterations).
//! - Across seeds: mean and a 95% confidence interval (Student's t over seeds).
//!
//! Runs already finished with the same config are reused, so a stopped report
//! continues where it was.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use common::config::{ExperimentConfig, write_atomically};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use tracing::info;

use crate::experiment::{self, Resume};
use crate::plots::{Level, SeedCurve, comparison_curves};

/// The suite file (`configs/paper/all.toml`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// Seeds per experiment (0, 1, ...).
    #[serde(default = "default_seeds")]
    pub seeds: u64,
    #[serde(default)]
    pub quick: QuickMode,
    pub experiment: Vec<SuiteExperiment>,
}

fn default_seeds() -> u64 {
    5
}

/// What `--quick` changes: fewer seeds and iterations (for CI).
#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QuickMode {
    pub seeds: u64,
    /// Each experiment's iterations are scaled by this (at least 5 remain).
    pub iterations_scale: f64,
}

impl Default for QuickMode {
    fn default() -> Self {
        QuickMode {
            seeds: 2,
            iterations_scale: 0.3,
        }
    }
}

/// One experiment of the suite: a config file, relative to the suite file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteExperiment {
    pub name: String,
    pub config: PathBuf,
    /// Whether `--quick` runs it too (default true).
    #[serde(default = "yes")]
    pub quick: bool,
}

fn yes() -> bool {
    true
}

/// One finished run of one experiment and seed.
struct RunResult {
    seed: u64,
    summary: Value,
    /// (iteration, batch average return, batch success rate, cumulative env steps)
    progress: Vec<[f64; 4]>,
    /// How the run's basis policies measured (`basis_summary.json`), when trained.
    basis: Option<Value>,
}

impl RunResult {
    fn final_return(&self) -> f64 {
        self.summary["evaluation"]["average_return"]
            .as_f64()
            .unwrap_or(f64::NAN)
    }

    fn final_success(&self) -> f64 {
        self.summary["evaluation"]["success_rate"]
            .as_f64()
            .unwrap_or(f64::NAN)
    }

    /// (iterations, env steps) to reach a batch return of `level`.
    fn to_reach(&self, level: f64) -> Option<(f64, f64)> {
        self.progress
            .iter()
            .find(|p| p[1] >= level)
            .map(|p| (p[0] + 1.0, p[3]))
    }

    /// The mean batch return of the last 10 iterations.
    fn final_level(&self) -> f64 {
        let tail = &self.progress[self.progress.len().saturating_sub(10)..];
        tail.iter().map(|p| p[1]).sum::<f64>() / tail.len().max(1) as f64
    }

    /// The mean batch return of iterations `from..=to` (1-based; those that ran).
    fn batch_return_over(&self, from: usize, to: usize) -> f64 {
        let rows: Vec<f64> = self
            .progress
            .iter()
            .skip(from.saturating_sub(1))
            .take(to + 1 - from.max(1))
            .map(|p| p[1])
            .collect();
        rows.iter().sum::<f64>() / rows.len().max(1) as f64
    }

    fn converged_at(&self) -> Option<f64> {
        let first = self.progress.first()?[1];
        let level = first + 0.9 * (self.final_level() - first);
        self.to_reach(level).map(|(i, _)| i)
    }
}

/// Mean and 95% confidence half-width over seeds.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: f64,
    pub n: usize,
}

impl Estimate {
    pub fn of(values: &[f64]) -> Estimate {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Estimate {
                mean: f64::NAN,
                ci95: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        if n == 1 {
            return Estimate {
                mean,
                ci95: f64::NAN,
                n,
            };
        }
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        // Student's t, two-sided 95%, by degrees of freedom.
        const T: [f64; 10] = [
            12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
        ];
        let t = T.get(n - 2).copied().unwrap_or(1.96);
        Estimate {
            mean,
            ci95: t * (var / n as f64).sqrt(),
            n,
        }
    }

    fn show(&self) -> String {
        if !self.mean.is_finite() {
            "—".into()
        } else if self.ci95.is_finite() {
            format!("{:.2} ± {:.2}", self.mean, self.ci95)
        } else {
            format!("{:.2} (1 seed)", self.mean)
        }
    }
}

/// A claim of the paper and what we measured.
#[derive(Debug, Serialize)]
pub struct Verdict {
    pub claim: String,
    pub holds: Option<bool>,
    pub measured: String,
}

/// One (experiment, seed) of the suite, resolved to a config file of its own.
struct PlannedRun {
    experiment: usize,
    seed: u64,
    name: String,
    config_path: PathBuf,
    run_dir: PathBuf,
    /// Whether an earlier report finished this run with the same config.
    reusable: bool,
}

/// How `learner report` runs the suite.
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// Fewer seeds and iterations (the suite's `[quick]`), for CI.
    pub quick: bool,
    /// Runs at once. Each TRPO update is single-threaded, so one run per core keeps
    /// every core busy; results do not depend on it (every run is deterministic).
    pub jobs: usize,
    /// Serve remote workers on this address from the runs of the first job slot,
    /// one run after another; workers reconnect from one run to the next.
    pub listen: Option<String>,
}

/// Runs the suite and writes the report into `out`.
pub fn run(
    suite_path: &Path,
    options: &ReportOptions,
    out: &Path,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let (quick, jobs) = (options.quick, options.jobs.max(1));
    let started = Instant::now();
    let text = std::fs::read_to_string(suite_path)
        .with_context(|| format!("reading {}", suite_path.display()))?;
    let suite: Suite = toml::from_str(&text)
        .with_context(|| format!("{} is not a suite", suite_path.display()))?;
    if suite.experiment.is_empty() {
        bail!("{}: no [[experiment]]", suite_path.display());
    }
    let seeds = if quick {
        suite.quick.seeds
    } else {
        suite.seeds
    };
    let base = suite_path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(out.join("configs"))?;
    let plan = plan_runs(&suite, base, quick, seeds, out)?;

    // Basis policies first, one experiment at a time: runs of one basis set share a
    // cache entry, and training it twice at once would race on its files.
    let mut prepared = std::collections::HashSet::new();
    for r in plan.iter().filter(|r| !r.reusable) {
        if prepared.insert(r.experiment) {
            info!(experiment = %r.name, "basis policies");
            experiment::prepare_basis(&r.config_path)
                .with_context(|| format!("basis policies of experiment {}", r.name))?;
        }
    }

    let pending: Vec<&PlannedRun> = plan.iter().filter(|r| !r.reusable).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let failure: std::sync::Mutex<Option<anyhow::Error>> = std::sync::Mutex::new(None);
    std::thread::scope(|s| {
        for slot in 0..jobs.min(pending.len().max(1)) {
            let (next, failure, pending, stop) = (&next, &failure, &pending, &stop);
            let listen = if slot == 0 {
                options.listen.clone()
            } else {
                None
            };
            s.spawn(move || {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(r) = pending.get(k) else { break };
                    if stop.load(std::sync::atomic::Ordering::SeqCst) {
                        break;
                    }
                    info!(experiment = %r.name, seed = r.seed, "running");
                    let outcome =
                        experiment::run(&r.config_path, Resume::No, listen.clone(), stop.clone())
                            .with_context(|| format!("experiment {} seed {}", r.name, r.seed))
                            .and_then(|summary| match summary.evaluation {
                                Some(_) => Ok(()),
                                None => bail!(
                                    "stopped before experiment {} seed {} finished",
                                    r.name,
                                    r.seed
                                ),
                            });
                    if let Err(e) = outcome {
                        // The first failure is the report's error; the others stop.
                        let mut first = failure.lock().unwrap_or_else(|p| p.into_inner());
                        if first.is_none() {
                            *first = Some(e);
                        }
                        stop.store(true, std::sync::atomic::Ordering::SeqCst);
                        break;
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    if stop.load(std::sync::atomic::Ordering::SeqCst) {
        bail!("stopped by a signal before every run finished; run the report again to continue");
    }

    let mut results: Vec<(String, Vec<RunResult>)> = suite
        .experiment
        .iter()
        .map(|e| (e.name.clone(), Vec::new()))
        .collect();
    let (mut rollout_seconds, mut update_seconds) = (0.0, 0.0);
    for r in &plan {
        let summary_path = r.run_dir.join("summary.json");
        let summary: Value = serde_json::from_slice(
            &std::fs::read(&summary_path).with_context(|| format!("{}", summary_path.display()))?,
        )
        .with_context(|| format!("{}", summary_path.display()))?;
        rollout_seconds += summary["rollout_seconds"].as_f64().unwrap_or(0.0);
        update_seconds += summary["update_seconds"].as_f64().unwrap_or(0.0);
        results[r.experiment].1.push(RunResult {
            seed: r.seed,
            summary,
            progress: read_progress(&r.run_dir.join("progress.csv"))?,
            basis: std::fs::read(r.run_dir.join("basis_summary.json"))
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok()),
        });
    }
    // Experiments `--quick` skipped.
    results.retain(|(_, runs)| !runs.is_empty());
    let seconds = started.elapsed().as_secs_f64();
    write_report(
        out,
        &results,
        quick,
        seeds,
        [seconds, rollout_seconds, update_seconds],
        [jobs, pending.len(), plan.len() - pending.len()],
    )
}

/// Resolves every (experiment, seed) of the suite to a config file under
/// `out/configs/` with absolute paths, and notes which runs can be reused.
fn plan_runs(
    suite: &Suite,
    base: &Path,
    quick: bool,
    seeds: u64,
    out: &Path,
) -> Result<Vec<PlannedRun>> {
    let mut plan = Vec::new();
    for (experiment, e) in suite.experiment.iter().enumerate() {
        if quick && !e.quick {
            continue;
        }
        for seed in 0..seeds {
            let config_path = base.join(&e.config);
            let mut cfg = ExperimentConfig::load(&config_path)?;
            cfg.seed = seed;
            if quick {
                let scaled = (cfg.train.iterations as f64 * suite.quick.iterations_scale).round();
                cfg.train.iterations = (scaled as usize).max(5);
            }
            let config_dir = config_path.parent().unwrap_or(Path::new("."));
            for f in &mut cfg.basis.files {
                *f = std::path::absolute(config_dir.join(&*f))?;
            }
            if let Some(from) = &mut cfg.basis.from {
                *from = std::path::absolute(config_dir.join(&*from))?;
            }
            let run_dir = out.join("runs").join(&e.name).join(format!("seed-{seed}"));
            cfg.run.dir = Some(std::path::absolute(&run_dir)?);
            let resolved = cfg.to_toml();
            // A run that served remote workers recorded the address; that does not
            // change its results, so it is not part of the comparison.
            let reusable =
                ExperimentConfig::load(&run_dir.join("config.toml")).is_ok_and(|mut done| {
                    done.service.listen = cfg.service.listen.clone();
                    done.to_toml() == resolved
                }) && run_dir.join("summary.json").exists();
            let path = out
                .join("configs")
                .join(format!("{}-seed-{seed}.toml", e.name));
            if !reusable {
                write_atomically(&path, resolved.as_bytes())?;
            }
            plan.push(PlannedRun {
                experiment,
                seed,
                name: e.name.clone(),
                config_path: path,
                run_dir,
                reusable,
            });
        }
    }
    Ok(plan)
}

fn read_progress(path: &Path) -> Result<Vec<[f64; 4]>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(i), Some(r), Some(s), Some(e)) = (
        col("Iteration"),
        col("AverageReturn"),
        col("SuccessRate"),
        col("EnvSteps"),
    ) else {
        bail!("{}: missing columns", path.display());
    };
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            let num = |k: usize| {
                v.get(k)
                    .and_then(|x| x.parse::<f64>().ok())
                    .unwrap_or(f64::NAN)
            };
            Ok([num(i), num(r), num(s), num(e)])
        })
        .collect()
}

/// Mean and range over seeds of a per-iteration column.
fn seed_curve(label: &str, runs: &[RunResult], column: usize) -> SeedCurve {
    let len = runs.iter().map(|r| r.progress.len()).min().unwrap_or(0);
    let points = (0..len)
        .map(|k| {
            let v: Vec<f64> = runs.iter().map(|r| r.progress[k][column]).collect();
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

fn find<'a>(results: &'a [(String, Vec<RunResult>)], name: &str) -> Option<&'a [RunResult]> {
    results
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, r)| r.as_slice())
}

/// A baseline's evaluation of every meta run, by JSON pointer into `baselines`.
fn baseline(runs: &[RunResult], pointer: &str, field: &str) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| r.summary["baselines"].pointer(pointer))
        .filter_map(|v| v[field].as_f64())
        .collect()
}

fn write_report(
    out: &Path,
    results: &[(String, Vec<RunResult>)],
    quick: bool,
    seeds: u64,
    [seconds, rollout_seconds, update_seconds]: [f64; 3],
    [jobs, made, reused]: [usize; 3],
) -> Result<()> {
    let mut md = String::new();
    let mut verdicts: Vec<Verdict> = Vec::new();
    let mut tables = serde_json::Map::new();
    let _ = writeln!(
        md,
        "# metapolicy: the paper's experiments, re-run\n\n{} mode, {seeds} seed(s) per experiment; this invocation made {made} run(s) and reused {reused} finished ones in {seconds:.0} s wall clock, {jobs} run(s) at once. Summed over all runs (reused ones included): {rollout_seconds:.0} s of rollouts and {update_seconds:.0} s of TRPO updates; the rest is basis training and evaluation.\n",
        if quick { "Quick" } else { "Full" }
    );
    md.push_str(DEFINITIONS);

    if let (Some(meta), new) = (find(results, "car-sd-meta"), find(results, "car-sd-new")) {
        car_sd_section(&mut md, &mut verdicts, &mut tables, out, meta, new)?;
    }
    let distractors: Vec<(f64, &[RunResult])> = (0..=16)
        .filter_map(|d| {
            find(results, &format!("car-barrier-distractors-{d}")).map(|r| (d as f64, r))
        })
        .collect();
    if !distractors.is_empty() {
        scaling_section(
            &mut md,
            &mut verdicts,
            &mut tables,
            out,
            &Scaling {
                title: "Car-Barrier: distractor policies (paper Fig. 3)",
                file: "distractors.svg",
                what: "random distractor policies besides the viable one",
                levels: &[100.0, 200.0, 300.0, 400.0],
                converge_claim: "Car-Barrier: with up to 5 distractors the meta-policy recovers the viable policy (final success rate >= 90% at every count)",
                linear_claim: "Car-Barrier: iterations to reach fixed reward levels grow roughly linearly with the distractors (R^2 >= 0.8 and a positive slope)",
            },
            &distractors,
        )?;
    }
    let controllers: Vec<(f64, &[RunResult])> = [4, 8, 12, 16]
        .iter()
        .filter_map(|m| find(results, &format!("hybrid-{m}")).map(|r| (*m as f64, r)))
        .collect();
    if !controllers.is_empty() {
        scaling_section(
            &mut md,
            &mut verdicts,
            &mut tables,
            out,
            &Scaling {
                title: "Hybrid Control: 4 to 16 controllers (paper Fig. 5)",
                file: "hybrid.svg",
                what: "LQR controllers, 4 of them solutions",
                levels: &[-80.0, -60.0, -40.0],
                converge_claim: "Hybrid Control: with up to 16 controllers the meta-policy converges (final success rate >= 90% at every count)",
                linear_claim: "Hybrid Control: iterations to reach fixed reward levels grow roughly linearly with the controllers (R^2 >= 0.8 and a positive slope)",
            },
            &controllers,
        )?;
    }
    noise_section(&mut md, &mut verdicts, &mut tables, out, results)?;
    shaping_section(&mut md, &mut verdicts, &mut tables, results);
    if let Some(runs) = find(results, "car-barrier-distractors-3") {
        ucb_section(&mut md, &mut verdicts, runs);
    }
    if let Some(runs) = find(results, "car-sd-stitched") {
        stitched_section(&mut md, out, runs);
    }
    let known = ["car-sd-meta", "car-sd-new", "car-sd-stitched"];
    let generic = |n: &str| {
        !known.contains(&n)
            && !n.starts_with("car-barrier-distractors-")
            && !n.starts_with("hybrid-")
            && !n.starts_with("car-sd-shaping-")
            && !n.starts_with("car-sd-noise-")
    };
    for (name, runs) in results.iter().filter(|(n, _)| generic(n)) {
        let file = format!("{name}.svg");
        let curve = seed_curve(name, runs, 1);
        write_atomically(
            &out.join(&file),
            comparison_curves(
                name,
                "TRPO iteration",
                "batch average return per episode",
                &[curve],
                &[],
            )
            .as_bytes(),
        )?;
        let r: Vec<f64> = runs.iter().map(RunResult::final_return).collect();
        let _ = writeln!(
            md,
            "## {name}\n\nFinal return {} over {} seeds.\n\n![{name}]({file})\n",
            Estimate::of(&r).show(),
            runs.len()
        );
    }

    md.push_str("## Claims\n\n| claim | verdict | measured |\n|---|---|---|\n");
    for v in &verdicts {
        let verdict = match v.holds {
            Some(true) => "holds",
            Some(false) => "**does not hold**",
            None => "not measured",
        };
        let _ = writeln!(md, "| {} | {verdict} | {} |", v.claim, v.measured);
    }
    write_atomically(&out.join("report.md"), md.as_bytes())?;
    let json = json!({
        "quick": quick,
        "seeds": seeds,
        "seconds": seconds,
        "rollout_seconds": rollout_seconds,
        "update_seconds": update_seconds,
        "tables": tables,
        "claims": verdicts,
    });
    write_atomically(
        &out.join("report.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    info!(report = %out.join("report.md").display(), seconds, "report written");
    Ok(())
}

const DEFINITIONS: &str = "## Definitions (used for every method)\n\n\
- **Return**: undiscounted return of an episode; a method's return is the mean over the 200 seeded evaluation episodes of its final policy (the same episodes for the meta-policy and the fixed baselines of a seed).\n\
- **Iterations / env steps to reach R**: the first TRPO iteration whose training batch's average return is >= R, and the environment steps used up to and including it (the exploration it took).\n\
- **Converged**: reached 90% of the way from the first iteration's batch return to the final level (mean batch return of the last 10 iterations).\n\
- **±**: 95% confidence interval of the mean over seeds (Student's t); the bands in plots are the seeds' range.\n\n";

fn car_sd_section(
    md: &mut String,
    verdicts: &mut Vec<Verdict>,
    tables: &mut serde_json::Map<String, Value>,
    out: &Path,
    meta: &[RunResult],
    new: Option<&[RunResult]>,
) -> Result<()> {
    let meta_return = Estimate::of(&meta.iter().map(RunResult::final_return).collect::<Vec<_>>());
    let meta_success = Estimate::of(
        &meta
            .iter()
            .map(RunResult::final_success)
            .collect::<Vec<_>>(),
    );
    // The best basis policy alone: the better of the basis policies by mean return.
    let basis_count = meta
        .first()
        .and_then(|r| {
            r.summary["baselines"]["basis_alone"]
                .as_array()
                .map(Vec::len)
        })
        .unwrap_or(0);
    let basis: Vec<(String, Vec<f64>, Vec<f64>)> = (0..basis_count)
        .map(|i| {
            let name = meta[0].summary["baselines"]["basis_alone"][i]["name"]
                .as_str()
                .unwrap_or("?")
                .to_string();
            let p = format!("/basis_alone/{i}/evaluation");
            (
                name,
                baseline(meta, &p, "average_return"),
                baseline(meta, &p, "success_rate"),
            )
        })
        .collect();
    let best = basis
        .iter()
        .max_by(|a, b| Estimate::of(&a.1).mean.total_cmp(&Estimate::of(&b.1).mean));
    let voting = (
        baseline(meta, "/voting", "average_return"),
        baseline(meta, "/voting", "success_rate"),
    );
    let estimator = (
        baseline(meta, "/transition_estimator", "average_return"),
        baseline(meta, "/transition_estimator", "success_rate"),
    );
    let ucb = (
        baseline(meta, "/ucb_choice", "average_return"),
        baseline(meta, "/ucb_choice", "success_rate"),
    );
    let new_return =
        new.map(|n| Estimate::of(&n.iter().map(RunResult::final_return).collect::<Vec<_>>()));
    let new_success =
        new.map(|n| Estimate::of(&n.iter().map(RunResult::final_success).collect::<Vec<_>>()));
    let meta_iterations = meta.first().map_or(0, |r| r.progress.len());
    let new_iterations = new.and_then(|n| n.first()).map_or(0, |r| r.progress.len());

    let _ = writeln!(
        md,
        "## Car-SD: meta-policy vs the baselines (paper Fig. 4)\n\n| method | paper's return | our return | our success rate |\n|---|---|---|---|"
    );
    let mut row = |name: &str, paper: &str, r: Estimate, s: Estimate| {
        let _ = writeln!(
            md,
            "| {name} | {paper} | {} | {} |",
            r.show(),
            Estimate {
                mean: s.mean * 100.0,
                ci95: s.ci95 * 100.0,
                n: s.n
            }
            .show()
                + " %"
        );
        tables.insert(
            name.to_string(),
            json!({ "paper": paper, "return": r, "success_rate": s }),
        );
    };
    for (name, r, s) in &basis {
        let paper = if Some(name) == best.map(|b| &b.0) {
            "9.55 (best)"
        } else {
            ""
        };
        row(
            &format!("basis policy {name} alone"),
            paper,
            Estimate::of(r),
            Estimate::of(s),
        );
    }
    row(
        "voting",
        "31.92",
        Estimate::of(&voting.0),
        Estimate::of(&voting.1),
    );
    row(
        "transition estimator",
        "10.32",
        Estimate::of(&estimator.0),
        Estimate::of(&estimator.1),
    );
    row(
        "UCB1 best-in-set (its choice)",
        "",
        Estimate::of(&ucb.0),
        Estimate::of(&ucb.1),
    );
    if let (Some(r), Some(s)) = (new_return, new_success) {
        row(
            &format!("new policy, {new_iterations} iterations"),
            "89.16 (500 iterations)",
            r,
            s,
        );
    }
    row(
        &format!("meta-policy (MLP), {meta_iterations} iterations"),
        "87.90 (100 iterations)",
        meta_return,
        meta_success,
    );

    // The learning curves.
    let mut curves = vec![seed_curve("meta-policy", meta, 1)];
    if let Some(n) = new {
        curves.push(seed_curve("new policy", n, 1));
    }
    let mut levels: Vec<Level> = Vec::new();
    if let Some((name, r, _)) = best {
        levels.push(Level {
            label: format!("best basis alone ({name})"),
            value: Estimate::of(r).mean,
        });
    }
    levels.push(Level {
        label: "voting".into(),
        value: Estimate::of(&voting.0).mean,
    });
    levels.push(Level {
        label: "transition estimator".into(),
        value: Estimate::of(&estimator.0).mean,
    });
    write_atomically(
        &out.join("car_sd_curves.svg"),
        comparison_curves(
            "Car-SD: batch average return while training",
            "TRPO iteration (batch of 1,000 steps)",
            "average return per episode (undiscounted)",
            &curves,
            &levels,
        )
        .as_bytes(),
    )?;
    md.push_str("\n![Car-SD learning curves](car_sd_curves.svg)\n\n");

    // Claim 1: meta >= 2.6x the next best composition.
    let compositions = [
        ("voting", Estimate::of(&voting.0).mean),
        ("transition estimator", Estimate::of(&estimator.0).mean),
        (
            "best basis alone",
            best.map_or(f64::NAN, |b| Estimate::of(&b.1).mean),
        ),
        ("UCB1 choice", Estimate::of(&ucb.0).mean),
    ];
    let (next_name, next) = compositions
        .iter()
        .filter(|c| c.1.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .copied()
        .unwrap_or(("none", f64::NAN));
    let ratio = meta_return.mean / next;
    verdicts.push(Verdict {
        claim: "Car-SD: the meta-policy's return is >= 2.6x the next best composition's (paper: 87.90 / 31.92 = 2.75x)".into(),
        holds: (next > 0.0).then_some(ratio >= 2.6),
        measured: if next > 0.0 {
            format!("{:.2} / {next:.2} ({next_name}) = {ratio:.2}x", meta_return.mean)
        } else {
            format!(
                "the next best composition ({next_name}) returns {next:.2} <= 0: no ratio; the meta-policy returns {:.2}",
                meta_return.mean
            )
        },
    });
    // Claim 2: ordering meta > voting > best basis (the paper's Fig. 4), in return
    // and in success rate.
    let best_success = best.map_or(f64::NAN, |b| Estimate::of(&b.2).mean);
    let orderings = [
        (
            "return",
            [
                meta_return.mean,
                Estimate::of(&voting.0).mean,
                best.map_or(f64::NAN, |b| Estimate::of(&b.1).mean),
            ],
            1.0,
            "",
        ),
        (
            "success rate",
            [
                meta_success.mean,
                Estimate::of(&voting.1).mean,
                best_success,
            ],
            100.0,
            "%",
        ),
    ];
    for (what, [m, v, b], scale, unit) in orderings {
        verdicts.push(Verdict {
            claim: format!("Car-SD: meta-policy > voting > best basis policy alone, in {what}"),
            holds: Some(m > v && v > b),
            measured: format!(
                "{:.2}{unit} > {:.2}{unit} > {:.2}{unit}",
                m * scale,
                v * scale,
                b * scale
            ),
        });
    }
    // Claim 3: the new policy's reward with 80% less exploration.
    if let Some(n) = new {
        let target = Estimate::of(&n.iter().map(RunResult::final_level).collect::<Vec<_>>()).mean;
        let steps = |runs: &[RunResult]| -> Vec<f64> {
            runs.iter()
                .map(|r| r.to_reach(target).map_or(f64::NAN, |(_, s)| s))
                .collect()
        };
        let (m, nw) = (Estimate::of(&steps(meta)), Estimate::of(&steps(n)));
        let reached = meta.iter().filter(|r| r.to_reach(target).is_some()).count();
        let saving = 1.0 - m.mean / nw.mean;
        verdicts.push(Verdict {
            claim: "Car-SD: the meta-policy reaches the new policy's final reward with >= 80% less exploration (env steps)".into(),
            holds: (m.mean.is_finite() && nw.mean.is_finite()).then_some(saving >= 0.8),
            measured: format!(
                "new policy's final level {target:.2}: meta-policy {:.0} steps ({reached}/{} seeds reach it), new policy {:.0} steps: {:.0}% less",
                m.mean,
                meta.len(),
                nw.mean,
                100.0 * saving
            ),
        });
        let conv = |runs: &[RunResult]| {
            Estimate::of(
                &runs
                    .iter()
                    .map(|r| r.converged_at().unwrap_or(f64::NAN))
                    .collect::<Vec<_>>(),
            )
        };
        let _ = writeln!(
            md,
            "Converged (definition above) after {} iterations for the meta-policy and {} for the new policy.\n",
            conv(meta).show(),
            conv(n).show()
        );
    }
    let seeds: Vec<String> = meta.iter().map(|r| r.seed.to_string()).collect();
    let _ = writeln!(
        md,
        "Seeds {}. Our Car-SD rewards (SPEC 3.2): -0.01 x distance to the goal per step, +100 at the goal, -10 for a wall (which ends the episode), horizon 500 steps. A failing policy that hits a wall early loses less than one that wanders for 500 steps, which is why returns and success rates can rank the failing baselines differently.\n",
        seeds.join(", ")
    );
    Ok(())
}

/// A sweep over the number of basis policies (distractors, controllers).
struct Scaling<'a> {
    title: &'a str,
    file: &'a str,
    what: &'a str,
    /// Batch-return levels whose iterations-to-reach are compared.
    levels: &'a [f64],
    converge_claim: &'a str,
    linear_claim: &'a str,
}

/// Least squares y = a + b x: (slope, R^2).
fn linear_fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return None;
    }
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx == 0.0 || syy == 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some((slope, sxy * sxy / (sxx * syy)))
}

fn scaling_section(
    md: &mut String,
    verdicts: &mut Vec<Verdict>,
    tables: &mut serde_json::Map<String, Value>,
    out: &Path,
    s: &Scaling,
    sweep: &[(f64, &[RunResult])],
) -> Result<()> {
    let _ = writeln!(
        md,
        "## {}

Iterations to reach each batch-return level (mean ± 95% CI over seeds; seeds that never reach it are left out and counted).
",
        s.title
    );
    let mut header = format!("| {} | final return | success rate |", s.what);
    let mut rule = "|---|---|---|".to_string();
    for l in s.levels {
        let _ = write!(header, " iterations to {l} |");
        rule.push_str("---|");
    }
    let _ = writeln!(
        md,
        "{header}
{rule}"
    );
    let mut curves: Vec<SeedCurve> = s
        .levels
        .iter()
        .map(|l| SeedCurve {
            label: format!("iterations to reach {l}"),
            points: Vec::new(),
        })
        .collect();
    let mut table = Vec::new();
    for (x, runs) in sweep {
        let r = Estimate::of(&runs.iter().map(RunResult::final_return).collect::<Vec<_>>());
        let sr = Estimate::of(
            &runs
                .iter()
                .map(RunResult::final_success)
                .collect::<Vec<_>>(),
        );
        let mut row = format!("| {x} | {} | {:.1}% |", r.show(), 100.0 * sr.mean);
        let mut reach = Vec::new();
        for (k, l) in s.levels.iter().enumerate() {
            let its: Vec<f64> = runs
                .iter()
                .filter_map(|run| run.to_reach(*l).map(|(i, _)| i))
                .collect();
            let e = Estimate::of(&its);
            let _ = write!(row, " {} ({}/{}) |", e.show(), its.len(), runs.len());
            if its.len() == runs.len() && !its.is_empty() {
                let lo = its.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = its.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                curves[k].points.push([*x, e.mean, lo, hi]);
            }
            reach.push(json!({ "level": l, "iterations": e, "reached": its.len() }));
        }
        let _ = writeln!(md, "{row}");
        table.push(json!({ "x": x, "return": r, "success_rate": sr, "to_reach": reach }));
    }
    tables.insert(s.title.to_string(), Value::Array(table));
    write_atomically(
        &out.join(s.file),
        comparison_curves(
            s.title,
            s.what,
            "TRPO iterations to reach the level",
            &curves,
            &[],
        )
        .as_bytes(),
    )?;
    let _ = writeln!(md, "\n![{}]({})\n", s.title, s.file);

    // Recovered / converged: every sweep point's final policy reaches the goal in
    // >= 90% of the evaluation episodes.
    let worst = sweep
        .iter()
        .map(|(x, runs)| {
            let sr = Estimate::of(
                &runs
                    .iter()
                    .map(RunResult::final_success)
                    .collect::<Vec<_>>(),
            );
            (*x, sr.mean)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((f64::NAN, f64::NAN));
    verdicts.push(Verdict {
        claim: s.converge_claim.into(),
        holds: Some(worst.1 >= 0.9),
        measured: format!(
            "lowest final success rate {:.1}% (with {})",
            100.0 * worst.1,
            worst.0
        ),
    });
    let mut fits = Vec::new();
    let mut all_linear = true;
    for c in &curves {
        let pts: Vec<(f64, f64)> = c.points.iter().map(|p| (p[0], p[1])).collect();
        match linear_fit(&pts) {
            Some((slope, r2)) => {
                all_linear &= slope > 0.0 && r2 >= 0.8;
                fits.push(format!("{}: slope {slope:.1}/policy, R^2 {r2:.2}", c.label));
            }
            None => {
                all_linear = false;
                fits.push(format!(
                    "{}: reached by every seed at only {} sweep points",
                    c.label,
                    pts.len()
                ));
            }
        }
    }
    verdicts.push(Verdict {
        claim: s.linear_claim.into(),
        holds: Some(all_linear),
        measured: fits.join("; "),
    });
    Ok(())
}

/// The paper's stitched figure: seed 0's switching maps after 10, 50, 100, 500
/// iterations (those the run reached).
fn stitched_section(md: &mut String, out: &Path, runs: &[RunResult]) {
    let Some(first) = runs.first() else {
        return;
    };
    let dir = format!("runs/car-sd-stitched/seed-{}", first.seed);
    let _ = writeln!(
        md,
        "## The stitched figure (paper Fig. 1)\n\nThe active basis policy along 100 rollouts of the Car-SD meta-policy (seed {}) after 10, 50, 100 and 500 iterations; the shaded disc around the goal is the slip (D1) region.\n",
        first.seed
    );
    for it in [10, 50, 100, 500] {
        let file = format!("{dir}/switching_map_it{it}.svg");
        if out.join(&file).exists() {
            let _ = writeln!(md, "![after {it} iterations]({file})\n");
        } else {
            let _ = writeln!(md, "(not drawn: the run stopped before iteration {it})\n");
        }
    }
}

/// Reward shaping: meta vs new policy under each per-step cost.
/// The four methods of the sensing-noise experiment, as the suite names them
/// (`car-sd-noise-<percent>-<method>`).
const NOISE_METHODS: [(&str, &str); 4] = [
    ("meta-gru", "meta-policy, GRU"),
    ("meta-mlp", "meta-policy, MLP"),
    ("new-gru", "new policy, GRU"),
    ("new-mlp", "new policy, MLP"),
];

/// Sensing noise on Car-SD (paper Fig. 4): meta GRU/MLP vs new GRU/MLP at each noise
/// magnitude, and the paper's five statements about them.
fn noise_section(
    md: &mut String,
    verdicts: &mut Vec<Verdict>,
    tables: &mut serde_json::Map<String, Value>,
    out: &Path,
    results: &[(String, Vec<RunResult>)],
) -> Result<()> {
    // Levels: the percentages that have all four methods, smallest first.
    let mut levels: Vec<u32> = results
        .iter()
        .filter_map(|(n, _)| {
            n.strip_prefix("car-sd-noise-")?
                .split('-')
                .next()?
                .parse()
                .ok()
        })
        .collect();
    levels.sort_unstable();
    levels.dedup();
    let runs_of =
        |pct: u32, method: &str| find(results, &format!("car-sd-noise-{pct:02}-{method}"));
    levels.retain(|&pct| NOISE_METHODS.iter().all(|(m, _)| runs_of(pct, m).is_some()));
    if levels.is_empty() {
        return Ok(());
    }
    let _ = writeln!(
        md,
        "## Car-SD with sensing noise (paper Fig. 4)\n\n\
With probability 0.5 a step's observation gets Gaussian noise whose standard deviation is the given share of each state dimension's half-range (x, y: 2 m; speed: 0.3 m/s; heading: pi rad); rewards and dynamics use the true state. \
The basis policies are GRUs that TRPO trained on the noisy D1 and D2 maps (`basis.kind = \"trpo\"`). Batch 4,000 steps, step size 0.001, as in the paper. \
The paper gives no numbers here, only that the meta-policy converges in ~50 iterations while the new policy has not converged after 200, that a memory-less (MLP) meta-policy converges faster than a GRU one, and that history-dependent policies gain as the noise grows. \
Where our numbers differ, so does our setting: the paper does not say how its GRU basis policies were trained (ours: 100 TRPO iterations, step size 0.01, 30% exploring starts), how well two recurrent policies compose depends on their training seed (the basis table below), and a basis policy that is not acting follows the executed action. The new policies' Car-SD task is the SPEC's (9 actions, reward of SPEC 3.2), on which a TRPO MLP with 4,000-step batches can learn without the basis policies.\n\n\
| noise | method | iterations | return (final policy) | success | converged at iteration | batch return, iterations 41-50 | batch return, last 10 iterations |\n|---|---|---|---|---|---|---|---|"
    );
    struct Row {
        final_return: Estimate,
        success: Estimate,
        converged: Estimate,
        at_50: Estimate,
        last_10: Estimate,
    }
    let mut rows: Vec<Vec<Row>> = Vec::new();
    let mut plots = Vec::new();
    for &pct in &levels {
        let mut curves = Vec::new();
        let mut level_rows = Vec::new();
        for (method, label) in NOISE_METHODS {
            let runs = runs_of(pct, method).unwrap_or_default();
            let e = |f: &dyn Fn(&RunResult) -> f64| {
                Estimate::of(&runs.iter().map(f).collect::<Vec<_>>())
            };
            let row = Row {
                final_return: e(&RunResult::final_return),
                success: e(&RunResult::final_success),
                converged: e(&|r| r.converged_at().unwrap_or(f64::NAN)),
                at_50: e(&|r| r.batch_return_over(41, 50)),
                last_10: e(&RunResult::final_level),
            };
            let iterations = runs.iter().map(|r| r.progress.len()).max().unwrap_or(0);
            let _ = writeln!(
                md,
                "| {pct}% | {label} | {iterations} | {} | {:.1}% | {} | {} | {} |",
                row.final_return.show(),
                100.0 * row.success.mean,
                row.converged.show(),
                row.at_50.show(),
                row.last_10.show()
            );
            tables.insert(
                format!("noise {pct}% {method}"),
                json!({
                    "final_return": row.final_return, "success": row.success,
                    "converged_at": row.converged, "batch_return_41_50": row.at_50,
                    "batch_return_last_10": row.last_10,
                }),
            );
            curves.push(seed_curve(label, runs, 1));
            level_rows.push(row);
        }
        let file = format!("noise_{pct:02}.svg");
        write_atomically(
            &out.join(&file),
            comparison_curves(
                &format!("Car-SD, sensing noise {pct}% of each half-range"),
                "TRPO iteration (batch of 4,000 steps)",
                "average return per episode (undiscounted)",
                &curves,
                &[],
            )
            .as_bytes(),
        )?;
        plots.push(format!("![noise {pct}%]({file})\n"));
        rows.push(level_rows);
    }
    md.push('\n');
    md.push_str(&plots.join("\n"));
    // What the meta-policies had to work with: the GRU basis policies of each level.
    md.push_str("\nThe basis policies of each level, over 200 seeded episodes (SPEC 3.2's conditions: each >= 90% on its own map, < 40% alone on the split task, >= 90% composed region by region):\n\n| noise | D1 policy: own map / split task | D2 policy: own map / split task | region-matched composition | conditions |\n|---|---|---|---|---|\n");
    for &pct in &levels {
        let Some(b) = runs_of(pct, "meta-gru")
            .and_then(|runs| runs.first())
            .and_then(|r| r.basis.as_ref())
        else {
            continue;
        };
        let rate = |v: &Value| {
            v["success_rate"]
                .as_f64()
                .map_or("—".into(), |x| format!("{:.1}%", 100.0 * x))
        };
        let policy = |k: usize| {
            let p = &b["policies"][k];
            format!("{} / {}", rate(&p["own_map"]), rate(&p["mixed_task"]))
        };
        let holds = b["criteria"]
            .as_array()
            .is_some_and(|c| c.iter().all(|c| c["holds"].as_bool() == Some(true)));
        let _ = writeln!(
            md,
            "| {pct}% | {} | {} | {} | {} |",
            policy(0),
            policy(1),
            rate(&b["region_matched_composition"]),
            if holds { "hold" } else { "**do not all hold**" }
        );
    }
    md.push('\n');
    let (meta_gru, meta_mlp, new_gru, new_mlp) = (0, 1, 2, 3);
    let show_levels = |f: &dyn Fn(&[Row]) -> String| {
        levels
            .iter()
            .zip(&rows)
            .map(|(pct, r)| format!("{pct}%: {}", f(r)))
            .collect::<Vec<_>>()
            .join("; ")
    };

    // 1. The meta-policy converges in ~50 iterations, to a policy that succeeds.
    let fast = rows.iter().all(|r| {
        [meta_gru, meta_mlp]
            .iter()
            .all(|&m| r[m].converged.mean <= 75.0 && r[m].success.mean >= 0.9)
    });
    verdicts.push(Verdict {
        claim: "Sensing noise: the meta-policy (GRU and MLP) converges in ~50 iterations (converged at <= 75, final success >= 90%) at every magnitude".into(),
        holds: Some(fast),
        measured: show_levels(&|r| {
            format!(
                "GRU at {:.0} ({:.0}%), MLP at {:.0} ({:.0}%)",
                r[meta_gru].converged.mean,
                100.0 * r[meta_gru].success.mean,
                r[meta_mlp].converged.mean,
                100.0 * r[meta_mlp].success.mean
            )
        }),
    });
    // 2. After 4x the iterations the new policy is still below the meta-policy at 50.
    let behind = rows.iter().all(|r| {
        let meta_at_50 = r[meta_gru].at_50.mean.min(r[meta_mlp].at_50.mean);
        r[new_gru].last_10.mean < meta_at_50 && r[new_mlp].last_10.mean < meta_at_50
    });
    verdicts.push(Verdict {
        claim: "Sensing noise: the new policy (GRU and MLP) after 200 iterations is still below the meta-policy after 50 (batch return of its last 10 iterations < the meta-policies' over iterations 41-50)".into(),
        holds: Some(behind),
        measured: show_levels(&|r| {
            format!(
                "new {:.1} / {:.1} vs meta {:.1} / {:.1} (GRU / MLP)",
                r[new_gru].last_10.mean,
                r[new_mlp].last_10.mean,
                r[meta_gru].at_50.mean,
                r[meta_mlp].at_50.mean
            )
        }),
    });
    // 3. The paper's surprise: the memory-less meta-policy converges faster.
    let mlp_faster = rows
        .iter()
        .all(|r| r[meta_mlp].converged.mean < r[meta_gru].converged.mean);
    verdicts.push(Verdict {
        claim: "Sensing noise: a memory-less (MLP) meta-policy converges faster than a GRU one at every magnitude".into(),
        holds: Some(mlp_faster),
        measured: show_levels(&|r| {
            format!(
                "MLP at {:.0} vs GRU at {:.0}",
                r[meta_mlp].converged.mean, r[meta_gru].converged.mean
            )
        }),
    });
    // 4 and 5: what grows with the noise, from the smallest magnitude to the largest.
    let (low, high) = (&rows[0], &rows[rows.len() - 1]);
    let gru_gain = |r: &[Row]| r[new_gru].final_return.mean - r[new_mlp].final_return.mean;
    verdicts.push(Verdict {
        claim: "Sensing noise: a history-dependent (GRU) new policy gains on a memory-less one as the noise grows (its return lead is larger, and positive, at the largest magnitude)".into(),
        holds: (levels.len() > 1).then(|| gru_gain(high) > gru_gain(low) && gru_gain(high) > 0.0),
        measured: show_levels(&|r| format!("GRU - MLP return {:+.1}", gru_gain(r))),
    });
    let meta_lead = |r: &[Row]| {
        r[meta_gru]
            .final_return
            .mean
            .max(r[meta_mlp].final_return.mean)
            - r[new_gru]
                .final_return
                .mean
                .max(r[new_mlp].final_return.mean)
    };
    verdicts.push(Verdict {
        claim: "Sensing noise: the meta-policy's lead over the new policy grows with the noise (best meta minus best new return: larger at the largest magnitude than at the smallest, and positive there)".into(),
        holds: (levels.len() > 1).then(|| meta_lead(high) > meta_lead(low) && meta_lead(high) > 0.0),
        measured: show_levels(&|r| format!("lead {:+.1}", meta_lead(r))),
    });
    Ok(())
}

fn shaping_section(
    md: &mut String,
    verdicts: &mut Vec<Verdict>,
    tables: &mut serde_json::Map<String, Value>,
    results: &[(String, Vec<RunResult>)],
) {
    let kinds = ["constant", "linear", "quadratic"];
    let rows: Vec<(&str, &[RunResult], &[RunResult])> = kinds
        .iter()
        .filter_map(|k| {
            Some((
                *k,
                find(results, &format!("car-sd-shaping-{k}-meta"))?,
                find(results, &format!("car-sd-shaping-{k}-new"))?,
            ))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "## Car-SD: reward shaping\n\nThe same iterations for both; the meta-policy composes the basis policies of the linear-cost runs.\n\n| per-step cost | meta-policy return | new policy return | meta-policy success | new policy success |\n|---|---|---|---|---|"
    );
    let mut all = true;
    let mut measured = Vec::new();
    for (kind, meta, new) in rows {
        let e = |runs: &[RunResult], f: fn(&RunResult) -> f64| {
            Estimate::of(&runs.iter().map(f).collect::<Vec<_>>())
        };
        let (mr, nr) = (
            e(meta, RunResult::final_return),
            e(new, RunResult::final_return),
        );
        let (ms, ns) = (
            e(meta, RunResult::final_success),
            e(new, RunResult::final_success),
        );
        let _ = writeln!(
            md,
            "| {kind} | {} | {} | {:.1}% | {:.1}% |",
            mr.show(),
            nr.show(),
            100.0 * ms.mean,
            100.0 * ns.mean
        );
        all &= ms.mean > ns.mean && mr.mean > nr.mean;
        measured.push(format!(
            "{kind}: {:.1}% vs {:.1}%",
            100.0 * ms.mean,
            100.0 * ns.mean
        ));
        tables.insert(
            format!("shaping {kind}"),
            json!({ "meta_return": mr, "new_return": nr, "meta_success": ms, "new_success": ns }),
        );
    }
    md.push('\n');
    verdicts.push(Verdict {
        claim: "Car-SD reward shaping: under every per-step cost the meta-policy beats the new policy trained as long (return and success)".into(),
        holds: Some(all),
        measured: format!("success rates, meta vs new: {}", measured.join("; ")),
    });
}

/// UCB1 best-in-set with 3 distractors (from the Car-Barrier runs' baselines).
fn ucb_section(md: &mut String, verdicts: &mut Vec<Verdict>, runs: &[RunResult]) {
    let settled: Vec<(f64, i64)> = runs
        .iter()
        .filter_map(|r| {
            let u = &r.summary["baselines"]["ucb"];
            Some((u["steps_to_settle"].as_f64()?, u["settled_on"].as_i64()?))
        })
        .collect();
    if settled.is_empty() {
        return;
    }
    let steps = Estimate::of(&settled.iter().map(|s| s.0).collect::<Vec<_>>());
    let correct = settled.iter().filter(|s| s.1 == 0).count();
    let _ = writeln!(
        md,
        "## UCB1 best-in-set with 3 distractors (Car-Barrier)\n\nEach episode one policy acts throughout, chosen by UCB1; *settled* is the env steps before the first episode from which UCB1 plays the policy with the best mean return in >= 90% of the remaining episodes. It settled on the viable policy in {correct} of {} seeds, after {} env steps.\n",
        settled.len(),
        steps.show()
    );
    verdicts.push(Verdict {
        claim: "UCB1 best-in-set with 3 distractors applies the correct policy within ~4000 steps (<= 5000)".into(),
        holds: Some(correct == settled.len() && steps.mean <= 5000.0),
        measured: format!(
            "settled on the viable policy in {correct}/{} seeds after {:.0} steps on average",
            settled.len(),
            steps.mean
        ),
    });
}
