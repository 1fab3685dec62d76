//! `checkpoints/latest.json`: everything needed to continue a run exactly where it
//! stopped. Written atomically after the progress rows it covers are flushed.

use std::path::{Path, PathBuf};

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::files::write_atomically;
use metapolicy_common::simulation::Simulation;
use serde::{Deserialize, Serialize};

use super::progress::ProgressRow;
use crate::error::{Error, Result};
use crate::linear_baseline::LinearFeatureBaseline;

/// The state of a run after `iteration` iterations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Iterations completed.
    pub iteration: usize,
    pub params: Vec<f64>,
    pub baseline: LinearFeatureBaseline,
    pub env_steps: u64,
    pub elapsed_seconds: f64,
    /// Seconds spent waiting for batches and in updates so far (summed over the
    /// processes of a resumed run; absent in checkpoints of older releases).
    #[serde(default)]
    pub rollout_seconds: f64,
    #[serde(default)]
    pub update_seconds: f64,
    /// FNV-1a of progress.csv's header and the rows this checkpoint covers, so a
    /// changed row is noticed on resume (absent in checkpoints of older releases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress_hash: Option<u64>,
    /// FNV-1a of this checkpoint's JSON without this field: a changed digit anywhere
    /// (a weight, a count) is an error, not a silently different run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<u64>,
}

impl Checkpoint {
    /// The checksum of the checkpoint's content (for a file whose text is not as
    /// `save` laid it out).
    fn content_hash(&self) -> Result<u64> {
        let unsigned = Checkpoint {
            checksum: None,
            ..self.clone()
        };
        let bytes =
            serde_json::to_vec(&unsigned).map_err(|e| Error::parse("encoding a checkpoint", e))?;
        Ok(metapolicy_common::files::fnv1a(&bytes))
    }
}

/// What a run's checkpoint must fit.
#[derive(Clone, Copy, Debug)]
pub struct RunShape {
    /// The network's parameters.
    pub parameters: usize,
    /// The linear baseline's coefficients (`linear_baseline::features` width).
    pub baseline_width: usize,
    /// The config's iterations.
    pub iterations: usize,
}

impl RunShape {
    /// The shape of a run of `cfg` over `simulation`.
    pub fn of(cfg: &ExperimentConfig, simulation: &Simulation) -> RunShape {
        RunShape {
            parameters: simulation.network().parameter_count(),
            baseline_width: crate::linear_baseline::feature_width(simulation.domain().obs_dim()),
            iterations: cfg.train.iterations,
        }
    }
}

/// Where a run keeps its checkpoint.
#[derive(Clone, Debug)]
pub struct CheckpointFile {
    path: PathBuf,
}

impl CheckpointFile {
    pub fn in_dir(run_dir: &Path) -> CheckpointFile {
        CheckpointFile {
            path: run_dir.join("checkpoints").join("latest.json"),
        }
    }

    pub fn exists(&self) -> bool {
        self.path.exists()
    }

    /// The checkpoint of a run whose network has `shape.parameters` parameters, whose
    /// baseline has `shape.baseline_width` coefficients once fitted, and that runs
    /// `shape.iterations` iterations, checked against `progress` (the rows it covers
    /// must be there, in order, ending at its env steps).
    pub fn load(&self, shape: RunShape, progress: &[ProgressRow]) -> Result<Checkpoint> {
        tracing::debug!(path = %self.path.display(), "reading the checkpoint");
        let (parameter_count, iterations) = (shape.parameters, shape.iterations);
        let c = self.read_signed()?;
        if c.params.len() != parameter_count {
            return Err(Error::invalid(
                "--resume",
                format!(
                    "{} holds {} parameters, the config's network has {parameter_count}",
                    self.path.display(),
                    c.params.len()
                ),
            ));
        }
        let bad = |message: String| {
            Err(Error::File {
                path: self.path.clone(),
                message,
            })
        };
        if c.iteration > iterations {
            return bad(format!(
                "is at iteration {}, past the config's {iterations}",
                c.iteration
            ));
        }
        let seconds = [c.elapsed_seconds, c.rollout_seconds, c.update_seconds];
        if seconds.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return bad(format!("holds negative or non-finite seconds {seconds:?}"));
        }
        if c.params.iter().any(|p| !p.is_finite()) {
            return bad("holds non-finite parameters".into());
        }
        if let Some(w) = &c.baseline.coefficients
            && (w.len() != shape.baseline_width || w.iter().any(|x| !x.is_finite()))
        {
            return bad(format!(
                "holds a baseline of {} coefficients (finite: {}), the run's has {}",
                w.len(),
                w.iter().all(|x| x.is_finite()),
                shape.baseline_width
            ));
        }
        if progress.len() < c.iteration {
            return bad(format!(
                "covers {} iterations but progress.csv holds only {} rows",
                c.iteration,
                progress.len()
            ));
        }
        if let Some((i, r)) = progress
            .iter()
            .take(c.iteration)
            .enumerate()
            .find(|(i, r)| r.iteration != *i)
        {
            return bad(format!(
                "progress.csv row {} is iteration {}, not {i}",
                i + 1,
                r.iteration
            ));
        }
        let steps = c
            .iteration
            .checked_sub(1)
            .map_or(0, |i| progress[i].env_steps);
        if steps != c.env_steps {
            return bad(format!(
                "says {} env steps, progress.csv {steps} after iteration {}",
                c.env_steps, c.iteration
            ));
        }
        Ok(c)
    }

    /// The checkpoint as written, its checksum checked (not yet its fit to a run)
    /// and then dropped: a checkpoint in memory carries none.
    pub fn read_signed(&self) -> Result<Checkpoint> {
        let bytes = metapolicy_common::files::read_bounded(&self.path, "checkpoint")?;
        let c: Checkpoint = serde_json::from_slice(&bytes)
            .map_err(|e| Error::parse(format!("{} is not a checkpoint", self.path.display()), e))?;
        if let Some(sum) = c.checksum
            && !metapolicy_common::files::signed_json_matches(&bytes, sum)
            && sum != c.content_hash()?
        {
            return Err(Error::File {
                path: self.path.clone(),
                message:
                    "its checksum does not match its content (the file was changed or damaged)"
                        .into(),
            });
        }
        Ok(Checkpoint {
            checksum: None,
            ..c
        })
    }

    /// Writes `checkpoint` signed (its own `checksum` is ignored).
    pub fn save(&self, checkpoint: &Checkpoint) -> Result<()> {
        let encode = |c: &Checkpoint| {
            metapolicy_common::files::signed_json(c)
                .map_err(|e| Error::parse(format!("encoding {}", self.path.display()), e))
        };
        let bytes = match checkpoint.checksum {
            None => encode(checkpoint)?,
            Some(_) => encode(&Checkpoint {
                checksum: None,
                ..checkpoint.clone()
            })?,
        };
        write_atomically(&self.path, &bytes)?;
        Ok(())
    }
}
