//! Policies: what picks an action from an observation.
//!
//! - [`rbf_q`]: a greedy policy over a Gaussian-RBF Q-function, and [`q_lambda`], its
//!   Q(lambda) trainer.
//! - [`lqr`]: a discrete-time LQR gain (Riccati iteration), for Hybrid Control.
//! - [`random`]: uniform random actions, the distractor.
//! - [`network`]: `trpo`, a network policy this system trained.
//! - [`offered`]: `environment`, a basis policy that lives beside an external
//!   domain's environment (its server computes the action).
//! - [`file`]: the self-describing, versioned policy file every policy is saved as.
//!
//! The [`Policy`] interface is shaped for recurrent policies too: a policy keeps its
//! per-episode state in a [`Memory`] that the caller owns, and `observe` lets a
//! recurrent basis policy see every observation even on steps where the meta-policy
//! lets another policy act.

pub mod file;
pub mod lqr;
pub mod network;
pub mod offered;
pub mod q_lambda;
pub mod random;
pub mod rbf_q;

use crate::domains::{Action, ActionSpace, Domain};
pub use crate::episode::EpisodeResult;
use crate::seed::SimRng;

/// A policy's per-episode state (empty for memoryless policies; a GRU's hidden state).
pub type Memory = Vec<f64>;

/// Anything that maps observations to actions.
pub trait Policy: Send + Sync {
    /// The kind as written in policy files (`rbf-q`, `lqr`, ...).
    fn kind(&self) -> &'static str;
    fn obs_dim(&self) -> usize;
    fn action_space(&self) -> &ActionSpace;

    /// The state to start an episode with.
    fn initial_memory(&self) -> Memory {
        Memory::new()
    }

    /// Sees `obs`, updates `memory`, and picks an action. Stochastic policies draw
    /// from `rng`, which the caller seeds per episode.
    fn act(&self, obs: &[f64], memory: &mut Memory, rng: &mut SimRng) -> Action;

    /// Picks this step's action in `domain`: what every episode loop calls. A policy
    /// acts on the observation; an environment's own basis policy ([`offered`])
    /// takes the action the environment offers.
    fn act_in(&self, domain: &dyn Domain, memory: &mut Memory, rng: &mut SimRng) -> Action {
        self.act(domain.observation(), memory, rng)
    }

    /// Sees `obs` on a step where another policy acted, and the action `taken` that
    /// the car (or point) executed. Memoryless policies ignore it; recurrent ones
    /// update `memory` as if they had acted and chosen `taken`, so that their state
    /// follows the trajectory that actually happened.
    fn observe(&self, _obs: &[f64], _taken: &Action, _memory: &mut Memory) {}

    /// Whether `observe` does anything (lets callers skip it for memoryless policies).
    fn is_recurrent(&self) -> bool {
        false
    }

    /// Checks that this policy can act in `domain`, saying why not.
    fn fits(&self, domain: &dyn Domain) -> Result<(), Misfit> {
        if self.obs_dim() != domain.obs_dim() {
            return Err(Misfit::Observation {
                policy: self.obs_dim(),
                domain: domain.obs_dim(),
            });
        }
        match (self.action_space(), domain.action_space()) {
            (ActionSpace::Discrete { n: a }, ActionSpace::Discrete { n: b }) if a == b => Ok(()),
            (ActionSpace::Continuous { dim: a, .. }, ActionSpace::Continuous { dim: b, .. })
                if a == b =>
            {
                Ok(())
            }
            (mine, theirs) => Err(Misfit::Actions {
                policy: mine.clone(),
                domain: theirs.clone(),
            }),
        }
    }
}

/// Why a policy cannot act in a domain.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Misfit {
    #[error("the policy observes {policy} dimensions, the domain gives {domain}")]
    Observation { policy: usize, domain: usize },
    #[error("the policy acts in {policy:?}, the domain takes {domain:?}")]
    Actions {
        policy: ActionSpace,
        domain: ActionSpace,
    },
    #[error(
        "the environment's basis policy {index} is {offered:?}, not `{name}` (another server, \
         or its policies in another order?)"
    )]
    NotOffered {
        name: String,
        index: usize,
        offered: Option<String>,
    },
}

/// Largest magnitude of any parameter in a policy file: far beyond what training
/// produces (Q-values of hundreds, gains and weights of order one), so a number
/// like 1e308 in a file is damage, not a policy.
pub const MAX_PARAMETER: f64 = 1e9;

/// Whether every value is finite and within `MAX_PARAMETER`.
pub(crate) fn within_scale<'a>(values: impl IntoIterator<Item = &'a f64>) -> bool {
    values
        .into_iter()
        .all(|x| x.is_finite() && x.abs() <= MAX_PARAMETER)
}

/// Policy parameters that are inconsistent (a policy file's, checked on load).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidParameters(pub String);

impl From<String> for InvalidParameters {
    fn from(message: String) -> Self {
        InvalidParameters(message)
    }
}

impl From<&str> for InvalidParameters {
    fn from(message: &str) -> Self {
        InvalidParameters(message.into())
    }
}

/// Runs `policy` for one episode of `domain` from `seed`; its own random draws come
/// from the policy stream derived from the same seed.
pub fn run_episode(
    domain: &mut dyn Domain,
    policy: &dyn Policy,
    seed: u64,
) -> crate::Result<EpisodeResult> {
    crate::episode::retrying_lost(seed, || {
        let mut memory = policy.initial_memory();
        let mut rng = crate::seed::rng(crate::seed::derive(seed, &[crate::seed::stream::POLICY]));
        crate::episode::run(domain, seed, &mut |d: &dyn Domain| {
            policy.act_in(d, &mut memory, &mut rng)
        })
    })
}
