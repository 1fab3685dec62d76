//! What a run will hold, estimated from its config before anything large is
//! allocated: a network of 16 layers of 4,096 units or a GRU of 4,096 is valid key by
//! key, and once allocated gigabytes before anything said so. Two limits:
//!
//! - memory: the network's copies (the TRPO update's vectors, the checkpoint's
//!   text) and the batch (`batch_size` steps: each step's record and the network's
//!   per-step caches) must fit `train.memory_limit_gib`, by default half of this
//!   machine's memory. The last episode's overshoot is not counted: a horizon of
//!   10^7 steps is valid, and episodes end long before it in every domain here; a
//!   run whose episodes do last that long holds them;
//! - files: the checkpoint and the policy file, JSON at ~21 bytes a parameter, must
//!   stay under [`MAX_FILE_BYTES`], the most a run reads back, or the run could never
//!   be resumed or evaluated.
//!
//! The estimate is coarse on purpose (within a factor of ~2 of what was measured);
//! what it must do is refuse, naming the keys, what cannot fit.

use crate::config::ExperimentConfig;
use crate::files::MAX_FILE_BYTES;
use crate::policies::network::Architecture;
use crate::{Error, Result};

/// Bytes of a checkpoint per parameter (measured: 21.2 on a GRU of 7.8 M).
const FILE_BYTES_PER_PARAMETER: u64 = 24;
/// Vectors of the network's size that a run holds at once: its parameters and the
/// update's (gradient, conjugate-gradient and line-search vectors, one partial sum
/// per shard), plus the checkpoint's text.
const PARAMETER_COPIES: u64 = 24;

const GIB: f64 = (1u64 << 30) as f64;

/// The estimate for one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    /// The key that sizes the network (`train.gru_hidden` or `train.hidden_sizes`).
    pub network_key: &'static str,
    pub parameters: u64,
    /// The network's share, bytes.
    pub network_bytes: u64,
    /// The largest batch's share, bytes.
    pub batch_bytes: u64,
}

impl Footprint {
    /// The footprint of a run of `architecture` on batches of `batch` steps.
    pub fn of(architecture: &Architecture, batch: usize) -> Self {
        let parameters = architecture.build().parameter_count() as u64;
        let (obs, per_step_cache) = match architecture {
            Architecture::CategoricalMlp {
                obs_dim,
                hidden,
                choices,
            } => (*obs_dim, 2 * hidden.iter().sum::<usize>() + 2 * choices),
            Architecture::CategoricalGru {
                obs_dim,
                hidden,
                choices,
            } => (*obs_dim, 10 * hidden + 2 * (obs_dim + choices)),
            Architecture::GaussianMlp {
                obs_dim,
                hidden,
                dim,
                ..
            } => (*obs_dim, 2 * hidden.iter().sum::<usize>() + 4 * dim),
        };
        // A step's record (observation twice: trajectory and batch; position, action,
        // reward, flags, advantages) and the update's caches of it.
        let per_step = 8 * (2 * obs + 12 + per_step_cache) as u64;
        let network_key = match architecture {
            Architecture::CategoricalGru { .. } => "train.gru_hidden",
            _ => "train.hidden_sizes",
        };
        Footprint {
            network_key,
            parameters,
            network_bytes: parameters * 8 * PARAMETER_COPIES,
            batch_bytes: (batch as u64).saturating_mul(per_step),
        }
    }

    /// Refuses a run that would not fit `limit_gib` of memory, or whose files would
    /// not be read back; the error names the keys to change.
    pub fn check(&self, limit_gib: f64) -> Result<()> {
        let files = self.parameters * FILE_BYTES_PER_PARAMETER;
        if files > MAX_FILE_BYTES {
            return Err(Error::invalid(
                self.network_key,
                format!(
                    "a network of {} parameters makes checkpoints and policy files of ~{} MiB, \
                     past the {} MiB a run reads back (at most ~{} parameters)",
                    self.parameters,
                    files >> 20,
                    MAX_FILE_BYTES >> 20,
                    MAX_FILE_BYTES / FILE_BYTES_PER_PARAMETER
                ),
            ));
        }
        let total = (self.network_bytes + self.batch_bytes) as f64 / GIB;
        if total > limit_gib {
            let (network, batch) = (
                self.network_bytes as f64 / GIB,
                self.batch_bytes as f64 / GIB,
            );
            let keys = if network >= batch {
                self.network_key
            } else {
                "train.batch_size"
            };
            return Err(Error::invalid(
                keys,
                format!(
                    "the run would need ~{total:.1} GiB (the network's {} parameters ~{network:.1} \
                     GiB, the batch ~{batch:.1} GiB), more than the limit of \
                     {limit_gib:.2} GiB (train.memory_limit_gib; by default half this \
                     machine's memory)",
                    self.parameters
                ),
            ));
        }
        Ok(())
    }
}

/// `cfg`'s limit: `train.memory_limit_gib`, else half of this machine's memory (8 GiB
/// where /proc/meminfo cannot be read).
pub fn memory_limit_gib(cfg: &ExperimentConfig) -> f64 {
    cfg.train
        .memory_limit_gib
        .unwrap_or_else(|| machine_memory_gib().map_or(8.0, |m| m / 2.0))
}

/// MemTotal of /proc/meminfo, in GiB.
fn machine_memory_gib() -> Option<f64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / (1u64 << 20) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gru(hidden: usize) -> Architecture {
        Architecture::CategoricalGru {
            obs_dim: 4,
            hidden,
            choices: 9,
        }
    }

    #[test]
    fn the_papers_networks_fit_and_huge_ones_are_refused_naming_the_keys() {
        let mlp = Architecture::CategoricalMlp {
            obs_dim: 4,
            hidden: vec![32, 32],
            choices: 2,
        };
        Footprint::of(&mlp, 4000).check(1.0).unwrap();
        Footprint::of(&gru(32), 4000).check(1.0).unwrap();
        // A GRU of 4,096: 50 M parameters, files of ~1.2 GiB.
        let e = Footprint::of(&gru(4096), 1000)
            .check(12.0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("train.gru_hidden") && e.contains("MiB a run reads back"),
            "{e}"
        );
        // 16 layers of 4,096: ~250 M parameters.
        let deep = Architecture::CategoricalMlp {
            obs_dim: 4,
            hidden: vec![4096; 16],
            choices: 9,
        };
        assert!(Footprint::of(&deep, 1000).check(12.0).is_err());
        // Within the file limit, but not the memory the user allows.
        let e = Footprint::of(&gru(1500), 1000)
            .check(1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("more than the limit of 1.00 GiB"), "{e}");
        // A batch of 10^8 steps.
        let e = Footprint::of(&mlp, 100_000_000)
            .check(1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("train.batch_size"), "{e}");
    }

    #[test]
    fn the_estimate_counts_the_networks_parameters() {
        let f = Footprint::of(&gru(32), 1);
        assert_eq!(f.parameters, gru(32).build().parameter_count() as u64);
        assert_eq!(f.network_bytes, f.parameters * 8 * PARAMETER_COPIES);
    }
}
