//! A run: one experiment trained to the end in one process (or several, resumed).
//!
//! 1. Write the resolved config into the run directory.
//! 2. Build the simulation over the basis policies; start the rollout service (if
//!    configured); make the local workers and the compute pool they share with the
//!    update.
//! 3. Train ([`training`]): per iteration a batch, GAE, a TRPO step, a progress row
//!    ([`progress`]), a checkpoint every N iterations ([`checkpoint`]).
//! 4. At the end: evaluate the final policy and the composition baselines
//!    ([`evaluation`]), draw the figures ([`figures`]), write `policy.json` and
//!    `summary.json` ([`summary`]).
//!
//! A resumed run continues from its checkpoint with the results of an uninterrupted
//! one.

pub mod bandit_init;
pub mod checkpoint;
pub mod evaluation;
pub mod figures;
pub mod fine_tune;
mod guard;
pub mod progress;
pub mod summary;
pub mod tensorboard;
pub mod training;
mod workers;

pub use guard::{check_run_directory, resumes, unless_told};

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use metapolicy_common::config::{ExperimentConfig, InitKind, PolicyKind};
use metapolicy_common::files::write_atomically;
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::policies::network::NetworkParameters;
use metapolicy_common::seed::{self, stream};
use metapolicy_common::simulation::Simulation;
use tracing::info;

use self::bandit_init::BanditFile;
use self::checkpoint::{Checkpoint, CheckpointFile, RunShape};
use self::progress::ProgressFile;
use self::summary::{RunSummary, SummaryFile};
use self::training::{LoopFiles, Sampler};
use self::workers::LocalWorkers;
use crate::compute_pool::ComputePool;
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::linear_baseline::LinearFeatureBaseline;
use crate::metrics::{RunMetrics, RunningMetricsServer};
use crate::scheduler::EpisodeScheduler;
use crate::service::{self, Goodbye};
use crate::stop::Stop;

/// Why `dir` (and its `checkpoints/`) could not be made, said plainly where a file
/// stands in the way ("File exists" said nothing of which).
fn creating_run_directory(dir: &Path, e: std::io::Error) -> Error {
    let in_the_way = [dir.to_path_buf(), dir.join("checkpoints")]
        .into_iter()
        .find(|p| p.symlink_metadata().is_ok_and(|m| !m.is_dir()) && !p.is_dir());
    match in_the_way {
        Some(p) => Error::File {
            path: p,
            message: "is not a directory, and the run needs one there (remove it, or give \
                      this run another --run-dir)"
                .into(),
        },
        None => Error::io(format!("creating run directory {}", dir.display()), e),
    }
}

/// Whether a run starts afresh or continues from its checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resume {
    /// Start from iteration 0 (overwriting progress.csv).
    No,
    /// Continue from the checkpoint; an error without one.
    Yes,
    /// Continue when there is a checkpoint, else start (for restarted containers).
    IfPresent,
}

/// The basis policies a meta-policy run composes, in the order its choices index
/// them (none for a new policy), and how they measured when this system made them.
#[derive(Clone, Debug, Default)]
pub struct BasisPolicies {
    pub files: Vec<PolicyFile>,
    /// Their `summary.json` (copied into the run directory).
    pub summary: Option<PathBuf>,
}

impl BasisPolicies {
    pub fn names(&self) -> Vec<String> {
        self.files.iter().map(|f| f.name.clone()).collect()
    }
}

/// How a run is carried out (what is not the experiment itself).
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub resume: Resume,
    /// Start afresh even in a directory that holds a run of another config.
    pub overwrite: bool,
    pub stop: Stop,
    /// What its progress bar calls it; `<experiment> seed <seed>` when `None`.
    pub label: Option<String>,
    /// Take remote workers on this port, shared with the report's other runs, instead
    /// of a port of the run's own.
    pub shared_port: Option<std::sync::Arc<service::SharedPort>>,
}

/// Runs (or continues) `experiment` over the basis policies `basis`.
pub fn run(
    experiment: &Experiment,
    basis: &BasisPolicies,
    options: &RunOptions,
) -> Result<RunSummary> {
    run_from(experiment, basis, options, None)
}

