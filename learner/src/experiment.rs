//! `learner --config FILE`: a whole experiment in one process.
//!
//! 1. Resolve the config and the run directory; write `config.toml`.
//! 2. Load the basis policies from the cache (or train them) for a meta-policy.
//! 3. Start the local rollout workers on the episode scheduler.
//! 4. Per iteration: collect a batch (episodes by index, in index order), compute
//!    returns and GAE advantages with the linear baseline, refit the baseline, take a
//!    TRPO step, append a row to `progress.csv`, checkpoint every N iterations.
//! 5. Write the final policy file and `summary.json`.
//!
//! `--resume` continues from the run directory's checkpoint: the results are the same
//! as those of an uninterrupted run.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use common::config::{ExperimentConfig, PolicyKind, write_atomically};
use common::domains::{ActionSpace, Domain};
use common::networks::{EpisodeBatch, PolicyNetwork};
use common::policies::Policy;
use common::policies::file::{PolicyFile, PolicyParameters};
use common::policies::network::{Architecture, NetworkParameters};
use common::rollout::{Controller, Trajectory, episode_seed, rollout};
use common::seed::{self, stream};
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::advantages::{center_and_scale, discount_cumsum, gae};
use crate::baseline::LinearFeatureBaseline;
use crate::scheduler::EpisodeScheduler;
use crate::trpo;

/// rllab's progress columns, then ours.
pub const PROGRESS_COLUMNS: [&str; 16] = [
    "Iteration",
    "AverageReturn",
    "StdReturn",
    "MaxReturn",
    "MinReturn",
    "NumTrajs",
    "MeanKL",
    "Entropy",
    "LossBefore",
    "LossAfter",
    "ExplainedVariance",
    "SuccessRate",
    "EnvSteps",
    "Time",
    "ItrTime",
    "SamplesPerSecond",
];

/// Everything needed to continue a run exactly where it stopped.
#[derive(Serialize, Deserialize)]
struct Checkpoint {
    /// Iterations completed.
    iteration: usize,
    params: Vec<f64>,
    baseline: LinearFeatureBaseline,
    env_steps: u64,
    elapsed_seconds: f64,
}

/// The run directory: `[run] dir`, else `runs/<config stem>-seed<seed>`.
pub fn run_dir(cfg: &ExperimentConfig, config_path: &Path) -> PathBuf {
    cfg.run.dir.clone().unwrap_or_else(|| {
        let stem = config_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        PathBuf::from("runs").join(format!("{stem}-seed{}", cfg.seed))
    })
}

/// What a finished run reports.
#[derive(Serialize)]
pub struct RunSummary {
    pub iterations: usize,
    pub final_average_return: f64,
    pub final_success_rate: f64,
    /// First iteration whose batch reached the goal in >= 90% of episodes.
    pub first_iteration_at_90_percent_success: Option<usize>,
    pub env_steps: u64,
    pub seconds: f64,
    pub rollout_seconds: f64,
    pub update_seconds: f64,
    /// The final policy over `EVALUATION_EPISODES` fresh seeded episodes.
    pub evaluation: Option<common::evaluation::EvaluationSummary>,
    /// The fixed composition baselines on the same episodes (`[compare]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baselines: Option<crate::baselines::Baselines>,
}

/// Episodes of the final evaluation.
pub const EVALUATION_EPISODES: usize = 200;

/// Rollouts drawn on the switching map.
pub const MAP_ROLLOUTS: usize = 100;

/// The final policy, acting as it was trained (sampling), over fresh seeds; also
/// returns the first `MAP_ROLLOUTS` trajectories for the switching map.
fn evaluate_final(
    cfg: &ExperimentConfig,
    domain: &dyn Domain,
    network: &dyn PolicyNetwork,
    params: &[f64],
    basis: &[Box<dyn Policy>],
) -> Result<(common::evaluation::EvaluationSummary, Vec<Trajectory>)> {
    let controller = match cfg.train.policy {
        PolicyKind::Meta => Controller::Meta { basis },
        PolicyKind::New => Controller::Direct,
    };
    let base = seed::derive(cfg.seed, &[stream::EVALUATION]);
    let run_one = |i: usize| -> Result<Trajectory> {
        let mut d = domain.box_clone();
        Ok(rollout(
            d.as_mut(),
            network,
            params,
            &controller,
            common::evaluation::episode_seed(base, i),
        )?)
    };
    let trajectories = common::evaluation::run_parallel(
        EVALUATION_EPISODES,
        common::evaluation::available_threads(),
        |i| {
            run_one(i).map_err(|e| common::Error::Domain {
                domain: "evaluation",
                message: e.to_string(),
            })
        },
    )?;
    let results: Vec<common::policies::EpisodeResult> = trajectories
        .iter()
        .map(|t| common::policies::EpisodeResult {
            undiscounted_return: t.undiscounted_return(),
            steps: t.len(),
            success: t.success,
        })
        .collect();
    // The map draws the first of the same episodes: no second simulation.
    let map = trajectories.into_iter().take(MAP_ROLLOUTS).collect();
    Ok((
        common::evaluation::EvaluationSummary::from_results(&results),
        map,
    ))
}

