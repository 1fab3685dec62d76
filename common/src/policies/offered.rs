//! `environment`: a basis policy that lives beside an external domain's environment
//! (a hand-written controller in the server's Python, say). The server sends, with
//! every observation, the action each of its basis policies takes there
//! ([`Domain::offered_actions`]); this policy is the index of one of them.

use serde::{Deserialize, Serialize};

use super::{Memory, Policy};
use crate::domains::{Action, ActionSpace, Domain};
use crate::seed::SimRng;

/// Which of the server's basis policies (its place in the spec's list).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OfferedParameters {
    pub index: usize,
}

#[derive(Clone, Debug)]
pub struct OfferedPolicy {
    index: usize,
    obs_dim: usize,
    action_space: ActionSpace,
}

impl OfferedPolicy {
    pub fn new(index: usize, obs_dim: usize, action_space: ActionSpace) -> Self {
        OfferedPolicy {
            index,
            obs_dim,
            action_space,
        }
    }

    /// An action no domain admits, so that acting without the environment (or
    /// where it offers nothing) fails the step with an error instead of acting at
    /// random.
    fn unavailable(&self) -> Action {
        match self.action_space {
            ActionSpace::Discrete { .. } => Action::Discrete(usize::MAX),
            ActionSpace::Continuous { dim, .. } => Action::Continuous(vec![f64::NAN; dim.max(1)]),
        }
    }
}

impl Policy for OfferedPolicy {
    fn kind(&self) -> &'static str {
        "environment"
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn act(&self, _obs: &[f64], _memory: &mut Memory, _rng: &mut SimRng) -> Action {
        self.unavailable()
    }

    fn act_in(&self, domain: &dyn Domain, _memory: &mut Memory, _rng: &mut SimRng) -> Action {
        domain
            .offered_actions()
            .get(self.index)
            .cloned()
            .unwrap_or_else(|| self.unavailable())
    }
}
