//! The range of every config value; each error names its dotted key.

use super::{BasisKind, ExperimentConfig, InitKind, PolicyKind, TrpoBasisConfig};
use crate::domains::{DomainConfig, check};
use crate::networks::NetworkKind;
use crate::{Error, Result};

/// `1 <= v <= max`, naming `key`: every count has a ceiling that keeps the work (and
/// the memory it takes) finite.
fn count(key: &str, v: usize, max: usize) -> Result<()> {
    if (1..=max).contains(&v) {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            format!("must be between 1 and {max}, got {v}"),
        ))
    }
}

/// Most steps in a batch, iterations in a run, units in a layer.
const MAX_BATCH: usize = 100_000_000;
const MAX_ITERATIONS: usize = 10_000_000;
const MAX_UNITS: usize = 4096;

impl TrpoBasisConfig {
    fn validate(&self, key: &str) -> Result<()> {
        count(
            &format!("{key}.iterations"),
            self.iterations,
            MAX_ITERATIONS,
        )?;
        count(&format!("{key}.batch_size"), self.batch_size, MAX_BATCH)?;
        check::positive(key, "step_size", self.step_size)?;
        check::probability(key, "exploring_starts", self.exploring_starts)
    }
}

impl ExperimentConfig {
    pub fn validate(&self) -> Result<()> {
        self.domain.validate()?;
        self.basis.q_lambda.validate("basis.q_lambda")?;
        self.basis.trpo.validate("basis.trpo")?;
        if self.basis.kind == BasisKind::Trpo && matches!(self.domain, DomainConfig::Hybrid(_)) {
            return Err(Error::invalid(
                "basis.kind",
                "\"trpo\" is for the car domains; Hybrid Control's basis policies are the LQR gains of its models",
            ));
        }
        count(
            "basis.evaluation_episodes",
            self.basis.evaluation_episodes,
            1_000_000,
        )?;
        if self.basis.distractors > 1000 {
            return Err(Error::invalid(
                "basis.distractors",
                format!("at most 1000, got {}", self.basis.distractors),
            ));
        }
        count(
            "compare.estimator_rollouts",
            self.compare.estimator_rollouts,
            100_000,
        )?;
        count("compare.ucb_episodes", self.compare.ucb_episodes, 1_000_000)?;
        self.validate_training()?;
        self.validate_initialisation()
    }

    /// `train.init`, `[train.bandit]` and `[train.fine_tune]`.
    fn validate_initialisation(&self) -> Result<()> {
        let t = &self.train;
        if t.init == InitKind::Bandit {
            if t.policy != PolicyKind::Meta {
                return Err(Error::invalid(
                    "train.init",
                    "\"bandit\" picks among basis policies: it needs train.policy = \"meta\"",
                ));
            }
            count("train.bandit.steps", t.bandit.steps, MAX_BATCH)?;
            let p = t.bandit.probability;
            if !(p > 0.0 && p < 1.0) {
                return Err(Error::invalid(
                    "train.bandit.probability",
                    format!(
                        "must lie strictly between 0 and 1 (the other basis policies keep the rest), got {p}"
                    ),
                ));
            }
        }
        if t.init == InitKind::Distilled && t.policy != PolicyKind::New {
            return Err(Error::invalid(
                "train.init",
                "\"distilled\" is the new policy that fine-tuning distils; it needs train.policy = \"new\"",
            ));
        }
        if let Some(f) = &t.fine_tune {
            if t.policy != PolicyKind::Meta {
                return Err(Error::invalid(
                    "train.fine_tune",
                    "fine-tunes a meta-policy's composite: it needs train.policy = \"meta\"",
                ));
            }
            count("train.fine_tune.iterations", f.iterations, MAX_ITERATIONS)?;
            count("train.fine_tune.distill_steps", f.distill_steps, MAX_BATCH)?;
            count(
                "train.fine_tune.distill_epochs",
                f.distill_epochs,
                1_000_000,
            )?;
            check::positive("train.fine_tune", "learning_rate", f.learning_rate)?;
        }
        Ok(())
    }