/// What the switching map draws of the domain.
fn room_drawing(cfg: &ExperimentConfig) -> crate::plots::RoomDrawing {
    use common::domains::DomainConfig as D;
    match &cfg.domain {
        D::CarSd(c) => crate::plots::RoomDrawing {
            room: c.room.into(),
            goal: c.goal,
            goal_radius: c.goal_radius,
            region_radius: (c.dynamics == common::domains::car_sd::SplitDynamics::Split)
                .then_some(c.slip_radius),
            barrier: None,
        },
        D::CarBarrier(c) => crate::plots::RoomDrawing {
            room: c.room.into(),
            goal: c.goal,
            goal_radius: c.goal_radius,
            region_radius: None,
            barrier: Some(c.barrier.into()),
        },
        D::Rccar(c) => crate::plots::RoomDrawing {
            room: c.room.into(),
            goal: c.goal,
            goal_radius: c.goal_radius,
            region_radius: None,
            barrier: None,
        },
        // Hybrid Control's state is the error e = p - g: the map in error coordinates.
        D::Hybrid(c) => crate::plots::RoomDrawing {
            room: [
                -c.goal[0],
                c.map_size - c.goal[0],
                -c.goal[1],
                c.map_size - c.goal[1],
            ],
            goal: [0.0, 0.0],
            goal_radius: c.success_radius,
            region_radius: None,
            barrier: None,
        },
    }
}

/// Writes learning_curve.svg (from progress.csv) and, for a meta-policy,
/// switching_map.svg.
fn write_plots(
    cfg: &ExperimentConfig,
    dir: &Path,
    title: &str,
    map: &[Trajectory],
    basis_names: &[String],
) -> Result<()> {
    let text = std::fs::read_to_string(dir.join("progress.csv"))?;
    let points: Vec<crate::plots::CurvePoint> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            (v.len() >= 12).then(|| crate::plots::CurvePoint {
                iteration: v[0],
                average_return: v[1],
                std_return: v[2],
                success_rate: v[11],
            })
        })
        .collect();
    write_atomically(
        &dir.join("learning_curve.svg"),
        crate::plots::learning_curve(&format!("{title}: learning curve"), &points).as_bytes(),
    )?;
    if cfg.train.policy == PolicyKind::Meta && !map.is_empty() {
        let svg = switching_map_svg(
            cfg,
            &format!(
                "{title}: active basis policy along {} rollouts of the final policy",
                map.len()
            ),
            map,
            basis_names,
        );
        write_atomically(&dir.join("switching_map.svg"), svg.as_bytes())?;
    }
    Ok(())
}

/// The switching map of `map`'s rollouts.
fn switching_map_svg(
    cfg: &ExperimentConfig,
    title: &str,
    map: &[Trajectory],
    basis_names: &[String],
) -> String {
    let rollouts: Vec<crate::plots::MapRollout> = map
        .iter()
        .map(|t| crate::plots::MapRollout {
            positions: t.positions.clone(),
            choices: t.choices.clone(),
        })
        .collect();
    crate::plots::switching_map(title, &room_drawing(cfg), &rollouts, basis_names)
}

