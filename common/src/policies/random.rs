//! `random`: uniform random actions, the distractor of the paper's Car-Barrier runs.

use serde::{Deserialize, Serialize};

use super::{Memory, Policy};
use crate::domains::{Action, ActionSpace};
use crate::seed::{self, SimRng};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomParameters {}

/// Draws every action uniformly from the action space, from the caller's seeded rng.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    obs_dim: usize,
    action_space: ActionSpace,
}

impl RandomPolicy {
    pub fn new(obs_dim: usize, action_space: ActionSpace) -> Self {
        RandomPolicy {
            obs_dim,
            action_space,
        }
    }
}

impl Policy for RandomPolicy {
    fn kind(&self) -> &'static str {
        "random"
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn act(&self, _obs: &[f64], _memory: &mut Memory, rng: &mut SimRng) -> Action {
        match self.action_space {
            ActionSpace::Discrete { n } => {
                Action::Discrete(((seed::uniform(rng, 0.0, 1.0) * n as f64) as usize).min(n - 1))
            }
            ActionSpace::Continuous { dim, max_norm } => {
                // Uniform in the box of half-width max_norm; the domain clips the norm.
                Action::Continuous(
                    (0..dim)
                        .map(|_| seed::uniform(rng, -max_norm, max_norm))
                        .collect(),
                )
            }
        }
    }
}