    fn validate_training(&self) -> Result<()> {
        let t = &self.train;
        let counts = [
            ("train.iterations", t.iterations, MAX_ITERATIONS),
            ("train.batch_size", t.batch_size, MAX_BATCH),
            ("train.gru_hidden", t.gru_hidden, MAX_UNITS),
            ("train.checkpoint_every", t.checkpoint_every, MAX_ITERATIONS),
            (
                "train.evaluation_episodes",
                t.evaluation_episodes,
                MAX_BATCH,
            ),
            ("trpo.cg_iterations", self.trpo.cg_iterations, 10_000),
            ("trpo.max_backtracks", self.trpo.max_backtracks, 1000),
        ];
        for (key, v, max) in counts {
            count(key, v, max)?;
        }
        if let Some(limit) = t.memory_limit_gib {
            check::within("train", "memory_limit_gib", limit, 0.01, 1e6)?;
        }
        if t.map_at.len() > 64 || t.map_at.iter().any(|&i| i > MAX_ITERATIONS) {
            return Err(Error::invalid(
                "train.map_at",
                format!("at most 64 iterations, each at most {MAX_ITERATIONS}"),
            ));
        }
        if t.hidden_sizes.len() > 16 || t.hidden_sizes.iter().any(|&h| h > MAX_UNITS) {
            return Err(Error::invalid(
                "train.hidden_sizes",
                format!(
                    "at most 16 layers of at most {MAX_UNITS} units, got {:?}",
                    t.hidden_sizes
                ),
            ));
        }
        if t.hidden_sizes.is_empty() || t.hidden_sizes.contains(&0) {
            return Err(Error::invalid(
                "train.hidden_sizes",
                format!("needs positive layer sizes, got {:?}", t.hidden_sizes),
            ));
        }
        if let Some(n) = t.update_threads
            && !(1..=256).contains(&n)
        {
            return Err(Error::invalid(
                "train.update_threads",
                format!("must be in 1..=256, got {n}"),
            ));
        }
        if t.local_workers > 256 {
            return Err(Error::invalid(
                "train.local_workers",
                format!("at most 256, got {}", t.local_workers),
            ));
        }
        for (key, v) in [
            ("train.discount", t.discount),
            ("train.gae_lambda", t.gae_lambda),
            ("trpo.backtrack_ratio", self.trpo.backtrack_ratio),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::invalid(key, format!("must lie in [0, 1], got {v}")));
            }
        }
        if !(self.trpo.step_size.is_finite() && self.trpo.step_size > 0.0) {
            return Err(Error::invalid(
                "trpo.step_size",
                format!("must be positive, got {}", self.trpo.step_size),
            ));
        }
        if !(self.trpo.cg_damping.is_finite() && self.trpo.cg_damping >= 0.0) {
            return Err(Error::invalid(
                "trpo.cg_damping",
                format!("must be >= 0, got {}", self.trpo.cg_damping),
            ));
        }
        let f = self.trpo.fvp_subsample;
        if !(f > 0.0 && f <= 1.0) {
            return Err(Error::invalid(
                "trpo.fvp_subsample",
                format!("must lie in (0, 1] (a share of the batch's shards), got {f}"),
            ));
        }
        for (key, addr, example) in [
            ("service.listen", &self.service.listen, "127.0.0.1:50051"),
            (
                "service.metrics_listen",
                &self.service.metrics_listen,
                "127.0.0.1:9090",
            ),
        ] {
            if let Some(addr) = addr
                && addr.parse::<std::net::SocketAddr>().is_err()
            {
                return Err(Error::invalid(
                    key,
                    format!("`{addr}` is not an address like {example}"),
                ));
            }
        }
        if !(self.service.episode_timeout_seconds.is_finite()
            && self.service.episode_timeout_seconds > 0.0)
        {
            return Err(Error::invalid(
                "service.episode_timeout_seconds",
                "must be positive",
            ));
        }
        if self
            .service
            .token
            .as_ref()
            .is_some_and(|t| t.trim().is_empty() || t.len() > 4096)
        {
            return Err(Error::invalid(
                "service.token",
                "must be a non-blank string of at most 4096 bytes",
            ));
        }
        if self.service.min_workers > self.service.max_workers {
            return Err(Error::invalid(
                "service.min_workers",
                format!(
                    "{} is more than service.max_workers ({}): the run would wait forever",
                    self.service.min_workers, self.service.max_workers
                ),
            ));
        }
        if self.service.max_workers == 0 || self.service.max_workers > 10_000 {
            return Err(Error::invalid(
                "service.max_workers",
                format!(
                    "must be between 1 and 10000, got {}",
                    self.service.max_workers
                ),
            ));
        }
        if !(self.service.heartbeat_seconds.is_finite()
            && (0.01..=3600.0).contains(&self.service.heartbeat_seconds))
        {
            return Err(Error::invalid(
                "service.heartbeat_seconds",
                format!(
                    "must be between 0.01 and 3600, got {}",
                    self.service.heartbeat_seconds
                ),
            ));
        }
        if !t.initial_log_std.is_finite() {
            return Err(Error::invalid("train.initial_log_std", "must be finite"));
        }
        if t.network == NetworkKind::Gru
            && t.policy == PolicyKind::New
            && matches!(self.domain, DomainConfig::Hybrid(_))
        {
            return Err(Error::invalid(
                "train.network",
                "a GRU over continuous actions is not available; use \"mlp\" for a new Hybrid Control policy",
            ));
        }
        Ok(())
    }
}
