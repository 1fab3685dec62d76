//! Reading a config: parse the TOML, check every value, and make every path in it
//! absolute, so that nothing downstream of `load` sees a relative path.

use std::path::{Path, PathBuf};

use super::ExperimentConfig;
use crate::{Error, Result};

/// A TOML error quotes the offending source line (`5 | token = s3cret`); whatever
/// follows a key there is cut out of the message, so a malformed secret (a token in
/// any spelling or form) never reaches a terminal or a log.
fn redact_secrets(message: &str) -> String {
    message
        .lines()
        .map(|line| match line.split_once(" | ") {
            Some((number, source))
                if !number.trim().is_empty()
                    && number.trim().chars().all(|c| c.is_ascii_digit()) =>
            {
                let shown = match source.split_once('=') {
                    Some((key, _)) => format!("{key}= <redacted>"),
                    None => match source.split_whitespace().next() {
                        Some(word) => format!("{word} <redacted>"),
                        None => String::new(),
                    },
                };
                format!("{number} | {shown}")
            }
            _ => line.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

impl ExperimentConfig {
    /// Parses TOML text; `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let cfg: ExperimentConfig = toml::from_str(text).map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: redact_secrets(&e.to_string()),
        })?;
        cfg.validate().map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(cfg)
    }

    /// Reads, checks and resolves a config file: every relative path in it
    /// (`basis.files`, `basis.from`, `service.tls.*`) is made absolute against the
    /// file's directory, and `run.dir` and `run.basis_cache` against the current
    /// directory, their defaults (`runs/<file stem>-seed<seed>`, `runs/basis-cache`)
    /// filled in. Nothing downstream sees a relative path.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::files::read_bounded_text(path, "config")?;
        let mut cfg = Self::from_toml(&text, path)?;
        cfg.resolve_paths(path).map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(cfg)
    }

    /// Makes every path of a config read from `path` absolute (see [`Self::load`]).
    pub fn resolve_paths(&mut self, path: &Path) -> Result<()> {
        let here = |p: &Path, key: &str| -> Result<PathBuf> {
            if p.as_os_str().is_empty() {
                return Err(Error::invalid(key, "must not be empty"));
            }
            std::path::absolute(p).map_err(|e| Error::io(format!("resolving `{key}`"), e))
        };
        let config_dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => here(p, "the config's directory")?,
            _ => here(Path::new("."), "the current directory")?,
        };
        let beside = |p: &Path, key: &str| -> Result<PathBuf> {
            if p.as_os_str().is_empty() {
                return Err(Error::invalid(key, "must not be empty"));
            }
            Ok(config_dir.join(p))
        };
        for f in &mut self.basis.files {
            *f = beside(f, "basis.files")?;
        }
        if let Some(from) = &mut self.basis.from {
            *from = beside(from, "basis.from")?;
        }
        if let Some(tls) = &mut self.service.tls {
            tls.cert = beside(&tls.cert, "service.tls.cert")?;
            tls.key = beside(&tls.key, "service.tls.key")?;
            if let Some(ca) = &mut tls.client_ca {
                *ca = beside(ca, "service.tls.client_ca")?;
            }
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        let dir = match &self.run.dir {
            Some(d) => d.clone(),
            None => PathBuf::from("runs").join(format!("{stem}-seed{}", self.seed)),
        };
        self.run.dir = Some(here(&dir, "run.dir")?);
        let cache = match &self.run.basis_cache {
            Some(c) => c.clone(),
            None => PathBuf::from("runs/basis-cache"),
        };
        self.run.basis_cache = Some(here(&cache, "run.basis_cache")?);
        Ok(())
    }

    /// The config as TOML, with every default written out (the run's resolved config).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("configs serialise to TOML")
    }
}
