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

use metapolicy_common::config::PolicyKind;
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::policies::random::RandomParameters;

use crate::error::Result;
use crate::experiment::Experiment;
use crate::run::BasisPolicies;
use crate::stop::Stop;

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
