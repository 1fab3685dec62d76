//! Reading a config: parse the TOML, check every value, and make every path in it
//! absolute, so that nothing downstream of `load` sees a relative path.

use std::path::{Path, PathBuf};

use super::{ExperimentConfig, Overrides};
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

/// Serde's type names in words a config's reader knows ("expected usize" -> "expected
/// a whole number, 0 or more").
pub(crate) fn in_words(message: &str) -> String {
    let mut text = message.to_string();
    for (rust, words) in [
        ("usize", "a whole number, 0 or more"),
        ("u64", "a whole number, 0 or more"),
        ("u32", "a whole number, 0 or more"),
        ("i64", "a whole number"),
        ("f64", "a number"),
    ] {
        text = text.replace(&format!("expected {rust}"), &format!("expected {words}"));
    }
    text
}

impl ExperimentConfig {
    /// Parses TOML text; `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let cfg: ExperimentConfig = toml::from_str(text).map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: in_words(&redact_secrets(&e.to_string())),
        })?;
        cfg.validate().map_err(|e| Error::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(cfg)
    }

    /// Reads, checks and resolves a config file: every relative path in it
    /// (`basis.files`, `basis.from`, `service.tls.*`, and the words of an external
    /// domain's `command` that begin with `./` or `../`) is made absolute against the
    /// file's directory, and `run.dir` and `run.basis_cache` against the current
    /// directory, their defaults (`runs/<file stem>-<hash>-seed<seed>`, `runs/basis-cache`)
    /// filled in. Nothing downstream sees a relative path.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &Overrides::default())
    }

    /// [`Self::load`] with command-line overrides applied to the file's TOML first:
    /// the file must be a valid config by itself, and each override is checked as it
    /// is applied, so an error names the override (or the file) at fault.
    pub fn load_with(path: &Path, overrides: &Overrides) -> Result<Self> {
        let text = crate::files::read_bounded_text(path, "config")?;
        let mut cfg = Self::from_toml(&text, path)?;
        if !overrides.is_empty() {
            let mut table: toml::Table = toml::from_str(&text).map_err(|e| Error::Config {
                path: path.to_path_buf(),
                message: redact_secrets(&e.to_string()),
            })?;
            let read = |t: &toml::Table| -> std::result::Result<ExperimentConfig, String> {
                let cfg: ExperimentConfig = toml::Value::Table(t.clone())
                    .try_into()
                    .map_err(|e: toml::de::Error| in_words(&redact_secrets(e.message())))?;
                cfg.validate().map_err(|e| e.to_string())?;
                Ok(cfg)
            };
            overrides
                .apply(&mut table, |t| read(t).map(|_| ()))
                .map_err(|e| Error::Config {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })?;
            cfg = read(&table).map_err(|message| Error::Config {
                path: path.to_path_buf(),
                message,
            })?;
        }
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
        if let crate::domains::DomainConfig::External(external) = &mut self.domain {
            // A program named bare (`python3`) is looked up on PATH, as a shell would;
            // a script beside the config is written `./` or `../` (for the learner's
            // own workers: remote ones run what their operator names).
            for word in &mut external.command {
                if word.starts_with("./") || word.starts_with("../") {
                    *word = lexically_joined(&config_dir, word)
                        .to_string_lossy()
                        .into_owned();
                }
            }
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
            None => PathBuf::from("runs").join(format!(
                "{stem}-{:08x}-seed{}",
                // The seeds of one config share the hash.
                crate::files::fnv1a(
                    ExperimentConfig {
                        seed: 0,
                        ..self.clone()
                    }
                    .results_toml()
                    .as_bytes()
                ) as u32,
                self.seed
            )),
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

    /// What decides a run's results, as TOML: the config less where the run writes
    /// (`[run]`), how it serves workers (`[service]`, an external domain's
    /// `environment` name), and the thread counts, memory limit and checkpoint interval (results are bit-identical for any of them). Two runs
    /// whose results tables agree are the same run, whatever their seeds' directories.
    pub fn results_toml(&self) -> String {
        let mut cfg = self.clone();
        cfg.run = Default::default();
        cfg.service = Default::default();
        let defaults = super::TrainConfig::default();
        cfg.train.local_workers = defaults.local_workers;
        cfg.train.update_threads = defaults.update_threads;
        cfg.train.memory_limit_gib = defaults.memory_limit_gib;
        cfg.train.checkpoint_every = defaults.checkpoint_every;
        // What remote workers call the server, not what it computes.
        if let crate::domains::DomainConfig::External(external) = &mut cfg.domain {
            external.environment = None;
        }
        cfg.to_toml()
    }
}

/// `dir` joined with `relative`, every `.` and `..` taken away by name (links are not
/// followed; `dir` may hold some too, as a config reached as `a/../b.toml` does), so
/// that one script reached from two config directories is one path.
fn lexically_joined(dir: &Path, relative: &str) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for part in dir.join(relative).components() {
        match part {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::lexically_joined;
    use std::path::Path;

    #[test]
    fn a_script_beside_the_config_has_one_path_however_the_config_was_reached() {
        for dir in ["/w/configs", "/w/configs/highway/..", "/w/./configs/"] {
            assert_eq!(
                lexically_joined(Path::new(dir), "../python/x.py"),
                Path::new("/w/python/x.py"),
                "{dir}"
            );
        }
        assert_eq!(
            lexically_joined(Path::new("/w/configs"), "./x.py"),
            Path::new("/w/configs/x.py")
        );
    }
}
