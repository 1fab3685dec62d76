//! The experiment config (TOML) and the file helpers every command shares.
//!
//! Unknown keys are errors (`deny_unknown_fields` everywhere), and so are values out
//! of range: each error names the file and the dotted key, and TOML syntax or type
//! errors also give the line.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::domains::DomainConfig;
use crate::policies::q_lambda::QLambdaConfig;
use crate::{Error, Result};

/// How the basis policies of an experiment are made (`learner train-basis`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BasisConfig {
    /// `rbf-q` for the car domains (Q(lambda)); Hybrid Control always uses `lqr`.
    pub kind: BasisKind,
    pub q_lambda: QLambdaConfig,
    /// Seeded episodes over which each basis policy is evaluated.
    pub evaluation_episodes: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BasisKind {
    RbfQ,
    Lqr,
}

impl Default for BasisConfig {
    fn default() -> Self {
        BasisConfig {
            kind: BasisKind::RbfQ,
            q_lambda: QLambdaConfig::default(),
            evaluation_episodes: 200,
        }
    }
}

/// A whole experiment file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The run's seed: every random draw of the run derives from it.
    #[serde(default)]
    pub seed: u64,
    pub domain: DomainConfig,
    #[serde(default)]
    pub basis: BasisConfig,
}

impl ExperimentConfig {
    /// Parses TOML text; `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let cfg: ExperimentConfig = toml::from_str(text).map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.validate().map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(cfg)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::io(format!("reading config {}", path.display()), e))?;
        Self::from_toml(&text, path)
    }

    pub fn validate(&self) -> Result<()> {
        self.domain.validate()?;
        self.basis.q_lambda.validate("basis.q_lambda")?;
        if self.basis.evaluation_episodes == 0 {
            return Err(Error::invalid(
                "basis.evaluation_episodes",
                "must be positive",
            ));
        }
        Ok(())
    }

    /// The config as TOML, with every default written out (the run's resolved config).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configs serialise to TOML")
    }
}

/// Writes `bytes` to `path` so that a reader sees the old file or the new one, never a
/// torn one: write a temp file beside it, fsync, rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let io = |what: &str, e| Error::io(format!("{what} {}", path.display()), e);
    let mut file = std::fs::File::create(&tmp).map_err(|e| io("creating a temp file for", e))?;
    file.write_all(bytes).map_err(|e| io("writing", e))?;
    file.sync_all().map_err(|e| io("syncing", e))?;
    drop(file);
    std::fs::rename(&tmp, path).map_err(|e| io("renaming into place", e))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
