//! The one episode loop: reset from a seed, ask an [`Actor`] for each action, step,
//! until the episode ends. Every evaluation, composition baseline and training
//! rollout runs through [`run`], so all of them seed, step and score episodes alike.

use crate::Result;
use crate::domains::{Action, Domain, StepOutcome};
use crate::policies::{Memory, Policy};

/// What picks the actions of one episode.
pub trait Actor {
    /// This step's action; `domain` shows the observation (and, for bookkeeping
    /// such as the switching map or region-matched composition, the true state).
    fn act(&mut self, domain: &dyn Domain) -> Action;

    /// Called after each step with what it returned; `domain` shows the new state.
    fn stepped(&mut self, _outcome: &StepOutcome, _domain: &dyn Domain) {}
}

/// Any closure over the domain is an actor that keeps no per-step record.
impl<F: FnMut(&dyn Domain) -> Action> Actor for F {
    fn act(&mut self, domain: &dyn Domain) -> Action {
        self(domain)
    }
}

/// The outcome of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeResult {
    pub undiscounted_return: f64,
    pub steps: usize,
    /// Ended by reaching the goal.
    pub success: bool,
    /// Ended inside the task (goal or crash) rather than at the horizon.
    pub terminated: bool,
    /// The domain's measures after the last step ([`Domain::measures`]).
    pub measures: Vec<f64>,
}

/// How many times an episode whose environment server was lost is run again.
pub const ENVIRONMENT_RETRIES: usize = 2;

/// Runs `episode` (one whole episode from `seed`, its actor made afresh inside) and,
/// when an external domain's server died or hung, again: the server is started again
/// at the next reset and the episode, a function of its seed alone, is the one that
/// would have been. Every caller that makes an episode's actor comes through here
/// (training and remote rollouts, evaluations, the composition baselines), so a lost
/// server costs an episode's time and never a result.
pub fn retrying_lost<T>(seed: u64, mut episode: impl FnMut() -> Result<T>) -> Result<T> {
    let mut attempt = 0;
    loop {
        match episode() {
            Err(crate::Error::Environment {
                message,
                lost: true,
            }) if attempt < ENVIRONMENT_RETRIES => {
                attempt += 1;
                tracing::warn!(
                    seed,
                    attempt,
                    "environment lost, running the episode again: {message}"
                );
            }
            other => return other,
        }
    }
}

/// Runs one episode of `domain` from `seed` with `actor`.
pub fn run(domain: &mut dyn Domain, seed: u64, actor: &mut dyn Actor) -> Result<EpisodeResult> {
    let mut total = 0.0;
    domain.reset(seed);
    loop {
        // An episode may last 10^7 steps: a stop is honoured mid-episode.
        crate::interrupt::check("an episode")?;
        let action = actor.act(domain);
        let out = domain.step(&action)?;
        total += out.reward;
        actor.stepped(&out, domain);
        if out.done() {
            return Ok(EpisodeResult {
                undiscounted_return: total,
                steps: domain.elapsed(),
                success: domain.succeeded(),
                terminated: out.terminated,
                measures: checked_measures(domain)?,
            });
        }
    }
}

/// The domain's measures after an episode, one finite value per name (a domain
/// defined elsewhere is held to it here, as an external server is by its client).
fn checked_measures(domain: &dyn Domain) -> Result<Vec<f64>> {
    let (names, values) = (domain.measure_names(), domain.measures());
    let bad = |message: String| crate::Error::Domain {
        domain: domain.name(),
        message,
    };
    if values.len() != names.len() {
        return Err(bad(format!(
            "{} measure values for the {} names it reports ({})",
            values.len(),
            names.len(),
            names.join(", ")
        )));
    }
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad(format!(
            "measure `{}` is {} at the end of an episode",
            names[k], values[k]
        )));
    }
    Ok(values.to_vec())
}

/// Lets every recurrent basis policy but `acting` see `obs` and the action that was
/// `taken`, so that its state follows the trajectory that happened (a rule that
/// composes basis policies calls this once per step).
pub fn observe_others<'a>(
    basis: impl IntoIterator<Item = &'a dyn Policy>,
    memories: &mut [Memory],
    obs: &[f64],
    acting: usize,
    taken: &Action,
) {
    for (j, p) in basis.into_iter().enumerate() {
        if j != acting && p.is_recurrent() {
            p.observe(obs, taken, &mut memories[j]);
        }
    }
}
