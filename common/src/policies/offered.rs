//! `environment`: a basis policy that lives beside an external domain's environment
//! (a hand-written controller in the server's Python, say). The server sends, with
//! every observation, the action each of its basis policies takes there
//! ([`Domain::offered_actions`]); this policy is the index of one of them.

use serde::{Deserialize, Serialize};

use super::{Memory, Misfit, Policy};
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
    /// The policy's name in the server's spec: a server that lists its policies in
    /// another order (another version of it, on another worker) is refused.
    name: String,
    obs_dim: usize,
    action_space: ActionSpace,
}

impl OfferedPolicy {
    pub fn new(index: usize, name: String, obs_dim: usize, action_space: ActionSpace) -> Self {
        OfferedPolicy {
            index,
            name,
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

    fn fits(&self, domain: &dyn Domain) -> Result<(), Misfit> {
        match domain.offered_policies().get(self.index) {
            Some(name) if *name == self.name => {}
            offered => {
                return Err(Misfit::NotOffered {
                    name: self.name.clone(),
                    index: self.index,
                    offered: offered.cloned(),
                });
            }
        }
        if self.obs_dim != domain.obs_dim() || self.action_space != *domain.action_space() {
            return Err(Misfit::Actions {
                policy: self.action_space.clone(),
                domain: domain.action_space().clone(),
            });
        }
        Ok(())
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
