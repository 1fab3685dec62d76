//! An experiment ready to run: a config that is resolved (every path absolute, every
//! value checked, the config that `basis.from` names already read) and the name its
//! run and figures go by. Made once at the edge, from a file (`learner --config`) or
//! from another experiment (a report's seeds, a basis policy's TRPO training), and
//! passed down in memory: nothing below it reads a config file or sees a relative
//! path.

use std::path::{Path, PathBuf};

use metapolicy_common::config::{ExperimentConfig, Overrides};

use crate::error::{Context, Error, Result};

/// A resolved experiment.
#[derive(Clone, Debug)]
pub struct Experiment {
    /// The run's name in figure titles (the config file's stem, for a file).
    pub name: String,
    /// The config file it was read from (none when made in memory).
    pub source: Option<PathBuf>,
    pub config: ExperimentConfig,
    /// Where the run writes (`[run] dir`, absolute).
    pub run_dir: PathBuf,
    /// Where basis policies are cached (`[run] basis_cache`, absolute).
    pub basis_cache: PathBuf,
    /// The experiment whose basis policies this one composes (`basis.from`), read.
    pub basis_from: Option<Box<ExperimentConfig>>,
}

impl Experiment {
    /// Loads, checks and resolves the config file at `path` (and the one its
    /// `basis.from` names).
    pub fn load(path: &Path) -> Result<Experiment> {
        Experiment::load_with(path, &Overrides::default())
    }

    /// [`Experiment::load`] with command-line overrides (`--seed`, `--set`,
    /// `--run-dir`) applied to the file first.
    pub fn load_with(path: &Path, overrides: &Overrides) -> Result<Experiment> {
        let config = ExperimentConfig::load_with(path, overrides)?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let source = std::path::absolute(path)
            .map_err(|e| Error::io(format!("resolving {}", path.display()), e))?;
        Experiment::resolved(name, Some(source), config)
    }

    /// An experiment made in memory from a resolved one (its paths are absolute
    /// already; an unset run directory becomes `runs/<name>-<hash>-seed<seed>`), checked again.
    pub fn derived(name: impl Into<String>, mut config: ExperimentConfig) -> Result<Experiment> {
        let name = name.into();
        config.validate()?;
        config
            .resolve_paths(Path::new(&format!("{name}.toml")))
            .context(|| format!("experiment {name}"))?;
        Experiment::resolved(name, None, config)
    }

    fn resolved(
        name: String,
        source: Option<PathBuf>,
        config: ExperimentConfig,
    ) -> Result<Experiment> {
        let unresolved = |key: &str| Error::invalid(key, "was not resolved to a path");
        let run_dir = config
            .run
            .dir
            .clone()
            .ok_or_else(|| unresolved("run.dir"))?;
        let basis_cache = config
            .run
            .basis_cache
            .clone()
            .ok_or_else(|| unresolved("run.basis_cache"))?;
        let basis_from = match &config.basis.from {
            Some(other) => Some(Box::new(
                ExperimentConfig::load(other)
                    .context(|| format!("basis.from = {}", other.display()))?,
            )),
            None => None,
        };
        Ok(Experiment {
            name,
            source,
            config,
            run_dir,
            basis_cache,
            basis_from,
        })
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