/// [`run`], a fine-tuning's starting with the `distilled` network when it does not
/// resume.
fn run_from(
    experiment: &Experiment,
    basis: &BasisPolicies,
    options: &RunOptions,
    distilled: Option<&fine_tune::Distilled>,
) -> Result<RunSummary> {
    let cfg = &experiment.config;
    let dir = experiment.run_dir.as_path();
    let resuming = resumes(dir, options.resume);
    if cfg.train.init == InitKind::Distilled && distilled.is_none() && !resuming {
        // Refused before anything in the directory is touched.
        return Err(Error::invalid(
            "train.init",
            "\"distilled\" starts from the network fine-tuning distils from a meta-policy; \
             run the meta-policy's config with [train.fine_tune] instead (or --resume this one)",
        ));
    }
    guard::check_run_directory(dir, cfg, resuming, options.overwrite)?;
    // Built (and its footprint checked) before the directory is touched: a run that
    // cannot be made leaves nothing behind.
    let simulation = Simulation::new(cfg, &basis.files)?;
    std::fs::create_dir_all(dir.join("checkpoints")).map_err(|e| creating_run_directory(dir, e))?;
    // Held until the run returns: nothing below writes while another learner does.
    let _lock = guard::RunLock::take(dir)?;
    // An earlier run's summary would mark this one finished (to a report, a merge)
    // before it is: it goes before the new config comes.
    remove_if_present(SummaryFile::in_dir(dir).path())?;
    write_atomically(&dir.join("config.toml"), cfg.to_toml().as_bytes())?;
    // viskit's params.json: it groups and filters runs by these hyper-parameters.
    let mut params =
        serde_json::to_value(cfg).map_err(|e| Error::parse("encoding params.json", e))?;
    params["exp_name"] = serde_json::Value::String(experiment.name.clone());
    write_atomically(
        &dir.join("params.json"),
        serde_json::to_string_pretty(&params)
            .map_err(|e| Error::parse("encoding params.json", e))?
            .as_bytes(),
    )?;
    // The run keeps how its basis policies measured (own map, split task,
    // region-matched composition), for the report and for whoever reads it.
    if let Some(summary) = basis.summary.as_ref().filter(|s| s.exists()) {
        std::fs::copy(summary, dir.join("basis_summary.json"))
            .map_err(|e| Error::io(format!("copying {}", summary.display()), e))?;
    }
    let basis_names = basis.names();

    let checkpoint = CheckpointFile::in_dir(dir);
    let progress = ProgressFile::in_dir(dir);
    let mut state = if resuming {
        let rows = progress.read_leading()?;
        let shape = RunShape::of(cfg, &simulation);
        let c = checkpoint.load(shape, &rows)?;
        if let Some(hash) = c.progress_hash
            && progress.prefix_hash(c.iteration)? != hash
        {
            return Err(Error::File {
                path: dir.join("progress.csv"),
                message: format!(
                    "its first {} rows are not those the checkpoint recorded (changed or damaged)",
                    c.iteration
                ),
            });
        }
        progress.truncate(c.iteration)?;
        if c.iteration < cfg.train.iterations {
            // Only a finished run has a policy.json (an older release's stop left one).
            remove_if_present(&dir.join("policy.json"))?;
        }
        // Said at warning level: the command did not start afresh, as it may have
        // been meant to.
        tracing::warn!(
            iteration = c.iteration,
            of = cfg.train.iterations,
            dir = %dir.display(),
            "resuming the run from its checkpoint (--overwrite starts it again)"
        );
        c
    } else {
        // An earlier run's policy is not this run's.
        remove_if_present(&dir.join("policy.json"))?;
        progress.create()?;
        let (params, env_steps) =
            initial_parameters(cfg, &simulation, &basis_names, dir, distilled)?;
        Checkpoint {
            iteration: 0,
            params,
            baseline: LinearFeatureBaseline::default(),
            env_steps,
            elapsed_seconds: 0.0,
            rollout_seconds: 0.0,
            update_seconds: 0.0,
            progress_hash: None,
            checksum: None,
        }
    };

    let scheduler =
        EpisodeScheduler::new(Duration::from_secs_f64(cfg.service.episode_timeout_seconds));
    let metrics = Arc::new(RunMetrics::new(
        &experiment.name,
        cfg.seed,
        cfg.train.iterations,
        cfg.train.local_workers,
        scheduler.clone(),
    ));
    metrics.start_at(state.iteration, state.env_steps, state.update_seconds);
    // Up before the rollout service, so a scrape sees the run wait for its workers.
    let metrics_server = match &cfg.service.metrics_listen {
        Some(addr) => Some(RunningMetricsServer::spawn(
            addr.parse().map_err(|_| {
                Error::invalid(
                    "service.metrics_listen",
                    format!("`{addr}` is not an address"),
                )
            })?,
            metrics.clone(),
        )?),
        None => None,
    };
    let server = service::start(
        cfg,
        &scheduler,
        &simulation,
        &basis.files,
        &metrics.workers_connected(),
        match &options.shared_port {
            Some(port) => service::Serve::Shared(port),
            None => service::Serve::OwnAddress,
        },
        &options.stop,
    )?;
    let local_workers = LocalWorkers::new(cfg.train.local_workers, &simulation);
    let update_threads = cfg
        .train
        .update_threads
        .unwrap_or_else(metapolicy_common::evaluation::available_threads);
    let pool =
        match ComputePool::with_width(update_threads.max(local_workers.count()), update_threads) {
            Ok(p) => p,
            Err(e) => {
                scheduler.close();
                if let Some(server) = server {
                    server.stop(Goodbye {
                        reason: "the learner stopped on an error".into(),
                        finished: false,
                    });
                }
                return Err(Error::io("spawning the compute threads", e));
            }
        };
    let title = format!("{} (seed {})", experiment.name, cfg.seed);
    let snapshot = |iteration: usize, params: &[f64]| -> Result<()> {
        if cfg.train.policy != PolicyKind::Meta {
            return Ok(());
        }
        let (_, map) = evaluation::evaluate_policy(cfg, &simulation, params, &pool)?;
        figures::write_snapshot(cfg, dir, &title, iteration, &map, &basis_names)
    };
    let label = options
        .label
        .clone()
        .unwrap_or_else(|| format!("{} seed {}", experiment.name, cfg.seed));
    let files = LoopFiles {
        progress: &progress,
        checkpoint: &checkpoint,
        snapshot: &snapshot,
        label: &label,
        metrics: &metrics,
        resumed: resuming,
    };
    let sampler = Sampler {
        scheduler: &scheduler,
        local_workers: &local_workers,
    };
    let result = training::train(
        cfg,
        &sampler,
        &pool,
        simulation.network(),
        &mut state,
        &files,
        &options.stop,
    );
    scheduler.close();
    let finished = result.is_ok() && state.iteration == cfg.train.iterations;
    // A finished run tells its workers so only once its files are written (workers
    // with --once exit then, and a compose `up --exit-code-from learner` stops the
    // learner with them); a stopped or failed one tells them now.
    let mut server = server;
    if !finished && let Some(server) = server.take() {
        let reason = match &result {
            Ok(_) => "the learner was stopped (run again, it continues from its checkpoint)",
            Err(_) => "the learner stopped on an error",
        };
        server.stop(Goodbye {
            reason: reason.into(),
            finished: false,
        });
    }
    let totals = result?;

    // From the whole progress.csv: a resumed run reports the same as an
    // uninterrupted one.
    let rows = progress.read()?;
    let last = rows.last();
    let mut summary = RunSummary {
        iterations: state.iteration,
        final_average_return: last.map_or(f64::NAN, |r| r.average_return),
        final_success_rate: last.map_or(0.0, |r| r.success_rate),
        first_iteration_at_90_percent_success: rows
            .iter()
            .find(|r| r.success_rate >= 0.9)
            .map(|r| r.iteration),
        env_steps: state.env_steps,
        seconds: totals.seconds,
        rollout_seconds: totals.rollout_seconds,
        update_seconds: totals.update_seconds,
        evaluation: None,
        baselines: None,
        bandit: None,
        fine_tune: None,
    };
    // Drawn once policy.json is saved: a figure that fails to render does not cost
    // the run its policy.
    let mut final_map = None;
    if finished {
        let (e, map) = evaluation::evaluate_policy(cfg, &simulation, &state.params, &pool)?;
        summary.evaluation = Some(e);
        summary.baselines = evaluation::baselines(cfg, &simulation, &basis_names, &pool)?;
        final_map = Some(map);
    }

    // Only a finished run has a policy.json (a stopped one's state is its
    // checkpoint, `eval --checkpoint` reads it): a large network's takes a second or
    // more to write, which a stop does not wait for.
    if finished {
        let architecture = simulation.architecture();
        let final_file = PolicyFile {
            metadata: serde_json::json!({
                "config": experiment
                    .source
                    .as_ref()
                    .map_or_else(|| dir.join("config.toml"), Clone::clone)
                    .display()
                    .to_string(),
                "iterations": state.iteration,
                "seed": cfg.seed,
            }),
            ..PolicyFile::new(
                "final",
                architecture.obs_dim(),
                architecture.action_space(),
                PolicyParameters::Trpo(NetworkParameters {
                    architecture: architecture.clone(),
                    input_scaling: simulation.input_scaling().cloned(),
                    parameters: state.params.clone(),
                }),
            )
        };
        final_file.save(&dir.join("policy.json"))?;
    }
    // What the bandit did, from bandit.json; a file gone missing costs the summary
    // that record, not the run.
    if cfg.train.init == InitKind::Bandit {
        summary.bandit = match BanditFile::in_dir(dir).read() {
            Ok(start) => Some(start),
            Err(e) => {
                tracing::warn!("the run's bandit start is not in its summary: {e}");
                None
            }
        };
    }
    // The figures before summary.json, the mark of a finished run: a run whose
    // figures failed is not reused without them (policy.json is kept either way).
    if let Some(map) = &final_map {
        figures::write_final(cfg, dir, &title, map, &basis_names)?;
    }
    // Fine-tuning after the meta-policy's files, on a service of its own (remote
    // workers reconnect to it), and summary.json only once it is finished: a run is
    // reused by the report only whole.
    let mut metrics_server = metrics_server;
    if finished && cfg.train.fine_tune.is_some() {
        if let Some(server) = server.take() {
            server.stop(Goodbye {
                reason: "the meta-policy is trained; its fine-tuning follows".into(),
                finished: false,
            });
        }
        if let Some(m) = metrics_server.take() {
            m.stop();
        }
        // The student's run makes threads of its own (the sampler only borrowed
        // the workers, and is done).
        drop(local_workers);
        drop(pool);
        match fine_tune::run(experiment, &simulation, &state.params, options)? {
            Some(tuned) if tuned.run.evaluation.is_some() => summary.fine_tune = Some(tuned),
            _ => {
                info!(run = %label, "stopped during fine-tuning");
                return Ok(RunSummary {
                    evaluation: None,
                    ..summary
                });
            }
        }
    }
    SummaryFile::in_dir(dir).write(&summary)?;
    // Both served until the run's files are written (on an error, dropped on the way
    // out, saying so).
    if let Some(server) = server {
        server.stop(Goodbye {
            reason: "the run is finished".into(),
            finished: true,
        });
    }
    if let Some(m) = metrics_server {
        m.stop();
    }
    match &summary.evaluation {
        Some(e) => info!(
            run = %label,
            success_rate = e.success_rate,
            average_return = e.average_return,
            episodes = e.episodes,
            dir = %dir.display(),
            "run finished; final policy evaluated"
        ),
        None => info!(run = %label, dir = %dir.display(), "run stopped"),
    }
    Ok(summary)
}

