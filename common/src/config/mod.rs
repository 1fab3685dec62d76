//! The experiment config (TOML): one struct per section, with its defaults.
//!
//! - [`load`](ExperimentConfig::load) (in `load.rs`): parse, check, and resolve every
//!   path, once, at the edge;
//! - [`validate`](ExperimentConfig::validate) (in `validate.rs`): the range of every
//!   value.
//!
//! Unknown keys are errors (`deny_unknown_fields` everywhere), and so are values out
//! of range: each error names the file and the dotted key, and TOML syntax or type
//! errors also give the line.

use serde::{Deserialize, Serialize};

use crate::domains::DomainConfig;
use crate::networks::NetworkKind;
use crate::policies::q_lambda::QLambdaConfig;

mod load;
pub mod overrides;
mod validate;

pub use overrides::Overrides;

/// How the basis policies of an experiment are made (`learner train-basis`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BasisConfig {
    /// `rbf-q` for the car domains (Q(lambda)), or `trpo` (a network trained by this
    /// system's TRPO on each single-dynamics map, noise included); Hybrid Control
    /// always uses `lqr`.
    pub kind: BasisKind,
    pub q_lambda: QLambdaConfig,
    /// How `trpo` basis policies are trained.
    pub trpo: TrpoBasisConfig,
    /// Seeded episodes over which each basis policy is evaluated.
    pub evaluation_episodes: usize,
    /// Use these policy files (paths relative to the config) as the basis policies
    /// instead of training them.
    pub files: Vec<std::path::PathBuf>,
    /// Random (distractor) policies appended to the basis policies.
    pub distractors: usize,
    /// Use the basis policies of this other experiment config (relative to this one):
    /// e.g. the same policies under another reward shaping.
    pub from: Option<std::path::PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BasisKind {
    RbfQ,
    Lqr,
    Trpo,
}

/// `[basis.trpo]`: a new policy over the domain's actions, trained by TRPO on each
/// basis policy's own map (e.g. the GRU basis policies of the sensing-noise
/// experiment). The rest of TRPO's settings are the experiment's `[trpo]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrpoBasisConfig {
    pub network: NetworkKind,
    pub iterations: usize,
    pub batch_size: usize,
    /// The KL bound of each update: larger than the paper's 0.001 for the
    /// experiment, since these stand for policies trained long before it.
    pub step_size: f64,
    /// Share of training episodes that start anywhere in the room. Without them a
    /// policy knows only the states on its own path from the start, and fails when
    /// another policy hands it the car elsewhere (at 5% sensing noise, basis seeds
    /// 0-3 composed region by region to 60%, 58%, 6% and 0.5% success).
    pub exploring_starts: f64,
    /// Training seed, separate from the run seed so that every seed of the
    /// experiment shares one set of basis policies.
    pub seed: u64,
}

impl Default for TrpoBasisConfig {
    fn default() -> Self {
        TrpoBasisConfig {
            network: NetworkKind::Gru,
            iterations: 100,
            batch_size: 4000,
            step_size: 0.01,
            exploring_starts: 0.3,
            seed: 0,
        }
    }
}

impl Default for BasisConfig {
    fn default() -> Self {
        BasisConfig {
            kind: BasisKind::RbfQ,
            q_lambda: QLambdaConfig::default(),
            trpo: TrpoBasisConfig::default(),
            evaluation_episodes: 200,
            files: Vec::new(),
            distractors: 0,
            from: None,
        }
    }
}

/// Which policy TRPO learns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyKind {
    /// A meta-policy over the basis policies (one-step options).
    Meta,
    /// A new policy over the domain's own actions (the baseline).
    New,
}

