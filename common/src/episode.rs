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

/// Runs one episode of `domain` from `seed` with `actor`.
pub fn run(domain: &mut dyn Domain, seed: u64, actor: &mut dyn Actor) -> Result<EpisodeResult> {
    let mut total = 0.0;
    domain.reset(seed);
    loop {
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
                measures: domain.measures().to_vec(),
            });
        }
    }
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
