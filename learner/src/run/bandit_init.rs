//! `train.init = "bandit"`, the paper's first open question ("use MAB to initialize
//! policy gradient iterations such that the meta policy learning iterations at least
//! begin with a performance no worse than the best basis policy"):
//!
//! 1. UCB1 best-in-set plays whole episodes, one basis policy each, for
//!    `train.bandit.steps` env steps and at least one episode of each policy (on
//!    the learner, from the run's seed: the same whatever the workers; none with a
//!    single basis policy, nothing to choose). It is not interrupted by a stop
//!    signal: 5,000 steps take well under a second on the paper's domains;
//! 2. its choice is the basis policy with the best mean return;
//! 3. the meta-policy's seeded parameters are changed to pick that policy with
//!    `train.bandit.probability` at every state (`Architecture::lean_towards`), the
//!    rest spread over the others so that TRPO can still leave it.
//!
//! The bandit's steps count in the run's env steps. `bandit.json` keeps what it did:
//! a resumed run reads it rather than playing again.

use metapolicy_common::composition::ucb::{UcbBudget, UcbTrace, best_in_set};
use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::policies::Policy;
use metapolicy_common::seed::{self, stream};
use metapolicy_common::simulation::Simulation;
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::error::{Error, Result};
use crate::record::{Record, RecordFile};

/// What the bandit did before TRPO, and how the meta-policy started.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BanditStart {
    /// Env steps the bandit played (in the run's env steps).
    pub env_steps: u64,
    pub episodes: usize,
    /// The basis policy the meta-policy starts leaning on, and its name.
    pub choice: usize,
    pub choice_name: String,
    /// Its mean return over the episodes the bandit gave it (none when there is a
    /// single basis policy: nothing to choose, no episode played).
    pub choice_mean_return: Option<f64>,
    /// The probability of that choice the output layer's biases give.
    pub probability: f64,
    pub trace: UcbTrace,
}

/// Plays the bandit of `cfg` over the simulation's basis policies and leans
/// `params` (the run's seeded initial parameters) on its choice.
pub fn start(
    cfg: &ExperimentConfig,
    simulation: &Simulation,
    basis_names: &[String],
    params: &mut [f64],
) -> Result<BanditStart> {
    let policies: Vec<&dyn Policy> = simulation.basis().iter().map(|p| p.as_ref()).collect();
    let mut domain = simulation.domain().box_clone();
    let trace = if policies.len() > 1 {
        best_in_set(
            domain.as_mut(),
            &policies,
            UcbBudget::Steps(cfg.train.bandit.steps),
            seed::derive(cfg.seed, &[stream::BANDIT]),
        )?
    } else {
        UcbTrace {
            chosen: Vec::new(),
            returns: Vec::new(),
            steps: Vec::new(),
            steps_to_settle: None,
            settled_on: None,
        }
    };
    let choice = trace.settled_on.unwrap_or(0);
    let played: Vec<f64> = trace
        .chosen
        .iter()
        .zip(&trace.returns)
        .filter(|(c, _)| **c == choice)
        .map(|(_, r)| *r)
        .collect();
    let choice_mean_return =
        (!played.is_empty()).then(|| played.iter().sum::<f64>() / played.len() as f64);
    let probability = simulation
        .architecture()
        .lean_towards(params, choice, cfg.train.bandit.probability)
        .ok_or_else(|| {
            Error::invalid(
                "train.init",
                "\"bandit\" needs a categorical meta-policy over the basis policies",
            )
        })?;
    let start = BanditStart {
        env_steps: trace.steps.iter().sum::<usize>() as u64,
        episodes: trace.chosen.len(),
        choice,
        choice_name: basis_names.get(choice).cloned().unwrap_or_default(),
        choice_mean_return,
        probability,
        trace,
    };
    info!(
        choice = %start.choice_name,
        mean_return = start.choice_mean_return.unwrap_or(f64::NAN),
        env_steps = start.env_steps,
        episodes = start.episodes,
        "the bandit chose the basis policy the meta-policy starts from"
    );
    Ok(start)
}

/// A run's `bandit.json`.
pub type BanditFile = RecordFile<BanditStart>;

impl Record for BanditStart {
    const FILE: &'static str = "bandit.json";
    const WHAT: &'static str = "bandit start";
}
