//! The networks TRPO trains, which workers also run: categorical MLP, categorical GRU
//! and Gaussian MLP policies.
//!
//! A network is a function from its flat parameter vector (what the learner
//! broadcasts) to distribution parameters for every step of a batch of episodes. TRPO
//! needs three things of it, all exact:
//! - `forward`: the distribution parameters of every step (and a cache);
//! - `jvp`: their directional derivative along a parameter direction (forward mode);
//! - `vjp`: the gradient of a function of them with respect to the parameters
//!   (reverse mode, through whole episodes for the GRU).
//!
//! With those, the surrogate gradient is one `vjp`, and the exact Fisher-vector
//! product is `vjp(F_dist . jvp(v))`, F_dist being the Fisher matrix of the
//! distribution in its own parameters ([`distributions`]).
//!
//! All arithmetic is plain f64 loops in a fixed order (no BLAS, no FMA; the matrix
//! products in [`kernels`]), so the same parameters give the same bits on every host.

pub mod categorical_gru;
pub mod categorical_mlp;
pub mod dense;
pub mod distributions;
pub mod gaussian_mlp;
pub mod input_scaling;
pub mod kernels;

use serde::{Deserialize, Serialize};

pub use distributions::Distribution;

/// Episodes laid end to end: what a network is evaluated on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeBatch {
    pub obs_dim: usize,
    /// Observations, one row of `obs_dim` per step.
    pub observations: Vec<f64>,
    /// The discrete action taken at each step (for the GRU's previous-choice input and
    /// for categorical log-likelihoods); empty for continuous actions.
    pub discrete_actions: Vec<usize>,
    /// Continuous actions, `action_dim` per step; empty for discrete actions.
    pub continuous_actions: Vec<f64>,
    /// `episode_starts[e]` is the first step of episode e; steps run to the next start.
    pub episode_starts: Vec<usize>,
}

impl EpisodeBatch {
    pub fn steps(&self) -> usize {
        self.observations.len() / self.obs_dim.max(1)
    }

    pub fn observation(&self, t: usize) -> &[f64] {
        &self.observations[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    /// The step ranges of the episodes.
    pub fn episodes(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let steps = self.steps();
        self.episode_starts
            .iter()
            .enumerate()
            .map(move |(e, &s)| s..self.episode_starts.get(e + 1).copied().unwrap_or(steps))
    }
}

/// What a network keeps from `forward` for `jvp` and `vjp`.
pub type Cache = Vec<Vec<f64>>;

/// A policy network, as TRPO sees it.
pub trait PolicyNetwork: Send + Sync {
    fn parameter_count(&self) -> usize;
    /// The distribution its outputs parameterise.
    fn distribution(&self) -> Distribution;
    /// Distribution parameters for every step of `batch` (row-major, `distribution().
    /// parameter_count()` per step) and the cache for `jvp`/`vjp`.
    fn forward(&self, params: &[f64], batch: &EpisodeBatch) -> (Vec<f64>, Cache);
    /// Directional derivative of the outputs along `direction`.
    fn jvp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        direction: &[f64],
    ) -> Vec<f64>;
    /// Gradient of sum(output_grad . outputs) with respect to the parameters.
    fn vjp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        output_grad: &[f64],
    ) -> Vec<f64>;
    /// Initial parameters from a seed (Glorot-uniform weights, zero biases).
    fn initial_parameters(&self, seed: u64) -> Vec<f64>;
    /// Whether a step's outputs depend on earlier steps of its episode (so a batch
    /// may be cut only between episodes).
    fn is_recurrent(&self) -> bool {
        false
    }

    /// The parameters in the form [`step`](Self::step) reads them (the weight
    /// matrices transposed, so no step transposes them again): made once per weight
    /// version (a rollout thread) or per policy (a basis policy file), never per step.
    /// Same length as `params`.
    fn acting_parameters(&self, params: &[f64]) -> Vec<f64>;
    /// The per-episode state of a single-step rollout (empty for feed-forward nets),
    /// from the acting parameters.
    fn initial_memory(&self, _acting: &[f64]) -> Vec<f64> {
        Vec::new()
    }
    /// One step of a rollout: the distribution parameters at `obs`, updating
    /// `memory`, from the acting parameters (the same bits as `forward` on the step).
    fn step(&self, acting: &[f64], memory: &mut Vec<f64>, obs: &[f64]) -> Vec<f64>;
    /// Tells a recurrent network which discrete action was taken (its next input).
    fn record_action(&self, _memory: &mut [f64], _action: usize) {}
}

/// Which network a config asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NetworkKind {
    Mlp,
    Gru,
}
