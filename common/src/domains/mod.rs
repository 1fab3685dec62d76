//! The domains: every task a policy can be run on, behind the one [`Domain`] interface.
//!
//! - [`car_dynamics`]: RLPy's RC car step, with the slip and steering biases of the
//!   paper's dynamics regimes.
//! - [`car_room`]: a car in a walled room with a goal (and maybe a barrier); the three
//!   car domains are configurations of it: [`rccar`], [`car_sd`], [`car_barrier`].
//! - [`hybrid`]: Hybrid Control, a point with region-dependent linear dynamics.
//! - [`sensing_noise`]: wraps any domain and corrupts what the policy observes.
//! - [`external`]: a domain in another process (a Gymnasium environment, say), over
//!   the environment protocol.
//! - [`registered`]: a domain another crate defines against [`Domain`] and registers
//!   by name (`examples/corridor/`).
//!
//! - [`basis_recipe`]: what each domain says about its basis policies and drawings
//!   (the only place outside a domain's own file that tells the domains apart).
//!
//! A domain always computes rewards and dynamics from its true state; `observation()`
//! is what a policy sees (the state itself unless sensing noise is on).

pub mod basis_recipe;
pub mod car_barrier;
pub mod car_dynamics;
pub mod car_room;
pub mod car_sd;
pub mod external;
pub mod hybrid;
pub mod rccar;
pub mod registered;
pub mod sensing_noise;

use serde::{Deserialize, Serialize};

pub use basis_recipe::{BasisMap, BasisRecipe, Layout, LqrTarget, MixedTask};

use crate::{Error, Result};

/// An action: an index for discrete domains, a vector for continuous ones.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Action {
    Discrete(usize),
    Continuous(Vec<f64>),
}

/// The actions a domain accepts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ActionSpace {
    /// Actions `0..n`.
    Discrete { n: usize },
    /// Vectors of `dim` finite numbers; the domain clips their norm to `max_norm`.
    Continuous { dim: usize, max_norm: f64 },
}

impl ActionSpace {
    /// Checks that `action` belongs to this space, naming the problem if not.
    pub fn check(&self, action: &Action) -> std::result::Result<(), InvalidAction> {
        match (self, action) {
            (ActionSpace::Discrete { n }, Action::Discrete(a)) if a < n => Ok(()),
            (ActionSpace::Discrete { n }, Action::Discrete(a)) => {
                Err(InvalidAction::OutOfRange { action: *a, n: *n })
            }
            (ActionSpace::Continuous { dim, .. }, Action::Continuous(u)) => {
                if u.len() != *dim {
                    Err(InvalidAction::Components {
                        got: u.len(),
                        expected: *dim,
                    })
                } else if u.iter().any(|x| !x.is_finite()) {
                    Err(InvalidAction::NonFinite(u.clone()))
                } else {
                    Ok(())
                }
            }
            (ActionSpace::Discrete { .. }, Action::Continuous(_)) => {
                Err(InvalidAction::ContinuousForDiscrete)
            }
            (ActionSpace::Continuous { .. }, Action::Discrete(_)) => {
                Err(InvalidAction::DiscreteForContinuous)
            }
        }
    }

    /// Number of discrete actions (`None` for continuous spaces).
    pub fn discrete_count(&self) -> Option<usize> {
        match self {
            ActionSpace::Discrete { n } => Some(*n),
            ActionSpace::Continuous { .. } => None,
        }
    }
}

/// Why an action does not belong to a domain's action space.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum InvalidAction {
    #[error("action {action} is out of range 0..{n}")]
    OutOfRange { action: usize, n: usize },
    #[error("action has {got} components, expected {expected}")]
    Components { got: usize, expected: usize },
    #[error("action {0:?} has a non-finite component")]
    NonFinite(Vec<f64>),
    #[error("a continuous action was given to a discrete domain")]
    ContinuousForDiscrete,
    #[error("a discrete action was given to a continuous domain")]
    DiscreteForContinuous,
}

