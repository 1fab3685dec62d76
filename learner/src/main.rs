//! `learner`: trains the basis policies and meta-policies of an experiment.
//!
//! - `learner --config FILE [--seed N] [--set KEY=VALUE]... [--run-dir DIR]
//!   [--resume | --resume-if-present] [--overwrite] [--check]`: the whole experiment
//!   (basis policies from the cache or trained, TRPO with embedded local workers, the
//!   run directory); `--check` prints the resolved config and runs nothing.
//! - `learner train-basis --config FILE --out DIR`: only the basis policies.
//! - `learner eval --run DIR [--episodes N] [--seed S] [--checkpoint] [--map FILE]`: a
//!   run's policy on seeded episodes.
//! - `learner report --config SUITE [--quick] [--out DIR]`: the paper's experiments
//!   over several seeds, and a report.
//!
//! SIGINT or SIGTERM during a run writes a checkpoint and exits 75; the same command
//! continues the run from it.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use metapolicy_common::config::Overrides;
use metapolicy_learner::error::Context;
use metapolicy_learner::experiment::Experiment;
use metapolicy_learner::report::ReportOptions;
use metapolicy_learner::run::{Resume, RunOptions};
use metapolicy_learner::stop::Stop;
use metapolicy_learner::{Error, basis, report, run};

#[derive(Parser)]
#[command(
    name = "learner",
    version = metapolicy_proto::VERSION,
    about = "Learns meta-policies that compose basis policies"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The experiment config (TOML) to run.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue the run from its last checkpoint (an error without one). Without
    /// this flag or --overwrite, a run of the same config in the run directory is
    /// continued from its checkpoint all the same.
    #[arg(long, conflicts_with = "resume_if_present")]
    resume: bool,
    /// Continue from the last checkpoint if there is one, else start; an error where
    /// the directory holds a run of another config.
    #[arg(long)]
    resume_if_present: bool,
    /// Serve remote workers on this address (overrides `[service] listen`).
    #[arg(long)]
    listen: Option<String>,
    #[command(flatten)]
    overrides: OverrideArgs,
    /// The run directory (overrides `[run] dir`; relative to the current directory).
    #[arg(long, value_name = "DIR")]
    run_dir: Option<PathBuf>,
    /// Start afresh, discarding the run the directory holds (of this config or
    /// another).
    #[arg(long, conflicts_with_all = ["resume", "resume_if_present"])]
    overwrite: bool,
    /// Check the config, print it resolved (every default and override written out)
    /// and say where the run would write; run nothing.
    #[arg(long)]
    check: bool,
}

