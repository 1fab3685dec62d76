//! The policy file: a self-describing, versioned JSON document (kind + parameters).
//!
//! ```json
//! { "format": "metapolicy-policy", "version": 1, "name": "car-sd-d1",
//!   "obs_dim": 4, "action_space": { "type": "discrete", "n": 9 },
//!   "policy": { "kind": "rbf-q", ... }, "metadata": { ... } }
//! ```
//! A learner loads these and ships their bytes to workers, so a worker needs no files
//! of its own. Floats round-trip exactly (serde_json's `float_roundtrip`), so a shipped
//! policy acts bit-identically to the saved one.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::Policy;
use super::lqr::{LqrParameters, LqrPolicy};
use super::network::{NetworkParameters, NetworkPolicy};
use super::offered::{OfferedParameters, OfferedPolicy};
use super::random::{RandomParameters, RandomPolicy};
use super::rbf_q::{RbfQParameters, RbfQPolicy};
use crate::domains::ActionSpace;
use crate::{Error, Result};

pub const FORMAT: &str = "metapolicy-policy";
pub const VERSION: u32 = 1;

/// A policy's parameters, tagged by its kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PolicyParameters {
    RbfQ(RbfQParameters),
    Lqr(LqrParameters),
    Random(RandomParameters),
    Trpo(NetworkParameters),
    /// One of an external domain's own basis policies, computed by its server.
    Environment(OfferedParameters),
}

impl PolicyParameters {
    pub fn kind(&self) -> &'static str {
        match self {
            PolicyParameters::RbfQ(_) => "rbf-q",
            PolicyParameters::Lqr(_) => "lqr",
            PolicyParameters::Random(_) => "random",
            PolicyParameters::Trpo(_) => "trpo",
            PolicyParameters::Environment(_) => "environment",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyFile {
    pub format: String,
    pub version: u32,
    /// A human name (`car-sd-d1`, `hybrid-lqr-3`, ...).
    pub name: String,
    pub obs_dim: usize,
    pub action_space: ActionSpace,
    pub policy: PolicyParameters,
    /// Free-form provenance: what it was trained on, how well it did.
    #[serde(default)]
    pub metadata: serde_json::Value,
    /// FNV-1a of the file's JSON without this field, written by [`to_bytes`]
    /// (`Self::to_bytes`) and checked by [`from_bytes`](Self::from_bytes) wherever a
    /// file is read back (basis cache, `--resume`, `learner eval`, a report's reuse,
    /// a worker): a negated weight is an error, not a different policy. Integrity
    /// against accidents and edits by mistake, not authentication. `None` in memory
    /// and in files of older releases.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checksum: Option<u64>,
}

impl PolicyFile {
    pub fn new(
        name: impl Into<String>,
        obs_dim: usize,
        action_space: ActionSpace,
        policy: PolicyParameters,
    ) -> Self {
        PolicyFile {
            format: FORMAT.into(),
            version: VERSION,
            name: name.into(),
            obs_dim,
            action_space,
            policy,
            metadata: serde_json::Value::Null,
            checksum: None,
        }
    }

    /// Parses and checks a policy file's bytes; `origin` names it in errors.
    pub fn from_bytes(bytes: &[u8], origin: &Path) -> Result<Self> {
        let err = |message: String| Error::PolicyFile {
            path: origin.to_path_buf(),
            message,
        };
        // Read the envelope first, so a file of another format or version says so
        // rather than failing on some field deep inside.
        #[derive(Deserialize)]
        struct Envelope {
            format: Option<String>,
            version: Option<u32>,
        }
        let envelope: Envelope = serde_json::from_slice(bytes)
            .map_err(|e| err(format!("not a valid policy file ({e})")))?;
        if envelope.format.as_deref() != Some(FORMAT) {
            return Err(err(format!(
                "`format` is {:?}, expected \"{FORMAT}\"",
                envelope.format
            )));
        }
        if envelope.version != Some(VERSION) {
            return Err(err(format!(
                "`version` is {:?}; this build reads version {VERSION}",
                envelope.version
            )));
        }
        let mut file: PolicyFile = serde_json::from_slice(bytes).map_err(|e| err(e.to_string()))?;
        if let Some(sum) = file.checksum.take()
            && !crate::files::signed_json_matches(bytes, sum)
            && sum != file.content_hash()
        {
            return Err(err(
                "its checksum does not match its content (the file was changed or damaged)".into(),
            ));
        }
        file.build().map_err(|e| match e {
            Error::PolicyFile { message, .. } => err(message),
            other => other,
        })?;
        Ok(file)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::files::read_bounded(path, "policy file")?;
        Self::from_bytes(&bytes, path)
    }

    /// The file's JSON, with its checksum.
    pub fn to_bytes(&self) -> Vec<u8> {
        if self.checksum.is_some() {
            return PolicyFile {
                checksum: None,
                ..self.clone()
            }
            .to_bytes();
        }
        crate::files::signed_json(self).expect("policy files serialise")
    }

    /// FNV-1a of the JSON of this file without its checksum (for a file whose text
    /// is not as `to_bytes` laid it out).
    fn content_hash(&self) -> u64 {
        let unsigned = PolicyFile {
            checksum: None,
            ..self.clone()
        };
        crate::files::fnv1a(&serde_json::to_vec(&unsigned).expect("policy files serialise"))
    }

    /// Writes the file atomically (temp file, fsync, rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::files::write_atomically(path, &self.to_bytes())
    }

    /// The policy, after checking the parameters agree with the declared shape.
    pub fn build(&self) -> Result<Box<dyn Policy>> {
        let err = |message: String| Error::PolicyFile {
            path: PathBuf::from(&self.name),
            message,
        };
        let invalid = |e: super::InvalidParameters| err(e.0);
        let policy: Box<dyn Policy> = match &self.policy {
            PolicyParameters::RbfQ(p) => {
                Box::new(RbfQPolicy::from_parameters(p.clone()).map_err(invalid)?)
            }
            PolicyParameters::Lqr(p) => Box::new(LqrPolicy::from_parameters(p).map_err(invalid)?),
            PolicyParameters::Random(_) => {
                Box::new(RandomPolicy::new(self.obs_dim, self.action_space.clone()))
            }
            PolicyParameters::Trpo(p) => {
                Box::new(NetworkPolicy::from_parameters(p).map_err(invalid)?)
            }
            PolicyParameters::Environment(p) => Box::new(OfferedPolicy::new(
                p.index,
                self.name.clone(),
                self.obs_dim,
                self.action_space.clone(),
            )),
        };
        if policy.obs_dim() != self.obs_dim {
            return Err(err(format!(
                "declares obs_dim {} but its {} parameters observe {}",
                self.obs_dim,
                self.policy.kind(),
                policy.obs_dim()
            )));
        }
        let same_shape = match (policy.action_space(), &self.action_space) {
            (ActionSpace::Discrete { n: a }, ActionSpace::Discrete { n: b }) => a == b,
            (ActionSpace::Continuous { dim: a, .. }, ActionSpace::Continuous { dim: b, .. }) => {
                a == b
            }
            _ => false,
        };
        if !same_shape {
            return Err(err(format!(
                "declares action space {:?} but its parameters act in {:?}",
                self.action_space,
                policy.action_space()
            )));
        }
        Ok(policy)
    }
}