/// What one step returned besides the new observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    pub reward: f64,
    /// The episode ended inside the task (goal reached, crash).
    pub terminated: bool,
    /// The episode was cut at the horizon.
    pub truncated: bool,
}

impl StepOutcome {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Box bounds of the observation, and which dimensions are angles (periodic in 2 pi).
#[derive(Clone, Debug, PartialEq)]
pub struct ObservationBounds {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    pub angular: Vec<bool>,
}

/// Every value an episode of the domain can produce: each observation dimension lies
/// in `[observation_low, observation_high]` and each reward in `[-reward, reward]`.
/// A learner refuses a remote worker's trajectory with a value outside them, so they
/// must hold for every honest episode (starts, jitter and sensing noise included).
#[derive(Clone, Debug, PartialEq)]
pub struct ValueRanges {
    pub observation_low: Vec<f64>,
    pub observation_high: Vec<f64>,
    pub reward: f64,
}

/// Largest |observation| any domain may produce (so no batch statistic overflows).
pub const MAX_OBSERVATION: f64 = 1e9;
/// Largest |reward| a step may pay: a whole 1e8-step batch still sums and squares
/// finitely.
pub const MAX_REWARD: f64 = 1e12;

impl ValueRanges {
    /// Slack for rounding: a distance or a clamp may land an ulp beyond a bound.
    fn with_rounding_slack(mut self) -> Self {
        let slack = |x: f64| 1e-9 * (1.0 + x.abs());
        for x in &mut self.observation_low {
            *x -= slack(*x);
        }
        for x in &mut self.observation_high {
            *x += slack(*x);
        }
        self.reward += slack(self.reward);
        self
    }

    /// The first observation value outside the ranges, as (step, dimension, value).
    pub fn observation_outside(&self, observations: &[f64]) -> Option<(usize, usize, f64)> {
        let dim = self.observation_low.len().max(1);
        observations.iter().enumerate().find_map(|(i, &x)| {
            let d = i % dim;
            let inside = x >= self.observation_low[d] && x <= self.observation_high[d];
            (!inside).then_some((i / dim, d, x))
        })
    }

    /// Refuses ranges beyond what the learner's statistics can hold.
    fn check_limits(&self, kind: &str) -> Result<()> {
        let bounds = || self.observation_low.iter().chain(&self.observation_high);
        let widest = bounds().fold(0.0f64, |m, x| m.max(x.abs()));
        if bounds().any(|x| x.is_nan()) || widest > MAX_OBSERVATION {
            return Err(Error::invalid(
                "domain",
                format!(
                    "a {kind} observation could reach {widest:e}; at most {MAX_OBSERVATION:e} \
                     (shrink the room or map, the start, or the noise)"
                ),
            ));
        }
        if self.reward.is_nan() || self.reward > MAX_REWARD {
            return Err(Error::invalid(
                "domain",
                format!(
                    "a {kind} step could pay a reward of {:e}; at most {MAX_REWARD:e} \
                     (lower the rewards or the shaping scale, or shrink the room or map)",
                    self.reward
                ),
            ));
        }
        Ok(())
    }
}

/// A task: reset(seed) -> observation, step(action) -> (reward, terminated, truncated).
pub trait Domain: Send + Sync {
    /// The domain's kind, as written in configs (`car-sd`, ...).
    fn name(&self) -> &'static str;
    fn obs_dim(&self) -> usize;
    fn action_space(&self) -> &ActionSpace;
    /// Steps after which an episode is truncated.
    fn horizon(&self) -> usize;
    fn observation_bounds(&self) -> ObservationBounds;
    /// Every observation and reward value an episode can produce.
    fn value_ranges(&self) -> ValueRanges;

    /// Starts an episode whose randomness comes from `seed` alone.
    fn reset(&mut self, seed: u64) -> &[f64];
    /// Starts an episode from a random state anywhere in the domain (exploring starts
    /// for basis-policy training); `seed` drives the rest of the episode. A domain
    /// without exploring starts resets as usual.
    fn reset_anywhere(&mut self, seed: u64) -> &[f64] {
        self.reset(seed)
    }
    /// Advances one step; an invalid action or a step after the end is an error and
    /// leaves the state unchanged.
    fn step(&mut self, action: &Action) -> Result<StepOutcome>;