/// A run's name in plot titles: the config file's stem.
fn config_title(config_path: &Path) -> String {
    config_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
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

/// Runs (or continues, see `Resume`) the experiment of `config_path`.
/// `listen`, when given, overrides `[service] listen`.
pub fn run(
    config_path: &Path,
    resume: Resume,
    listen: Option<String>,
    stop: Arc<AtomicBool>,
) -> Result<RunSummary> {
    let mut cfg = ExperimentConfig::load(config_path)?;
    if let Some(addr) = listen {
        cfg.service.listen = Some(addr);
        cfg.validate().with_context(|| "--listen")?;
    }
    let dir = run_dir(&cfg, config_path);
    std::fs::create_dir_all(dir.join("checkpoints"))
        .with_context(|| format!("creating run directory {}", dir.display()))?;
    write_atomically(&dir.join("config.toml"), cfg.to_toml().as_bytes())?;

    let domain = cfg.domain.build()?;
    let basis_files = match cfg.train.policy {
        PolicyKind::Meta => {
            let (files, summary) = load_basis_files(&cfg, config_path)?;
            // The run keeps how its basis policies measured (own map, split task,
            // region-matched composition), for the report and for whoever reads it.
            if let Some(summary) = summary.filter(|s| s.exists()) {
                std::fs::copy(&summary, dir.join("basis_summary.json"))
                    .with_context(|| format!("copying {}", summary.display()))?;
            }
            files
        }
        PolicyKind::New => Vec::new(),
    };
    let basis_names: Vec<String> = basis_files.iter().map(|f| f.name.clone()).collect();
    let basis: Vec<Box<dyn Policy>> = basis_files
        .iter()
        .map(|f| {
            let p = f.build()?;
            p.fits(domain.as_ref()).map_err(|m| {
                anyhow::anyhow!(
                    "basis policy `{}` ({} policy) does not fit domain `{}`: {m}",
                    f.name,
                    f.policy.kind(),
                    domain.name()
                )
            })?;
            Ok(p)
        })
        .collect::<Result<_>>()?;
    let arch =
        Architecture::for_experiment(&cfg, domain.obs_dim(), domain.action_space(), basis.len());
    let network: Arc<dyn PolicyNetwork> = Arc::from(arch.build());

    let checkpoint_path = dir.join("checkpoints").join("latest.json");
    let progress_path = dir.join("progress.csv");
    let resume = match resume {
        Resume::No => false,
        Resume::Yes => true,
        Resume::IfPresent => checkpoint_path.exists(),
    };
    let mut state = if resume {
        let bytes = std::fs::read(&checkpoint_path)
            .with_context(|| format!("--resume: reading {}", checkpoint_path.display()))?;
        let c: Checkpoint = serde_json::from_slice(&bytes).with_context(|| {
            format!(
                "--resume: {} is not a checkpoint",
                checkpoint_path.display()
            )
        })?;
        if c.params.len() != network.parameter_count() {
            bail!(
                "--resume: {} holds {} parameters, the config's network has {}",
                checkpoint_path.display(),
                c.params.len(),
                network.parameter_count()
            );
        }
        truncate_progress(&progress_path, c.iteration)?;
        info!(iteration = c.iteration, "resuming");
        c
    } else {
        let mut f = std::fs::File::create(&progress_path)?;
        writeln!(f, "{}", PROGRESS_COLUMNS.join(","))?;
        Checkpoint {
            iteration: 0,
            params: initial_parameters(&cfg, network.as_ref(), &arch),
            baseline: LinearFeatureBaseline::default(),
            env_steps: 0,
            elapsed_seconds: 0.0,
        }
    };

    let scheduler = EpisodeScheduler::new(std::time::Duration::from_secs_f64(
        cfg.service.episode_timeout_seconds,
    ));
    let basis = Arc::new(basis);
    let server = start_service(
        &cfg,
        &scheduler,
        domain.as_ref(),
        &arch,
        &basis_files,
        config_path.parent().unwrap_or(Path::new(".")),
        &stop,
    )?;
    let workers = start_local_workers(&cfg, &scheduler, domain.as_ref(), &network, &basis);
    // The stitched figure: the switching map of the policy after `map_at` iterations.
    let snapshot = |iteration: usize, params: &[f64]| -> Result<()> {
        if cfg.train.policy != PolicyKind::Meta {
            return Ok(());
        }
        let (_, map) = evaluate_final(&cfg, domain.as_ref(), network.as_ref(), params, &basis)?;
        let svg = switching_map_svg(
            &cfg,
            &format!(
                "{} (seed {}): active basis policy along {} rollouts after {iteration} iterations",
                config_title(config_path),
                cfg.seed,
                map.len()
            ),
            &map,
            &basis_names,
        );
        write_atomically(
            &dir.join(format!("switching_map_it{iteration}.svg")),
            svg.as_bytes(),
        )?;
        Ok(())
    };
    let result = train_loop(
        &cfg,
        &scheduler,
        network.as_ref(),
        &mut state,
        (&progress_path, &checkpoint_path),
        &stop,
        &snapshot,
    );
    scheduler.close();
    for w in workers {
        let _ = w.join();
    }
    if let Some(server) = server {
        let finished = result.is_ok() && state.iteration == cfg.train.iterations;
        let reason = match &result {
            Ok(_) if finished => "the run is finished",
            Ok(_) => "the learner was stopped (a resumed run will pick up from its checkpoint)",
            Err(_) => "the learner stopped on an error",
        };
        server.stop(crate::server::Goodbye {
            reason: reason.into(),
            finished,
        });
    }
    let mut summary = result?;
    if state.iteration == cfg.train.iterations {
        let (e, map) = evaluate_final(
            &cfg,
            domain.as_ref(),
            network.as_ref(),
            &state.params,
            &basis,
        )?;
        info!(
            success_rate = e.success_rate,
            average_return = e.average_return,
            episodes = e.episodes,
            "final policy evaluated"
        );
        summary.evaluation = Some(e);
        if cfg.compare.baselines && cfg.train.policy == PolicyKind::Meta {
            summary.baselines = Some(crate::baselines::evaluate_baselines(
                &cfg,
                domain.as_ref(),
                &basis,
                &basis_names,
            )?);
        }
        let title = config_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        write_plots(
            &cfg,
            &dir,
            &format!("{title} (seed {})", cfg.seed),
            &map,
            &basis_names,
        )?;
    }

    let final_file = PolicyFile {
        metadata: serde_json::json!({ "config": config_path.display().to_string(), "iterations": state.iteration, "seed": cfg.seed }),
        ..PolicyFile::new(
            "final",
            domain.obs_dim(),
            network_action_space(&arch),
            PolicyParameters::Trpo(NetworkParameters {
                architecture: arch.clone(),
                parameters: state.params.clone(),
            }),
        )
    };
    final_file.save(&dir.join("policy.json"))?;
    summary.env_steps = state.env_steps;
    write_atomically(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    info!(dir = %dir.display(), "run finished");
    Ok(summary)
}

/// Makes sure the basis policies of the experiment at `config_path` exist (trains
/// and caches them on a miss), without running it. A new-policy experiment has none.
pub fn prepare_basis(config_path: &Path) -> Result<()> {
    let cfg = ExperimentConfig::load(config_path)?;
    if cfg.train.policy == PolicyKind::Meta {
        load_basis_files(&cfg, config_path)?;
    }
    Ok(())
}

/// The basis policy files: `[basis] files` (relative to the config), else the cache
/// (training them on a miss); with the cache entry's `summary.json` when they came
/// from there.
fn load_basis_files(
    cfg: &ExperimentConfig,
    config_path: &Path,
) -> Result<(Vec<PolicyFile>, Option<PathBuf>)> {
    let (mut files, cached) = if let Some(other) = &cfg.basis.from {
        let path = config_path.parent().unwrap_or(Path::new(".")).join(other);
        let source = ExperimentConfig::load(&path)
            .with_context(|| format!("basis.from = {}", other.display()))?;
        let cache = cfg
            .run
            .basis_cache
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs/basis-cache"));
        let (files, dir) = crate::train_basis::load_or_train(&source, &cache)?;
        (files, Some(dir.join("summary.json")))
    } else if cfg.basis.files.is_empty() {
        let cache = cfg
            .run
            .basis_cache
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs/basis-cache"));
        let (files, dir) = crate::train_basis::load_or_train(cfg, &cache)?;
        (files, Some(dir.join("summary.json")))
    } else {
        let base = config_path.parent().unwrap_or(Path::new("."));
        let files = cfg
            .basis
            .files
            .iter()
            .map(|f| PolicyFile::load(&base.join(f)))
            .collect::<common::Result<_>>()?;
        (files, None)
    };
    // `basis.distractors` random policies after the trained ones.
    if cfg.basis.distractors > 0 {
        let domain = cfg.domain.build()?;
        for k in 0..cfg.basis.distractors {
            files.push(PolicyFile::new(
                format!("random-{k}"),
                domain.obs_dim(),
                domain.action_space().clone(),
                PolicyParameters::Random(common::policies::random::RandomParameters {}),
            ));
        }
    }
    Ok((files, cached))
}

fn network_action_space(arch: &Architecture) -> ActionSpace {
    match arch {
        Architecture::CategoricalMlp { choices, .. }
        | Architecture::CategoricalGru { choices, .. } => ActionSpace::Discrete { n: *choices },
        Architecture::GaussianMlp { dim, .. } => ActionSpace::Continuous {
            dim: *dim,
            max_norm: f64::INFINITY,
        },
    }
}

/// The network's seeded initial parameters, with `train.initial_log_std` as the
/// Gaussian policy's starting log standard deviations.
fn initial_parameters(
    cfg: &ExperimentConfig,
    network: &dyn PolicyNetwork,
    arch: &Architecture,
) -> Vec<f64> {
    let mut params = network.initial_parameters(seed::derive(cfg.seed, &[stream::TRAINING]));
    if let Architecture::GaussianMlp { dim, .. } = arch {
        let n = params.len();
        params[n - dim..]
            .iter_mut()
            .for_each(|p| *p = cfg.train.initial_log_std);
    }
    params
}

/// Keeps the header and the first `iterations` rows of progress.csv.
fn truncate_progress(path: &Path, iterations: usize) -> Result<()> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--resume: reading {}", path.display()))?;
    let kept: Vec<&str> = text.lines().take(iterations + 1).collect();
    write_atomically(path, (kept.join("\n") + "\n").as_bytes())?;
    Ok(())
}

/// A signal arrived before enough workers connected: nothing ran, nothing to save.
#[derive(Debug)]
pub struct StoppedWhileWaiting;

impl std::fmt::Display for StoppedWhileWaiting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("stopped by a signal while waiting for workers")
    }
}