/// Changes to the config from the command line, typed and checked like the file.
#[derive(clap::Args)]
struct OverrideArgs {
    /// The run's seed (overrides `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Set a config value: a dotted key and a TOML value (`train.iterations=10`,
    /// `trpo.step_size=0.01`, `domain.kind=car-sd`); repeatable, applied in order.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = Overrides::parse_set)]
    set: Vec<(String, toml::Value)>,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's experiments over several seeds and write a report with the
    /// paper's numbers next to ours and a verdict for each claim.
    Report {
        /// The suite (e.g. configs/paper/all.toml).
        #[arg(long, required_unless_present = "verify")]
        config: Option<PathBuf>,
        /// Recompute every verdict of DIR/report.json from the file alone (each
        /// part's test, the values it cites from the runs, Holm, the seeds needed)
        /// and exit non-zero naming each claim that differs; run nothing.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "quick", "check", "shard", "merge"])]
        verify: Option<PathBuf>,
        /// Fewer seeds and iterations (what CI runs).
        #[arg(long)]
        quick: bool,
        /// Where the report and its runs go.
        #[arg(long, default_value = "runs/report")]
        out: PathBuf,
        /// Runs at once (default: one per core).
        #[arg(long)]
        jobs: Option<usize>,
        /// Also serve remote workers on this address: one port for every run going
        /// (each new worker goes to the run with the fewest; workers reconnect from
        /// one run to the next by themselves).
        #[arg(long)]
        listen: Option<String>,
        /// Set a value in every experiment's config (a dotted key and a TOML value;
        /// repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = Overrides::parse_set)]
        set: Vec<(String, toml::Value)>,
        /// Check the suite and every experiment's config and print the runs it would
        /// make and reuse; run nothing.
        #[arg(long)]
        check: bool,
        /// Make only share K of N of the runs (balanced by expected cost, the same
        /// split on every machine) and write no report; then `--merge`. Stopped by a
        /// signal before the shard is done, it exits 75 (run it again to continue).
        #[arg(long, value_name = "K/N", value_parser = report::shard::Shard::parse, conflicts_with = "merge")]
        shard: Option<report::shard::Shard>,
        /// Write the report from the runs of these shards' --out directories
        /// (copied into --out; a run no shard finished is an error naming it).
        #[arg(long, value_name = "DIR", num_args = 1..)]
        merge: Vec<PathBuf>,
    },
    /// Evaluate a run's policy on seeded episodes (by default the run's seed and its
    /// `train.evaluation_episodes`: the run's own final evaluation).
    Eval {
        /// The run directory.
        #[arg(long)]
        run: PathBuf,
        /// Episodes (default: the run's `train.evaluation_episodes`).
        #[arg(long)]
        episodes: Option<usize>,
        /// Seed of the episodes (default: the run's).
        #[arg(long)]
        seed: Option<u64>,
        /// The last checkpoint's policy instead of policy.json.
        #[arg(long)]
        checkpoint: bool,
        /// Draw the switching map of the first 100 episodes into this file: SVG, or PNG
        /// when its name ends in .png.
        #[arg(long, value_name = "FILE")]
        map: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Train the basis policies of an experiment; writes policy files and summary.json.
    TrainBasis {
        /// The experiment config (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Directory for the policy files and the summary.
        #[arg(long)]
        out: PathBuf,
    },
}

/// The exit code of a stop by a signal before the run, report or shard was
/// finished (sysexits' EX_TEMPFAIL).
const STOPPED_UNFINISHED: u8 = 75;

fn main() -> ExitCode {
    metapolicy_common::allocator::keep_large_blocks_on_heap();
    metapolicy_proto::environment::install();
    init_tracing();
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // A stop before the work is done must not read as success, to a script or a
        // supervisor (a Kubernetes Job, a restart policy): 75, EX_TEMPFAIL, "start
        // me again", and the same command continues where it stopped.
        Err(e) if e.is_requested_stop() => {
            eprintln!("{e}");
            ExitCode::from(STOPPED_UNFINISHED)
        }
        Err(e) => {
            eprintln!("error: {:#}", anyhow::Error::from(e));
            ExitCode::FAILURE
        }
    }
}

/// Resolves the command line (configs loaded, checked, every path absolute) and runs
/// the command.
/// `learner report --verify DIR`: what it checked, or an error naming every claim
/// that differs.
fn verify_report(dir: &std::path::Path) -> Result<(), Error> {
    let found = report::verify::verify(dir)?;
    if found.differences.is_empty() {
        println!(
            "{}: {} claims, {} parts and {} table cells recomputed; every verdict, test and cited value agrees",
            dir.join("report.json").display(),
            found.claims,
            found.parts,
            found.cells
        );
        return Ok(());
    }
    Err(Error::invalid(
        dir.join("report.json").display().to_string(),
        format!(
            "{} difference(s) in {} claims:\n  {}",
            found.differences.len(),
            found.claims,
            found.differences.join("\n  ")
        ),
    ))
}

