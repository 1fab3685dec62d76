//! The basis policies of a meta-policy experiment, obtained in one of three ways:
//!
//! - `[basis] files = [...]`: policy files given by the user;
//! - `[basis] from = "other.toml"`: the basis policies of another experiment (e.g. the
//!   same policies under another reward shaping);
//! - otherwise the experiment's own: from the basis cache ([`cache`]), or made now by
//!   the domain's recipe ([`train`]) and stored there.
//!
//! An external domain's server may offer basis policies of its own: they come first
//! (as `environment` policy files, which name their place in the server's list),
//! then `[basis] files`.
//!
//! `basis.distractors` random policies are appended after them.

pub mod cache;
pub mod train;
mod trainers;

use metapolicy_common::config::{ExperimentConfig, PolicyKind};
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::policies::random::RandomParameters;

use crate::error::Result;
use crate::experiment::Experiment;
use crate::run::BasisPolicies;
use crate::stop::Stop;

/// The name of the basis set `experiment` composes (none for a new-policy
/// experiment), whatever the checkout's path: for `basis.from` the other
/// experiment's cache entry, for `basis.files` the hash of the files' bytes, else
/// its own cache entry (`cache::basis_set`). (The run's own config holds
/// `basis.from` and `basis.files` as absolute paths, so its key would name the
/// directory the configs were read from.)
pub fn set_name(experiment: &Experiment) -> Result<Option<String>> {
    let cfg = &experiment.config;
    if cfg.train.policy != PolicyKind::Meta {
        return Ok(None);
    }
    if let Some(source) = &experiment.basis_from {
        return cache::basis_set(source).map(Some);
    }
    if cfg.basis.files.is_empty() {
        return cache::basis_set(cfg).map(Some);
    }
    let mut bytes = cache::key_text(&ExperimentConfig {
        basis: metapolicy_common::config::BasisConfig {
            files: Vec::new(),
            ..cfg.basis.clone()
        },
        ..cfg.clone()
    })?
    .into_bytes();
    for f in &cfg.basis.files {
        let file = std::fs::read(f)
            .map_err(|e| crate::error::Error::io(format!("reading {}", f.display()), e))?;
        bytes.extend_from_slice(&file);
    }
    Ok(Some(format!(
        "{:016x}",
        metapolicy_common::files::fnv1a(&bytes)
    )))
}

/// The basis policies of `experiment` (none for a new-policy experiment), made and
/// cached on a miss; a stop asked for while they are made ends that (nothing is
/// cached half-made). (Their type, [`BasisPolicies`], lives with the run that takes
/// them, so that `run` need not import this module, which trains through `run`.)
pub fn obtain(experiment: &Experiment, stop: &Stop) -> Result<BasisPolicies> {
    let cfg = &experiment.config;
    if cfg.train.policy != PolicyKind::Meta {
        return Ok(BasisPolicies::default());
    }
    let mut set = if let Some(offered) = cfg.domain.offered_basis()? {
        let mut files = offered;
        for f in &cfg.basis.files {
            files.push(PolicyFile::load(f)?);
        }
        BasisPolicies {
            files,
            summary: None,
        }
    } else if let Some(source) = &experiment.basis_from {
        cache::load_or_train(source, &experiment.basis_cache, stop)?
    } else if cfg.basis.files.is_empty() {
        cache::load_or_train(cfg, &experiment.basis_cache, stop)?
    } else {
        let files = cfg
            .basis
            .files
            .iter()
            .map(|f| PolicyFile::load(f))
            .collect::<metapolicy_common::Result<_>>()?;
        BasisPolicies {
            files,
            summary: None,
        }
    };
    if cfg.basis.distractors > 0 {
        let domain = cfg.domain.build()?;
        for k in 0..cfg.basis.distractors {
            set.files.push(PolicyFile::new(
                format!("random-{k}"),
                domain.obs_dim(),
                domain.action_space().clone(),
                PolicyParameters::Random(RandomParameters {}),
            ));
        }
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's shaping configs, copied into `dir`.
    fn shaping_configs(dir: &std::path::Path) -> Experiment {
        let configs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper");
        for name in ["car_sd_v1_meta.toml", "car_sd_shaping_constant_meta.toml"] {
            std::fs::copy(configs.join(name), dir.join(name)).unwrap();
        }
        Experiment::load(&dir.join("car_sd_shaping_constant_meta.toml")).unwrap()
    }

    #[test]
    fn a_basis_set_is_named_alike_wherever_the_configs_are() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let (here, there) = (shaping_configs(a.path()), shaping_configs(b.path()));
        // The runs' own configs name their directories; the set's name does not.
        assert_ne!(here.config.basis.from, there.config.basis.from);
        let name = set_name(&here).unwrap().unwrap();
        assert_eq!(Some(name.clone()), set_name(&there).unwrap());
        // And it is the set the `from` experiment trains and caches.
        let source = Experiment::load(&a.path().join("car_sd_v1_meta.toml")).unwrap();
        assert_eq!(Some(name), set_name(&source).unwrap());
    }

    #[test]
    fn policy_files_name_their_set_by_their_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let source = shaping_configs(dir.path());
        let mut cfg = source.config.clone();
        cfg.basis.from = None;
        let file = dir.path().join("a.json");
        std::fs::write(&file, b"{\"first\": 1}").unwrap();
        cfg.basis.files = vec![file.clone()];
        let with_files = Experiment::derived("files", cfg).unwrap();
        let before = set_name(&with_files).unwrap();
        std::fs::write(&file, b"{\"second\": 2}").unwrap();
        assert_ne!(before, set_name(&with_files).unwrap());
    }
}