/// How the policy is learned: the `[train]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub policy: PolicyKind,
    pub network: NetworkKind,
    /// Hidden layer sizes of the MLPs (the paper: 32 x 32).
    pub hidden_sizes: Vec<usize>,
    /// Units of the GRU.
    pub gru_hidden: usize,
    /// Scale each observation dimension from the domain's bounds to [-1, 1] before
    /// the network (fixed scales, stored in the policy file; `networks/input_scaling.rs`).
    /// Left out of a resolved config when off, so workers of a build before it still
    /// take the runs that do not use it.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub normalize_observations: bool,
    pub iterations: usize,
    /// Each iteration's batch: whole episodes until at least this many steps.
    pub batch_size: usize,
    pub discount: f64,
    pub gae_lambda: f64,
    /// In-process rollout workers (0: remote workers only).
    pub local_workers: usize,
    /// Threads of the TRPO update (absent: one per core). The run's compute pool, on
    /// which the local workers' rollouts and the update take turns, has the larger of
    /// this and `local_workers` threads. Results depend on neither.
    pub update_threads: Option<usize>,
    /// The memory a run may take, GiB, checked against an estimate before anything
    /// large is allocated (absent: half this machine's memory; `footprint.rs`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_limit_gib: Option<f64>,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: usize,
    /// Initial log standard deviation of the Gaussian policy (continuous actions).
    pub initial_log_std: f64,
    /// After these iterations, draw the switching map of the policy so far
    /// (`switching_map_it<N>.svg`; the paper's stitched figure uses 10, 50, 100, 500).
    pub map_at: Vec<usize>,
    /// Episodes of the final evaluation, and of the `[compare]` baselines on the same
    /// seeds (fewer for a slow external simulator). Left out of a resolved config
    /// at its default, as `normalize_observations` is.
    #[serde(skip_serializing_if = "is_default_evaluation_episodes")]
    pub evaluation_episodes: usize,
    /// How the policy's parameters start (`random`: seeded Glorot weights, as the
    /// paper). Left out of a resolved config at `random`, so workers of a build before
    /// it take the runs that do not use it; so are `bandit` and `fine_tune`.
    #[serde(skip_serializing_if = "InitKind::is_random")]
    pub init: InitKind,
    /// `[train.bandit]`: the bandit of `init = "bandit"`.
    #[serde(skip_serializing_if = "BanditInitConfig::is_default")]
    pub bandit: BanditInitConfig,
    /// `[train.fine_tune]`: after the meta-policy's iterations, distil the composite
    /// into one network over the domain's actions and go on training it with TRPO
    /// (the run's `fine-tune/` directory).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fine_tune: Option<FineTuneConfig>,
}

/// How a run's policy parameters start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitKind {
    /// Seeded Glorot weights and zero biases.
    #[default]
    Random,
    /// A meta-policy: UCB1 best-in-set plays whole episodes for `train.bandit.steps`
    /// env steps first; the network then starts leaning on the bandit's choice with
    /// `train.bandit.probability` (the paper's future work: begin no worse than the
    /// best basis policy).
    Bandit,
    /// A new policy fine-tuning distils from a meta-policy (set by fine-tuning for
    /// its `fine-tune/` run, never needed in a config of one's own).
    Distilled,
}

impl InitKind {
    fn is_random(&self) -> bool {
        *self == InitKind::Random
    }
}

/// `[train.bandit]`: the bandit before TRPO of `init = "bandit"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BanditInitConfig {
    /// Env steps UCB1 plays (whole episodes: the last one ends past it), counted in
    /// the run's env steps.
    pub steps: usize,
    /// The probability of the bandit's choice at every state in the first
    /// iteration; the rest is spread evenly over the other basis policies, the
    /// entropy TRPO needs to leave the choice where another policy is better.
    pub probability: f64,
}

impl Default for BanditInitConfig {
    fn default() -> Self {
        BanditInitConfig {
            steps: 5_000,
            probability: 0.9,
        }
    }
}

impl BanditInitConfig {
    fn is_default(&self) -> bool {
        *self == BanditInitConfig::default()
    }
}

/// `[train.fine_tune]`: the optimality gap's third run, after the meta-policy's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FineTuneConfig {
    /// TRPO iterations of the distilled network (the run's `[trpo]` and batch size).
    pub iterations: usize,
    /// Env steps of the composite (the final meta-policy sampling its choices over
    /// the basis policies) whose states and actions the network learns.
    pub distill_steps: usize,
    /// Full-batch Adam steps maximising the network's log-likelihood of those
    /// actions.
    pub distill_epochs: usize,
    pub learning_rate: f64,
}

impl Default for FineTuneConfig {
    fn default() -> Self {
        FineTuneConfig {
            iterations: 100,
            distill_steps: 20_000,
            distill_epochs: 300,
            learning_rate: 0.01,
        }
    }
}

/// The final evaluation's episodes unless a config says otherwise.
pub const DEFAULT_EVALUATION_EPISODES: usize = 200;

fn is_default_evaluation_episodes(n: &usize) -> bool {
    *n == DEFAULT_EVALUATION_EPISODES
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            policy: PolicyKind::Meta,
            network: NetworkKind::Mlp,
            hidden_sizes: vec![32, 32],
            gru_hidden: 32,
            normalize_observations: false,
            iterations: 100,
            batch_size: 1000,
            discount: 0.995,
            gae_lambda: 1.0,
            local_workers: 2,
            update_threads: None,
            memory_limit_gib: None,
            checkpoint_every: 10,
            map_at: Vec::new(),
            initial_log_std: 0.0,
            evaluation_episodes: DEFAULT_EVALUATION_EPISODES,
            init: InitKind::Random,
            bandit: BanditInitConfig::default(),
            fine_tune: None,
        }
    }
}