/// Removes the file at `path` if there is one.
fn remove_if_present(path: &std::path::Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            Err(Error::io(format!("removing {}", path.display()), e))
        }
        _ => Ok(()),
    }
}

/// A fresh run's first parameters and env steps: seeded, then (`train.init`) leaning
/// on the bandit's choice after its episodes, or the network fine-tuning distilled.
fn initial_parameters(
    cfg: &ExperimentConfig,
    simulation: &Simulation,
    basis_names: &[String],
    dir: &std::path::Path,
    distilled: Option<&fine_tune::Distilled>,
) -> Result<(Vec<f64>, u64)> {
    let mut params = simulation.architecture().initial_parameters(
        seed::derive(cfg.seed, &[stream::TRAINING]),
        cfg.train.initial_log_std,
    );
    match cfg.train.init {
        InitKind::Random => Ok((params, 0)),
        InitKind::Bandit => {
            let start = bandit_init::start(cfg, simulation, basis_names, &mut params)?;
            BanditFile::in_dir(dir).write(&start)?;
            Ok((params, start.env_steps))
        }
        InitKind::Distilled => match distilled {
            Some(d) if d.params.len() == params.len() => Ok((d.params.clone(), d.stats.env_steps)),
            Some(_) => Err(Error::invalid(
                "train.init",
                "the distilled network is not the shape of this run's",
            )),
            None => Err(Error::invalid(
                "train.init",
                "\"distilled\" starts from the network fine-tuning distils from a meta-policy",
            )),
        },
    }
}
