//! `learner eval --run DIR`: a finished (or checkpointed) run's policy on seeded
//! episodes, the way SB3's `evaluate_policy` or rl-zoo's `enjoy` replay a saved
//! agent. With the run's own seed and episode count (`train.evaluation_episodes`,
//! the default) it reproduces the run's final evaluation (summary.json) bit for bit;
//! other seeds give fresh episodes.

use std::path::{Path, PathBuf};

use metapolicy_common::config::PolicyKind;
use metapolicy_common::evaluation::EvaluationSummary;
use metapolicy_common::files::write_atomically;
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::simulation::Simulation;
use serde::Serialize;

use crate::basis;
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::report::stats::{Estimate, wilson};
use crate::run::checkpoint::{CheckpointFile, RunShape};
use crate::run::evaluation::{MAP_ROLLOUTS, evaluate_episodes};
use crate::run::figures::switching_map_svg;
use crate::run::progress::ProgressFile;
use crate::stop::Stop;
use metapolicy_common::evaluation::OwnThreads;

/// What `eval` is asked, resolved (absolute paths).
#[derive(Clone, Debug)]
pub struct EvalRequest {
    pub run_dir: PathBuf,
    /// Episodes (default: the run's final evaluation's 200).
    pub episodes: Option<usize>,
    /// Seed of the episodes (default: the run's).
    pub seed: Option<u64>,
    /// The checkpoint's parameters instead of the final policy's.
    pub checkpoint: bool,
    /// Draw the switching map of the first 100 episodes here (PNG when the name ends
    /// in `.png`, else SVG).
    pub map: Option<PathBuf>,
}

/// The evaluation, as `--json` prints it.
#[derive(Clone, Debug, Serialize)]
pub struct EvalResult {
    pub run: PathBuf,
    /// `policy.json` or the checkpoint's iteration.
    pub policy: String,
    pub seed: u64,
    pub evaluation: EvaluationSummary,
    /// 95% t interval half-width of the mean return over episodes.
    pub return_ci95: f64,
    /// Wilson 95% interval of the success rate.
    pub success_interval: (f64, f64),
}

impl EvalResult {
    pub fn show(&self) -> String {
        let e = &self.evaluation;
        // The domain's own measures, if it has any (an external domain's collisions...).
        let measures: String = e
            .measures
            .iter()
            .map(|m| format!(", {} {:.4} (mean)", m.name, m.mean))
            .collect();
        format!(
            "{} ({}), {} episodes of seed {}: success {:.1}% [{:.1}, {:.1}], return {:.2} ± {:.2} (std {:.2}), {:.1} steps per episode{measures}",
            self.run.display(),
            self.policy,
            e.episodes,
            self.seed,
            100.0 * e.success_rate,
            100.0 * self.success_interval.0,
            100.0 * self.success_interval.1,
            e.average_return,
            self.return_ci95,
            e.std_return,
            e.average_steps
        )
    }
}

pub fn run(request: &EvalRequest, stop: &Stop) -> Result<EvalResult> {
    let dir = &request.run_dir;
    let config = dir.join("config.toml");
    if !config.exists() {
        return Err(Error::File {
            path: dir.clone(),
            message: "is not a run directory (it has no config.toml)".into(),
        });
    }
    let mut experiment = Experiment::load(&config)?;
    experiment.name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let cfg = &experiment.config;
    let basis = basis::obtain(&experiment, stop)?;
    let simulation = Simulation::new(cfg, &basis.files)?;
    let (params, policy) = if request.checkpoint {
        let rows = ProgressFile::in_dir(dir).read_leading()?;
        let shape = RunShape::of(cfg, &simulation);
        let c = CheckpointFile::in_dir(dir).load(shape, &rows)?;
        (
            c.params,
            format!("checkpoint after {} iterations", c.iteration),
        )
    } else {
        (
            final_parameters(dir, &simulation)?,
            "policy.json".to_string(),
        )
    };
    let seed = request.seed.unwrap_or(cfg.seed);
    let episodes = request.episodes.unwrap_or(cfg.train.evaluation_episodes);
    if episodes == 0 {
        return Err(Error::invalid("--episodes", "must be at least 1"));
    }
    let (evaluation, trajectories) =
        evaluate_episodes(&simulation, &params, seed, episodes, &OwnThreads::all())?;
    if let Some(path) = &request.map {
        if cfg.train.policy != PolicyKind::Meta {
            return Err(Error::invalid(
                "--map",
                "a switching map draws which basis policy acts: this run learned a new policy",
            ));
        }
        let drawn = &trajectories[..trajectories.len().min(MAP_ROLLOUTS)];
        let title = format!(
            "{} ({policy}): active basis policy along {} episodes of seed {seed}",
            experiment.name,
            drawn.len()
        );
        let svg = switching_map_svg(cfg, &title, drawn, &basis.names());
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"))
        {
            write_atomically(path, &crate::plots::png::render(&svg)?)?;
        } else {
            write_atomically(path, svg.as_bytes())?;
        }
    }
    let returns: Vec<f64> = trajectories
        .iter()
        .map(|t| t.undiscounted_return())
        .collect();
    let successes = trajectories.iter().filter(|t| t.success).count() as u64;
    Ok(EvalResult {
        run: dir.clone(),
        policy,
        seed,
        return_ci95: Estimate::of(&returns).ci95,
        success_interval: wilson(successes, trajectories.len() as u64),
        evaluation,
    })
}

/// The final policy's parameters, checked to be the network this run's config builds
/// (same architecture and observation scaling).
fn final_parameters(dir: &Path, simulation: &Simulation) -> Result<Vec<f64>> {
    let path = dir.join("policy.json");
    if !path.exists() {
        return Err(Error::File {
            path,
            message:
                "not there: the run has not finished (use --checkpoint for its last checkpoint)"
                    .into(),
        });
    }
    let file = PolicyFile::load(&path)?;
    let mismatch = |what: &str| Error::File {
        path: path.clone(),
        message: format!("its {what} is not the one the run's config.toml builds"),
    };
    match file.policy {
        PolicyParameters::Trpo(p) => {
            if &p.architecture != simulation.architecture() {
                return Err(mismatch("network architecture"));
            }
            if p.input_scaling.as_ref() != simulation.input_scaling() {
                return Err(mismatch("observation scaling"));
            }
            Ok(p.parameters)
        }
        other => Err(Error::File {
            path,
            message: format!("holds a {} policy, not a trained network", other.kind()),
        }),
    }
}
