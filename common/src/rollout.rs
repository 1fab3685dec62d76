//! Rollouts of a network policy: the meta-policy task (the network picks which basis
//! policy acts, one-step options) and the new-policy baseline (the network acts on
//! the domain's own actions). Workers run these; the learner never simulates.
//!
//! Episode `i` of iteration `t` uses the seed `derive(run_seed, [EPISODE, t, i])`
//! alone, so its trajectory depends on nothing but (weights, seed).

use crate::Result;
use crate::domains::{Action, Domain};
use crate::networks::PolicyNetwork;
use crate::networks::distributions::Distribution;
use crate::policies::{Memory, Policy};
use crate::seed::{self, stream};

/// What the network's choices mean.
pub enum Controller<'a> {
    /// Choice j lets `basis[j]` act this step.
    Meta { basis: &'a [Box<dyn Policy>] },
    /// The network's sample is the domain's action.
    Direct,
}

/// One simulated episode, as it is shipped to the learner.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    pub obs_dim: usize,
    /// What the network observed at each step (row-major).
    pub observations: Vec<f64>,
    /// The network's discrete choice at each step (empty for continuous actions).
    pub choices: Vec<usize>,
    /// The network's continuous action at each step (empty for discrete ones).
    pub continuous_actions: Vec<f64>,
    pub rewards: Vec<f64>,
    /// True position of the car (or point) before each step, for the switching map.
    pub positions: Vec<[f64; 2]>,
    pub terminated: bool,
    pub success: bool,
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn undiscounted_return(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

/// The seed of episode `episode` of iteration `iteration`.
pub fn episode_seed(run_seed: u64, iteration: u64, episode: u64) -> u64 {
    seed::derive(run_seed, &[stream::EPISODE, iteration, episode])
}

/// Simulates one episode of `domain` under `network` with `params`.
pub fn rollout(
    domain: &mut dyn Domain,
    network: &dyn PolicyNetwork,
    params: &[f64],
    controller: &Controller,
    seed: u64,
) -> Result<Trajectory> {
    let mut choice_rng = seed::rng(seed::derive(seed, &[stream::POLICY, 0]));
    let mut basis_rng = seed::rng(seed::derive(seed, &[stream::POLICY, 1]));
    let dist = network.distribution();
    let mut memory = network.initial_memory(params);
    let mut basis_memory: Vec<Memory> = match controller {
        Controller::Meta { basis } => basis.iter().map(|p| p.initial_memory()).collect(),
        Controller::Direct => Vec::new(),
    };
    let obs_dim = domain.obs_dim();
    let mut traj = Trajectory {
        obs_dim,
        ..Default::default()
    };
    domain.reset(seed);
    loop {
        let obs = domain.observation().to_vec();
        let s = domain.state();
        traj.positions.push([s[0], s[1]]);
        let dist_params = network.step(params, &mut memory, &obs);
        let action = match (dist, controller) {
            (Distribution::Categorical { .. }, Controller::Meta { basis }) => {
                let j = dist.sample_discrete(&dist_params, &mut choice_rng);
                network.record_action(&mut memory, j);
                traj.choices.push(j);
                let action = basis[j].act(&obs, &mut basis_memory[j], &mut basis_rng);
                // Recurrent basis policies see every observation, chosen or not.
                for (k, p) in basis.iter().enumerate() {
                    if k != j && p.is_recurrent() {
                        p.observe(&obs, &action, &mut basis_memory[k]);
                    }
                }
                action
            }
            (Distribution::Categorical { .. }, Controller::Direct) => {
                let a = dist.sample_discrete(&dist_params, &mut choice_rng);
                network.record_action(&mut memory, a);
                traj.choices.push(a);
                Action::Discrete(a)
            }
            (Distribution::DiagGaussian { .. }, Controller::Direct) => {
                let u = dist.sample_continuous(&dist_params, &mut choice_rng);
                traj.continuous_actions.extend_from_slice(&u);
                Action::Continuous(u)
            }
            (Distribution::DiagGaussian { .. }, Controller::Meta { .. }) => {
                unreachable!("a meta-policy's choice is discrete")
            }
        };
        traj.observations.extend_from_slice(&obs);
        let out = domain.step(&action)?;
        traj.rewards.push(out.reward);
        if out.done() {
            traj.terminated = out.terminated;
            traj.success = domain.succeeded();
            return Ok(traj);
        }
    }
}
