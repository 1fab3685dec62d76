//! The worker's rollout threads: the experiment the learner sent, built into the
//! same `Simulation` the learner's local workers run, and threads that simulate the
//! assigned episodes and hand back their trajectory messages (or a failure).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::policies::file::PolicyFile;
use metapolicy_common::simulation::Simulation;
use metapolicy_proto::TrajectoryBatch;
use metapolicy_proto::wire::{EpisodeId, trajectory_to_message};
use metapolicy_proto::worker_message::Body as Out;
use tokio::sync::mpsc;
use tracing::warn;

use crate::environments::AllowedEnvironments;

const CANNOT_SIMULATE: &str = "the learner's experiment cannot be simulated here";

/// The learner asked for something this worker's operator did not allow: final, as
/// retrying cannot change the operator's mind.
#[derive(Debug)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

/// One episode to simulate.
pub struct Job {
    pub iteration: u64,
    pub version: u64,
    pub episode: u64,
    pub params: Arc<Vec<f64>>,
}

/// What a worker builds from the learner's `Experiment` message: the same
/// [`Simulation`] the learner's local workers run.
pub struct Received {
    pub simulation: Simulation,
    /// How often both sides send heartbeats.
    pub heartbeat: Duration,
}

impl Received {
    /// The experiment built, with this worker's own server for an external domain
    /// (an environment its operator did not allow is a [`Refused`] error).
    pub fn from_experiment(
        e: &metapolicy_proto::Experiment,
        environments: &AllowedEnvironments,
    ) -> Result<Self> {
        let mut cfg = ExperimentConfig::from_toml(
            &e.config_toml,
            std::path::Path::new("<experiment from the learner>"),
        )
        .context(CANNOT_SIMULATE)?;
        environments
            .apply(&mut cfg)
            .map_err(|e| anyhow::Error::new(Refused(format!("{e:#}"))))?;
        let files: Vec<PolicyFile> = e
            .basis_policies
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let path = format!("<basis policy {i} from the learner>");
                PolicyFile::from_bytes(b, std::path::Path::new(&path))
            })
            .collect::<metapolicy_common::Result<_>>()
            .context(CANNOT_SIMULATE)?;
        if cfg.seed != e.run_seed {
            return Err(anyhow!(
                "the learner's experiment names run seed {} but its config says {}",
                e.run_seed,
                cfg.seed
            ));
        }
        Ok(Received {
            simulation: Simulation::new(&cfg, &files).context(CANNOT_SIMULATE)?,
            heartbeat: Duration::from_secs_f64(cfg.service.heartbeat_seconds),
        })
    }

    /// Starts `threads` rollout threads that take jobs and send trajectories (or a
    /// failure) to `out`.
    pub fn spawn_threads(
        &self,
        threads: usize,
        jobs: std::sync::mpsc::Receiver<Job>,
        out: &mpsc::Sender<Out>,
    ) -> Vec<std::thread::JoinHandle<()>> {
        let jobs = Arc::new(Mutex::new(jobs));
        (0..threads)
            .map(|_| {
                let (jobs, out) = (jobs.clone(), out.clone());
                let mut simulation = self.simulation.fork();
                std::thread::spawn(move || {
                    loop {
                        let Ok(job) = jobs.lock().expect("job lock").recv() else {
                            return;
                        };
                        let id = EpisodeId {
                            iteration: job.iteration,
                            episode: job.episode,
                            version: job.version,
                        };
                        let body = match simulation.training_episode(
                            &job.params,
                            job.iteration,
                            job.episode,
                        ) {
                            Ok(t) => Out::Trajectories(TrajectoryBatch {
                                trajectories: vec![trajectory_to_message(t, id)],
                            }),
                            Err(e) => {
                                warn!(episode = job.episode, error = %e, "episode failed");
                                Out::Failure(metapolicy_proto::Failure {
                                    iteration: job.iteration,
                                    episode: job.episode,
                                    message: e.to_string(),
                                })
                            }
                        };
                        let failed = matches!(body, Out::Failure(_));
                        if out.blocking_send(body).is_err() || failed {
                            return;
                        }
                    }
                })
            })
            .collect()
    }
}