fn dispatch(cli: Cli) -> Result<(), Error> {
    match (cli.command, cli.config) {
        (
            Some(Command::Eval {
                run,
                episodes,
                seed,
                checkpoint,
                map,
                json,
            }),
            _,
        ) => {
            let request = metapolicy_learner::eval::EvalRequest {
                run_dir: absolute(&run)?,
                episodes,
                seed,
                checkpoint,
                map: map.as_deref().map(absolute).transpose()?,
            };
            let result = metapolicy_learner::eval::run(&request, &Stop::on_signals())?;
            if json {
                let text = serde_json::to_string_pretty(&result)
                    .map_err(|e| Error::parse("encoding the evaluation", e))?;
                println!("{text}");
            } else {
                println!("{}", result.show());
            }
            Ok(())
        }
        (Some(Command::TrainBasis { config, out }), _) => {
            let experiment = Experiment::load(&config)?;
            let out = absolute(&out)?;
            basis::train::run(&experiment, &out, &Stop::on_signals())
                .context(|| config.display().to_string())
        }
        (
            Some(Command::Report {
                config,
                quick,
                out,
                jobs,
                listen,
                set,
                check,
                shard,
                merge,
                verify,
            }),
            _,
        ) => {
            if let Some(dir) = verify {
                return verify_report(&absolute(&dir)?);
            }
            let config = config.ok_or_else(|| {
                Error::invalid("learner report", "--config is required (or --verify DIR)")
            })?;
            let stop = Stop::on_signals();
            let jobs = jobs.unwrap_or_else(metapolicy_common::evaluation::available_threads);
            let options = ReportOptions {
                quick,
                jobs,
                listen,
                overrides: Overrides {
                    set,
                    ..Overrides::default()
                },
                check,
                shard,
                merge: merge
                    .iter()
                    .map(|d| absolute(d))
                    .collect::<std::result::Result<_, _>>()?,
            };
            report::run(&absolute(&config)?, &options, &absolute(&out)?, &stop)
        }
        (None, Some(config)) => {
            let stop = Stop::on_signals();
            let overrides = Overrides {
                seed: cli.overrides.seed,
                set: cli.overrides.set,
                run_dir: cli.run_dir,
            };
            let experiment =
                Experiment::load_with(&config, &overrides)?.listening_on(cli.listen)?;
            let resume = match (cli.resume, cli.resume_if_present, cli.overwrite) {
                (true, _, _) => Resume::Yes,
                (false, true, _) => Resume::IfPresent,
                (false, false, true) => Resume::No,
                (false, false, false) => run::unless_told(&experiment.run_dir, &experiment.config),
            };
            // Before any basis policy is made or any file written.
            metapolicy_learner::service::check_exposure(&experiment.config)?;
            if cli.check {
                let resuming = run::resumes(&experiment.run_dir, resume);
                return check(&experiment, resuming, cli.overwrite);
            }
            // Basis policies first (made and cached on a miss), then the run.
            let basis = basis::obtain(&experiment, &stop)?;
            if stop.requested() {
                // A signal while the basis policies were made: nothing of the run
                // exists yet, and nothing is written for it.
                return Err(Error::Stopped {
                    what: "the run started (the basis policies made so far are cached)".into(),
                });
            }
            run::run(
                &experiment,
                &basis,
                &RunOptions {
                    resume,
                    overwrite: cli.overwrite,
                    stop,
                    label: None,
                    shared_port: None,
                },
            )
            .and_then(|summary| match summary.evaluation {
                Some(_) => Ok(()),
                None => Err(Error::Stopped {
                    what: format!(
                        "the run finished, at iteration {} of {}: the same command \
                         continues it from its checkpoint (--overwrite starts it again)",
                        summary.iterations, experiment.config.train.iterations
                    ),
                }),
            })
        }
        (None, None) => Err(Error::invalid(
            "nothing to do",
            "give --config FILE (or a subcommand; see --help)",
        )),
    }
}

/// `--check`: the resolved config on stdout, and whether the run could start.
fn check(experiment: &Experiment, resuming: bool, overwrite: bool) -> Result<(), Error> {
    run::check_run_directory(&experiment.run_dir, &experiment.config, resuming, overwrite)?;
    println!(
        "# {}: the config is valid; the run would write {}\n{}",
        experiment
            .source
            .as_ref()
            .map_or_else(|| experiment.name.clone(), |p| p.display().to_string()),
        experiment.run_dir.display(),
        experiment.config.to_toml()
    );
    Ok(())
}

/// `path` against the current directory.
fn absolute(path: &std::path::Path) -> Result<PathBuf, Error> {
    std::path::absolute(path).map_err(|e| Error::io(format!("resolving {}", path.display()), e))
}

fn init_tracing() {
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    metapolicy_learner::terminal::init();
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(metapolicy_learner::terminal::LogWriter)
        // Colours only on a terminal: logs in files and containers stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}
