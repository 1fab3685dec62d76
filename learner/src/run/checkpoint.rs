//! `checkpoints/latest.json`: everything needed to continue a run exactly where it
//! stopped. Written atomically after the progress rows it covers are flushed.

use std::path::{Path, PathBuf};

use metapolicy_common::files::write_atomically;
use serde::{Deserialize, Serialize};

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

    /// The checkpoint of a run whose network has `parameter_count` parameters.
    pub fn load(&self, parameter_count: usize) -> Result<Checkpoint> {
        let bytes = std::fs::read(&self.path)
            .map_err(|e| Error::io(format!("--resume: reading {}", self.path.display()), e))?;
        let c: Checkpoint = serde_json::from_slice(&bytes).map_err(|e| {
            Error::parse(
                format!("--resume: {} is not a checkpoint", self.path.display()),
                e,
            )
        })?;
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
        Ok(c)
    }

    pub fn save(&self, checkpoint: &Checkpoint) -> Result<()> {
        let bytes = serde_json::to_vec(checkpoint)
            .map_err(|e| Error::parse(format!("encoding {}", self.path.display()), e))?;
        write_atomically(&self.path, &bytes)?;
        Ok(())
    }
}