    /// What a policy sees now.
    fn observation(&self) -> &[f64];
    /// The true state (never shown to a policy when sensing noise is on); its first
    /// two values are the position switching maps draw. Default: the observation.
    fn state(&self) -> &[f64] {
        self.observation()
    }
    /// Steps taken in this episode.
    fn elapsed(&self) -> usize;
    /// Whether the episode has ended by reaching the goal (not by a crash or the horizon).
    fn succeeded(&self) -> bool;
    /// The dynamics region the true state is in (0 where there is only one).
    fn region(&self) -> usize {
        0
    }
    /// Number of dynamics regions.
    fn region_count(&self) -> usize {
        1
    }

    /// The actions the environment's own basis policies take now (an external
    /// domain's server computes them; empty for every other domain, and once the
    /// episode has ended).
    fn offered_actions(&self) -> &[Action] {
        &[]
    }

    /// The names of the basis policies the environment offers, in the order of
    /// [`Domain::offered_actions`] (empty for every domain but an external one).
    fn offered_policies(&self) -> &[String] {
        &[]
    }

    /// The names of the per-episode measures the domain reports (collisions,
    /// distance travelled, ...), in the order of [`Domain::measures`].
    fn measure_names(&self) -> &[String] {
        &[]
    }

    /// The measures now; an episode's are their values after its last step (so a
    /// domain reports what the episode did, e.g. "crashed" or "distance so far").
    fn measures(&self) -> &[f64] {
        &[]
    }

    fn box_clone(&self) -> Box<dyn Domain>;
}

impl Clone for Box<dyn Domain> {
    fn clone(&self) -> Self {
        self.box_clone()
    }
}

/// The `[domain]` section of a config: which domain, and its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DomainConfig {
    Rccar(rccar::RcCarConfig),
    CarSd(car_sd::CarSdConfig),
    CarBarrier(car_barrier::CarBarrierConfig),
    Hybrid(hybrid::HybridConfig),
    External(external::ExternalConfig),
    Registered(registered::RegisteredConfig),
}

impl DomainConfig {
    pub fn kind(&self) -> &'static str {
        match self {
            DomainConfig::Rccar(_) => "rccar",
            DomainConfig::CarSd(_) => "car-sd",
            DomainConfig::CarBarrier(_) => "car-barrier",
            DomainConfig::Hybrid(_) => "hybrid",
            DomainConfig::External(_) => "external",
            DomainConfig::Registered(_) => "registered",
        }
    }

    /// Checks every value's range; errors name the key as `domain.<key>`. A
    /// built-in domain is also built (cheap, offline) so that values too large for
    /// the learner's statistics are refused here, where the config is loaded: what
    /// validates, builds.
    pub fn validate(&self) -> Result<()> {
        self.validate_keys()?;
        if let Some(domain) = self.build_builtin() {
            domain.value_ranges().check_limits(self.kind())?;
        }
        Ok(())
    }

    fn validate_keys(&self) -> Result<()> {
        match self {
            DomainConfig::Rccar(c) => c.validate("domain"),
            DomainConfig::CarSd(c) => c.validate("domain"),
            DomainConfig::CarBarrier(c) => c.validate("domain"),
            DomainConfig::Hybrid(c) => c.validate("domain"),
            DomainConfig::External(c) => c.validate("domain"),
            DomainConfig::Registered(c) => c.validate("domain"),
        }?;
        if let (Some(noise), Some(dim)) = (self.noise(), self.obs_dim()) {
            noise.validate("domain.noise", dim)?;
        }
        Ok(())
    }

    fn noise(&self) -> Option<&sensing_noise::NoiseConfig> {
        match self {
            DomainConfig::Rccar(c) => c.noise.as_ref(),
            DomainConfig::CarSd(c) => c.noise.as_ref(),
            DomainConfig::CarBarrier(c) => c.noise.as_ref(),
            DomainConfig::Hybrid(c) => c.noise.as_ref(),
            DomainConfig::External(_) | DomainConfig::Registered(_) => None,
        }
    }

    /// Dimension of the observation of a built-in domain (an external domain's
    /// comes from its server, a registered one's from its program: `None`).
    pub fn obs_dim(&self) -> Option<usize> {
        match self {
            DomainConfig::Hybrid(_) => Some(2),
            DomainConfig::External(_) | DomainConfig::Registered(_) => None,
            _ => Some(4),
        }
    }

    /// A built-in domain, wrapped in its sensing noise; `None` for the domains
    /// that live in another process. Call only on checked keys.
    fn build_builtin(&self) -> Option<Box<dyn Domain>> {
        let inner: Box<dyn Domain> = match self {
            DomainConfig::Rccar(c) => Box::new(c.build()),
            DomainConfig::CarSd(c) => Box::new(c.build()),
            DomainConfig::CarBarrier(c) => Box::new(c.build()),
            DomainConfig::Hybrid(c) => Box::new(c.build()),
            DomainConfig::External(_) | DomainConfig::Registered(_) => return None,
        };
        Some(match self.noise() {
            Some(noise) => Box::new(sensing_noise::SensingNoise::new(inner, noise.clone())),
            None => inner,
        })
    }

    /// Builds the domain (validating first). Values too large for the learner's
    /// statistics are refused, once the domain can say what its episodes produce.
    pub fn build(&self) -> Result<Box<dyn Domain>> {
        self.validate_keys()?;
        let domain: Box<dyn Domain> = match self {
            DomainConfig::External(c) => Box::new(c.build()?),
            DomainConfig::Registered(c) => c.build()?,
            _ => self
                .build_builtin()
                .expect("every built-in domain builds in-process"),
        };
        domain.value_ranges().check_limits(self.kind())?;
        Ok(domain)
    }
}

