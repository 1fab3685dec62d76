//! The basis cache: `<cache>/<hash of the domain and basis config>/` holds the
//! policy files a recipe made, their index (`policies.txt`), the key they were made
//! for (`key.toml`) and how they measured (`summary.json`). Every seed of an
//! experiment shares one entry, and runs started together wait for the one that is
//! making it (a file lock) instead of making it twice.

use std::path::Path;

use metapolicy_common::config::{BasisConfig, ExperimentConfig};
use metapolicy_common::domains::DomainConfig;
use metapolicy_common::files::write_atomically;
use metapolicy_common::policies::file::PolicyFile;
use serde::Serialize;
use tracing::{info, warn};

use crate::error::{Error, Result};
use crate::run::BasisPolicies;
use crate::stop::Stop;

/// The policies of a cache entry, checked against what `cfg`'s recipe makes: the
/// same names in the same order, each a valid policy that fits the domain.
fn load_entry(cfg: &ExperimentConfig, dir: &Path, index: &Path) -> Result<Vec<PolicyFile>> {
    let names = metapolicy_common::files::read_bounded_text(index, "basis cache index")?;
    let names: Vec<&str> = names.lines().collect();
    let expected: Vec<String> = cfg
        .domain
        .basis_recipe()
        .map(|r| {
            r.policies
                .into_iter()
                .map(|p| format!("{}.policy.json", p.name))
                .collect()
        })
        .unwrap_or_default();
    if names != expected {
        return Err(Error::File {
            path: index.to_path_buf(),
            message: format!("lists {names:?}, the recipe makes {expected:?}"),
        });
    }
    let domain = cfg.domain.build()?;
    names
        .iter()
        .map(|n| {
            let file = PolicyFile::load(&dir.join(n))?;
            let policy = file.build()?;
            policy.fits(domain.as_ref()).map_err(|misfit| {
                metapolicy_common::Error::PolicyMismatch {
                    policy: file.name.clone(),
                    kind: file.policy.kind(),
                    domain: domain.name().to_string(),
                    misfit,
                }
            })?;
            Ok(file)
        })
        .collect()
}

/// The name of `cfg`'s basis set: the hash of its domain and basis config (the
/// basis training seed included), which is also its cache entry's directory.
pub fn basis_set(cfg: &ExperimentConfig) -> Result<String> {
    let text = key_text(cfg)?;
    Ok(format!(
        "{:016x}",
        metapolicy_common::files::fnv1a(text.as_bytes())
    ))
}

/// The text the basis set's name hashes (kept as the entry's `key.toml`).
pub(super) fn key_text(cfg: &ExperimentConfig) -> Result<String> {
    // The run seed is not part of the key: basis training depends on the basis seed
    // alone, so every meta-policy seed shares one set of basis policies.
    #[derive(Serialize)]
    struct Key<'a> {
        domain: &'a DomainConfig,
        basis: &'a BasisConfig,
    }
    // Distractors are not trained: the same trained policies serve every count.
    let basis = BasisConfig {
        distractors: 0,
        ..cfg.basis.clone()
    };
    let text = toml::to_string(&Key {
        domain: &cfg.domain,
        basis: &basis,
    })
    .map_err(|e| Error::parse("encoding the basis cache key", e))?;
    Ok(text)
}

/// The basis policies of `cfg`: from the cache when an earlier run made them with the
/// same domain and basis config, else made now and stored there.
pub fn load_or_train(cfg: &ExperimentConfig, cache: &Path, stop: &Stop) -> Result<BasisPolicies> {
    let dir = cache.join(basis_set(cfg)?);
    let index = dir.join("policies.txt");
    std::fs::create_dir_all(&dir)
        .map_err(|e| Error::io(format!("creating basis cache {}", dir.display()), e))?;
    let lock_path = dir.join(".lock");
    let lock = std::fs::File::create(&lock_path)
        .map_err(|e| Error::io(format!("creating {}", lock_path.display()), e))?;
    let locking = |e| Error::io(format!("locking basis cache {}", dir.display()), e);
    match lock.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            info!(dir = %dir.display(), "another run is making these basis policies: waiting for it");
            lock.lock().map_err(locking)?;
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(locking(e)),
    }
    let summary = Some(dir.join("summary.json"));
    if index.exists() {
        match load_entry(cfg, &dir, &index) {
            Ok(files) => {
                info!(dir = %dir.display(), "loaded cached basis policies");
                return Ok(BasisPolicies { files, summary });
            }
            Err(why) => warn!(
                dir = %dir.display(),
                "the cached basis policies are damaged ({why}): training them again"
            ),
        }
    }
    info!(dir = %dir.display(), "training basis policies (not cached yet)");
    let files = super::train::train_and_save(cfg, &dir, stop)?;
    std::fs::write(dir.join("key.toml"), key_text(cfg)?)
        .map_err(|e| Error::io(format!("writing {}", dir.join("key.toml").display()), e))?;
    let names: Vec<String> = files
        .iter()
        .map(|f| format!("{}.policy.json", f.name))
        .collect();
    write_atomically(&index, names.join("\n").as_bytes())?;
    Ok(BasisPolicies { files, summary })
}