impl std::error::Error for StoppedWhileWaiting {}

/// Starts the rollout service when the config asks for one (or has no local
/// workers), and waits for `service.min_workers` when there are no local workers.
fn start_service(
    cfg: &ExperimentConfig,
    scheduler: &Arc<EpisodeScheduler>,
    domain: &dyn Domain,
    arch: &Architecture,
    basis_files: &[PolicyFile],
    config_dir: &Path,
    stop: &AtomicBool,
) -> Result<Option<crate::server::RunningServer>> {
    let listen = match (&cfg.service.listen, cfg.train.local_workers) {
        (Some(a), _) => a.clone(),
        (None, 0) => "0.0.0.0:50051".to_string(),
        (None, _) => return Ok(None),
    };
    let addr: std::net::SocketAddr = listen
        .parse()
        .with_context(|| format!("service.listen `{listen}`"))?;
    let experiment = metapolicy_proto::Experiment {
        config_toml: cfg.to_toml(),
        basis_policies: basis_files.iter().map(PolicyFile::to_bytes).collect(),
        run_seed: cfg.seed,
        worker_id: 0,
        max_in_flight: 0,
    };
    let shape = crate::server::TrajectoryShape {
        obs_dim: domain.obs_dim(),
        choices: match network_action_space(arch) {
            ActionSpace::Discrete { n } => Some(n),
            ActionSpace::Continuous { .. } => None,
        },
        action_dim: match network_action_space(arch) {
            ActionSpace::Continuous { dim, .. } => dim,
            ActionSpace::Discrete { .. } => 0,
        },
        horizon: domain.horizon(),
    };
    let token = std::env::var("METAPOLICY_TOKEN")
        .ok()
        .filter(|t| !t.is_empty())
        .or_else(|| cfg.service.token.clone());
    let limits = crate::server::ServiceLimits {
        token,
        max_workers: cfg.service.max_workers,
        heartbeat: std::time::Duration::from_secs_f64(cfg.service.heartbeat_seconds),
    };
    let tls = match &cfg.service.tls {
        Some(t) => Some(crate::server::tls_config(t, config_dir)?),
        None => None,
    };
    let scheme = if tls.is_some() { "https" } else { "http" };
    let service = crate::server::RolloutService::new(
        scheduler.clone(),
        experiment,
        shape,
        cfg.train.local_workers as u64,
        limits,
    );
    let connected = service.connected();
    let server = crate::server::spawn_server(service, addr, tls)
        .with_context(|| format!("serving workers on {addr}"))?;
    info!(addr = %server.addr, "serving rollout workers ({scheme}://)");
    if cfg.train.local_workers == 0 {
        info!(
            min_workers = cfg.service.min_workers,
            "no local workers: waiting for remote workers to connect"
        );
        while (connected.load(std::sync::atomic::Ordering::SeqCst) as usize)
            < cfg.service.min_workers
        {
            if stop.load(Ordering::SeqCst) {
                server.stop(crate::server::Goodbye {
                    reason: "the learner was stopped by a signal".into(),
                    finished: false,
                });
                return Err(StoppedWhileWaiting.into());
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    Ok(Some(server))
}

fn start_local_workers(
    cfg: &ExperimentConfig,
    scheduler: &Arc<EpisodeScheduler>,
    domain: &dyn Domain,
    network: &Arc<dyn PolicyNetwork>,
    basis: &Arc<Vec<Box<dyn Policy>>>,
) -> Vec<std::thread::JoinHandle<()>> {
    (0..cfg.train.local_workers)
        .map(|w| {
            let (scheduler, network, basis) = (scheduler.clone(), network.clone(), basis.clone());
            let mut domain = domain.box_clone();
            let (run_seed, meta) = (cfg.seed, cfg.train.policy == PolicyKind::Meta);
            std::thread::Builder::new()
                .name(format!("local-worker-{w}"))
                .spawn(move || {
                    while let Some(a) = scheduler.next_assignment(w as u64) {
                        let controller = if meta {
                            Controller::Meta { basis: &basis }
                        } else {
                            Controller::Direct
                        };
                        let s = episode_seed(run_seed, a.iteration, a.episode);
                        match rollout(domain.as_mut(), network.as_ref(), &a.params, &controller, s)
                        {
                            Ok(t) => {
                                scheduler.submit(&a, t);
                            }
                            Err(e) => scheduler
                                .fail(format!("local worker {w}, episode {}: {e}", a.episode)),
                        }
                    }
                })
                .expect("spawning a local worker")
        })
        .collect()
}

fn train_loop(
    cfg: &ExperimentConfig,
    scheduler: &EpisodeScheduler,
    network: &dyn PolicyNetwork,
    state: &mut Checkpoint,
    (progress_path, checkpoint_path): (&Path, &Path),
    stop: &AtomicBool,
    snapshot: &dyn Fn(usize, &[f64]) -> Result<()>,
) -> Result<RunSummary> {
    let t = &cfg.train;
    let started = Instant::now() - std::time::Duration::from_secs_f64(state.elapsed_seconds);
    let (mut rollout_seconds, mut update_seconds) = (0.0, 0.0);
    let mut summary = RunSummary {
        iterations: t.iterations,
        final_average_return: f64::NAN,
        final_success_rate: 0.0,
        first_iteration_at_90_percent_success: None,
        env_steps: 0,
        seconds: 0.0,
        rollout_seconds: 0.0,
        update_seconds: 0.0,
        evaluation: None,
        baselines: None,
    };
    // A progress bar on a terminal; tracing logs (RUST_LOG) otherwise.
    let bar = std::io::IsTerminal::is_terminal(&std::io::stderr()).then(|| {
        let bar =
            indicatif::ProgressBar::new(t.iterations as u64).with_position(state.iteration as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} iterations  {msg}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        bar
    });
    let progress = std::fs::OpenOptions::new()
        .append(true)
        .open(progress_path)?;
    let mut progress = std::io::BufWriter::new(progress);
    while state.iteration < t.iterations {
        if stop.load(Ordering::SeqCst) {
            info!(
                iteration = state.iteration,
                "stopping on a signal; checkpoint written"
            );
            break;
        }
        let it = state.iteration;
        let itr_start = Instant::now();
        // The weights version is the iteration: results of another one are dropped.
        scheduler.begin_iteration(
            it as u64,
            it as u64,
            Arc::new(state.params.clone()),
            t.batch_size,
        );
        let trajectories = scheduler.wait_for_batch().map_err(|e| anyhow::anyhow!(e))?;
        rollout_seconds += itr_start.elapsed().as_secs_f64();

        let update_start = Instant::now();
        let (batch, mut advantages, explained_variance) =
            process_samples(cfg, &trajectories, &mut state.baseline);
        center_and_scale(&mut advantages);
        let stats = trpo::update(network, &mut state.params, &batch, &advantages, &cfg.trpo);
        update_seconds += update_start.elapsed().as_secs_f64();

        let returns: Vec<f64> = trajectories
            .iter()
            .map(Trajectory::undiscounted_return)
            .collect();
        let n = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / n;
        let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        let success = trajectories.iter().filter(|t| t.success).count() as f64 / n;
        let steps = batch.steps() as u64;
        state.env_steps += steps;
        let itr_time = itr_start.elapsed().as_secs_f64();
        let row = [
            it.to_string(),
            mean.to_string(),
            std.to_string(),
            returns
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
                .to_string(),
            returns
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min)
                .to_string(),
            trajectories.len().to_string(),
            stats.mean_kl.to_string(),
            stats.entropy.to_string(),
            stats.loss_before.to_string(),
            stats.loss_after.to_string(),
            explained_variance.to_string(),
            success.to_string(),
            state.env_steps.to_string(),
            started.elapsed().as_secs_f64().to_string(),
            itr_time.to_string(),
            (steps as f64 / itr_time).to_string(),
        ];
        writeln!(progress, "{}", row.join(","))?;
        if summary.first_iteration_at_90_percent_success.is_none() && success >= 0.9 {
            summary.first_iteration_at_90_percent_success = Some(it);
        }
        summary.final_average_return = mean;
        summary.final_success_rate = success;
        match &bar {
            Some(bar) => {
                bar.set_message(format!("return {mean:.2}  success {:.0}%", 100.0 * success));
                bar.inc(1);
            }
            None => info!(
                iteration = it,
                average_return = mean,
                success_rate = success,
                mean_kl = stats.mean_kl,
                "iteration"
            ),
        }
        state.iteration += 1;
        if t.map_at.contains(&state.iteration) {
            snapshot(state.iteration, &state.params)?;
        }
        if state.iteration.is_multiple_of(t.checkpoint_every)
            || state.iteration == t.iterations
            || stop.load(Ordering::SeqCst)
        {
            progress.flush()?;
            state.elapsed_seconds = started.elapsed().as_secs_f64();
            write_atomically(checkpoint_path, &serde_json::to_vec(state)?)?;
        }
    }
    progress.flush()?;
    if let Some(bar) = bar {
        bar.finish();
    }
    summary.seconds = started.elapsed().as_secs_f64();
    summary.rollout_seconds = rollout_seconds;
    summary.update_seconds = update_seconds;
    Ok(summary)
}

/// Returns, baselines and GAE advantages of a batch (rllab's `process_samples`):
/// advantages use the baseline fitted on earlier batches, which is then refit on
/// this one.
fn process_samples(
    cfg: &ExperimentConfig,
    trajectories: &[Trajectory],
    baseline: &mut LinearFeatureBaseline,
) -> (EpisodeBatch, Vec<f64>, f64) {
    let t = &cfg.train;
    let obs_dim = trajectories[0].obs_dim;
    let mut batch = EpisodeBatch {
        obs_dim,
        ..Default::default()
    };
    let mut advantages = Vec::new();
    let mut all_returns = Vec::new();
    let mut all_baselines = Vec::new();
    let mut fit_data = Vec::new();
    for traj in trajectories {
        batch.episode_starts.push(batch.steps());
        batch.observations.extend_from_slice(&traj.observations);
        batch.discrete_actions.extend_from_slice(&traj.choices);
        batch
            .continuous_actions
            .extend_from_slice(&traj.continuous_actions);
        let values = baseline.predict(&traj.observations, obs_dim, traj.len());
        advantages.extend(gae(&traj.rewards, &values, t.discount, t.gae_lambda));
        let returns = discount_cumsum(&traj.rewards, t.discount);
        all_returns.extend_from_slice(&returns);
        all_baselines.extend(values);
        fit_data.push(returns);
    }
    let pairs: Vec<(&[f64], &[f64])> = trajectories
        .iter()
        .zip(&fit_data)
        .map(|(tr, r)| (tr.observations.as_slice(), r.as_slice()))
        .collect();
    baseline.fit(&pairs, obs_dim);
    (
        batch,
        advantages,
        explained_variance(&all_baselines, &all_returns),
    )
}

/// 1 - Var(returns - predictions) / Var(returns) (rllab's explained_variance_1d).
fn explained_variance(predictions: &[f64], returns: &[f64]) -> f64 {
    let var = |x: &[f64]| {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64
    };
    let vy = var(returns);
    if vy < 1e-8 {
        return if var(predictions) < 1e-8 { 1.0 } else { 0.0 };
    }
    let diff: Vec<f64> = returns
        .iter()
        .zip(predictions)
        .map(|(y, p)| y - p)
        .collect();
    1.0 - var(&diff) / vy
}