/// Range checks shared by the domain configs; each names its key.
pub(crate) mod check {
    use crate::{Error, Result};

    pub fn positive(key: &str, name: &str, x: f64) -> Result<()> {
        if x.is_finite() && x > 0.0 {
            Ok(())
        } else {
            Err(Error::invalid(
                format!("{key}.{name}"),
                format!("must be a positive number, got {x}"),
            ))
        }
    }

    pub fn non_negative(key: &str, name: &str, x: f64) -> Result<()> {
        if x.is_finite() && x >= 0.0 {
            Ok(())
        } else {
            Err(Error::invalid(
                format!("{key}.{name}"),
                format!("must be >= 0, got {x}"),
            ))
        }
    }

    pub fn finite(key: &str, name: &str, xs: &[f64]) -> Result<()> {
        match xs.iter().find(|x| !x.is_finite()) {
            None => Ok(()),
            Some(x) => Err(Error::invalid(
                format!("{key}.{name}"),
                format!("must be finite, got {x}"),
            )),
        }
    }

    /// `lo <= x <= hi` (and finite): a range that keeps the work finite.
    pub fn within(key: &str, name: &str, x: f64, lo: f64, hi: f64) -> Result<()> {
        if x.is_finite() && (lo..=hi).contains(&x) {
            Ok(())
        } else {
            Err(Error::invalid(
                format!("{key}.{name}"),
                format!("must be between {lo} and {hi}, got {x}"),
            ))
        }
    }

    pub fn horizon(key: &str, h: i64) -> Result<()> {
        if (1..=10_000_000).contains(&h) {
            Ok(())
        } else {
            Err(Error::invalid(
                format!("{key}.horizon"),
                format!("must be between 1 and 10000000 steps, got {h}"),
            ))
        }
    }

    pub fn probability(key: &str, name: &str, p: f64) -> Result<()> {
        if (0.0..=1.0).contains(&p) {
            Ok(())
        } else {
            Err(Error::invalid(
                format!("{key}.{name}"),
                format!("must be a probability in [0, 1], got {p}"),
            ))
        }
    }
}

pub(crate) fn domain_error(domain: &'static str, message: impl Into<String>) -> Error {
    Error::Domain {
        domain,
        message: message.into(),
    }
}
