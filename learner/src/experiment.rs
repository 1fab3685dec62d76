//! An experiment ready to run: a config that is resolved (every path absolute, every
//! value checked) and the name its run and figures go by. Made once at the edge,
//! from a file (`learner --config`) or from another experiment (a report's seeds, a
//! basis policy's TRPO training), and passed down in memory.

use std::path::Path;

use metapolicy_common::config::ExperimentConfig;

use crate::error::{Context, Error, Result};

/// A resolved experiment.
#[derive(Clone, Debug)]
pub struct Experiment {
    /// The run's name in figure titles (the config file's stem, for a file).
    pub name: String,
    pub config: ExperimentConfig,
}

impl Experiment {
    /// Loads, checks and resolves the config file at `path`.
    pub fn load(path: &Path) -> Result<Experiment> {
        let config = ExperimentConfig::load(path)?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Experiment { name, config })
    }

    /// An experiment made in memory from a resolved one: checked again, and its paths
    /// made absolute against the current directory should any be relative.
    pub fn derived(name: impl Into<String>, mut config: ExperimentConfig) -> Result<Experiment> {
        let name = name.into();
        config.validate()?;
        config
            .resolve_paths(Path::new("derived.toml"))
            .context(|| format!("experiment {name}"))?;
        Ok(Experiment { name, config })
    }

    /// Serves remote workers on `addr` (the `--listen` option).
    pub fn listening_on(mut self, addr: Option<String>) -> Result<Experiment> {
        if let Some(addr) = addr {
            self.config.service.listen = Some(addr);
            self.config
                .validate()
                .map_err(|e| Error::invalid("--listen", e.to_string()))?;
        }
        Ok(self)
    }
}