/// TRPO's hyper-parameters (rllab's defaults, the paper's step size): the `[trpo]`
/// section. See `learner/src/trpo.rs` for where each is used.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrpoConfig {
    /// delta: the bound on the mean KL divergence of an update.
    pub step_size: f64,
    pub cg_iterations: usize,
    /// Added to the Fisher-vector product: (H + damping I) v.
    pub cg_damping: f64,
    pub backtrack_ratio: f64,
    pub max_backtracks: usize,
    /// The share of the batch's shards (runs of 128 steps, or whole episodes for a
    /// GRU) the Fisher-vector products of (3)-(5) average over (rllab's
    /// `subsample_factor`, SB3's `sub_sampling_factor`): round(share x shards), at
    /// least one, evenly spaced and fixed by the batch, so a batch of one shard is
    /// never subsampled. 1 (the default) uses all of them; the gradient and the line
    /// search always use the whole batch.
    pub fvp_subsample: f64,
}

impl Default for TrpoConfig {
    fn default() -> Self {
        TrpoConfig {
            step_size: 0.001,
            cg_iterations: 10,
            cg_damping: 1e-5,
            backtrack_ratio: 0.8,
            max_backtracks: 15,
            fvp_subsample: 1.0,
        }
    }
}

/// The rollout service for remote workers: the `[service]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// Address to serve workers on; with `train.local_workers = 0` it defaults to
    /// 0.0.0.0:50051, otherwise no service runs unless it is set.
    pub listen: Option<String>,
    /// With no local workers, training waits until this many workers are connected.
    pub min_workers: usize,
    /// An episode not back within this many seconds goes to another worker.
    pub episode_timeout_seconds: f64,
    /// The shared token every worker must present; the environment variable
    /// METAPOLICY_TOKEN overrides it. Never logged, never written to the run's
    /// resolved config or sent to workers.
    #[serde(skip_serializing)]
    pub token: Option<String>,
    /// Most workers connected at once; more are refused (each holds a session).
    pub max_workers: usize,
    /// Both sides send a heartbeat this often; a peer silent for
    /// `HEARTBEATS_MISSED_LIMIT` heartbeats is dropped (its episodes go to others).
    pub heartbeat_seconds: f64,
    /// Serve over TLS with this certificate; without it the service is plaintext.
    pub tls: Option<TlsConfig>,
    /// Serve beyond the loopback interface without a token. Off by default: such a
    /// learner refuses to start (as Redis's protected mode does), since anyone who
    /// reaches the port could then feed it trajectories. Not written to the run's
    /// config (workers have no use for it).
    #[serde(skip_serializing)]
    pub insecure: bool,
    /// Serve Prometheus metrics (iteration, env steps, samples/s, workers, episodes
    /// in flight and reassigned, TRPO update seconds) at `http://<this>/metrics`.
    /// Read-only and without a token, like most exporters: bind it where only your
    /// scraper reaches.
    pub metrics_listen: Option<String>,
}

/// How many heartbeat periods of silence end a session, on either side.
pub const HEARTBEATS_MISSED_LIMIT: u32 = 5;

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            listen: None,
            min_workers: 1,
            episode_timeout_seconds: 30.0,
            token: None,
            max_workers: 256,
            heartbeat_seconds: 2.0,
            tls: None,
            insecure: false,
            metrics_listen: None,
        }
    }
}

/// TLS for the rollout service: the `[service.tls]` section. Paths are relative to
/// the config file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The server certificate chain (PEM).
    pub cert: std::path::PathBuf,
    /// The server's private key (PEM).
    pub key: std::path::PathBuf,
    /// When set, workers must present a client certificate signed by this CA (PEM).
    #[serde(default)]
    pub client_ca: Option<std::path::PathBuf>,
}

/// Where a run writes: the `[run]` section.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// The run directory; default `runs/<config file stem>-<hash>-seed<seed>`, the hash
    /// of what decides the run's results ([`ExperimentConfig::results_table`]), so two
    /// configs of one name never share a directory.
    pub dir: Option<std::path::PathBuf>,
    /// Where trained basis policies are cached, keyed by their config; default
    /// `runs/basis-cache`.
    pub basis_cache: Option<std::path::PathBuf>,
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
    #[serde(default)]
    pub train: TrainConfig,
    #[serde(default)]
    pub trpo: TrpoConfig,
    #[serde(default)]
    pub run: RunConfig,
    #[serde(default)]
    pub service: ServiceConfig,
    #[serde(default)]
    pub compare: CompareConfig,
}

/// Fixed composition baselines evaluated next to a meta-policy run: the `[compare]`
/// section (see `metapolicy_common::composition`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompareConfig {
    /// Evaluate each basis policy alone, voting, the transition estimator and UCB1
    /// best-in-set on the task, into summary.json's `baselines`.
    pub baselines: bool,
    /// Rollouts of each basis policy in its training dynamics for the transition
    /// estimator's density.
    pub estimator_rollouts: usize,
    /// Episodes UCB1 plays.
    pub ucb_episodes: usize,
}

impl Default for CompareConfig {
    fn default() -> Self {
        CompareConfig {
            baselines: false,
            estimator_rollouts: 100,
            ucb_episodes: 300,
        }
    }
}
