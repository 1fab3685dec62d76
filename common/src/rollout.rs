//! Rollouts of a network policy: the meta-policy task (the network picks which basis
//! policy acts, one-step options) and the new-policy baseline (the network acts on
//! the domain's own actions). Workers run these; the learner never simulates.
//!
//! Episode `i` of iteration `t` uses the seed `derive(run_seed, [EPISODE, t, i])`
//! alone, so its trajectory depends on nothing but (weights, seed).

use crate::Result;
use crate::domains::{Action, Domain, StepOutcome};
use crate::episode::{self, Actor, observe_others};
use crate::networks::PolicyNetwork;
use crate::networks::distributions::Distribution;
use crate::policies::{Memory, Policy};
use crate::seed::{self, SimRng, stream};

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
    /// The domain's measures after the last step. Like `positions`, kept by the
    /// simulation that ran the episode (the final evaluation's own) and not shipped.
    pub measures: Vec<f64>,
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

/// The seed of training episode `episode` of iteration `iteration`.
pub fn training_episode_seed(run_seed: u64, iteration: u64, episode: u64) -> u64 {
    seed::derive(run_seed, &[stream::EPISODE, iteration, episode])
}

/// Simulates one episode of `domain` under `network` with its acting parameters
/// (`PolicyNetwork::acting_parameters`, prepared once per weight version).
pub fn rollout(
    domain: &mut dyn Domain,
    network: &dyn PolicyNetwork,
    acting: &[f64],
    controller: &Controller,
    seed: u64,
) -> Result<Trajectory> {
    let mut recorder = Recorder {
        network,
        acting,
        controller,
        dist: network.distribution(),
        choice_rng: seed::rng(seed::derive(seed, &[stream::POLICY, 0])),
        basis_rng: seed::rng(seed::derive(seed, &[stream::POLICY, 1])),
        memory: network.initial_memory(acting),
        basis_memory: match controller {
            Controller::Meta { basis } => basis.iter().map(|p| p.initial_memory()).collect(),
            Controller::Direct => Vec::new(),
        },
        traj: Trajectory {
            obs_dim: domain.obs_dim(),
            ..Default::default()
        },
    };
    let end = episode::run(domain, seed, &mut recorder)?;
    let mut traj = recorder.traj;
    traj.terminated = end.terminated;
    traj.success = end.success;
    traj.measures = end.measures;
    Ok(traj)
}

/// The network acting (directly or through a basis policy), recording the trajectory.
struct Recorder<'a> {
    network: &'a dyn PolicyNetwork,
    acting: &'a [f64],
    controller: &'a Controller<'a>,
    dist: Distribution,
    choice_rng: SimRng,
    basis_rng: SimRng,
    memory: Memory,
    basis_memory: Vec<Memory>,
    traj: Trajectory,
}

impl Actor for Recorder<'_> {
    fn act(&mut self, domain: &dyn Domain) -> Action {
        let obs = domain.observation();
        let s = domain.state();
        let at = |k: usize| s.get(k).copied().unwrap_or(0.0);
        self.traj.positions.push([at(0), at(1)]);
        let dist_params = self.network.step(self.acting, &mut self.memory, obs);
        let action = match (self.dist, self.controller) {
            (Distribution::Categorical { .. }, Controller::Meta { basis }) => {
                let j = self
                    .dist
                    .sample_discrete(&dist_params, &mut self.choice_rng);
                self.network.record_action(&mut self.memory, j);
                self.traj.choices.push(j);
                let action =
                    basis[j].act_in(domain, &mut self.basis_memory[j], &mut self.basis_rng);
                // Recurrent basis policies see every observation, chosen or not.
                observe_others(
                    basis.iter().map(|b| b.as_ref()),
                    &mut self.basis_memory,
                    obs,
                    j,
                    &action,
                );
                action
            }
            (Distribution::Categorical { .. }, Controller::Direct) => {
                let a = self
                    .dist
                    .sample_discrete(&dist_params, &mut self.choice_rng);
                self.network.record_action(&mut self.memory, a);
                self.traj.choices.push(a);
                Action::Discrete(a)
            }
            (Distribution::DiagGaussian { .. }, Controller::Direct) => {
                let u = self
                    .dist
                    .sample_continuous(&dist_params, &mut self.choice_rng);
                self.traj.continuous_actions.extend_from_slice(&u);
                Action::Continuous(u)
            }
            (Distribution::DiagGaussian { .. }, Controller::Meta { .. }) => {
                unreachable!("a meta-policy's choice is discrete")
            }
        };
        self.traj.observations.extend_from_slice(obs);
        action
    }

    fn stepped(&mut self, outcome: &StepOutcome, _domain: &dyn Domain) {
        self.traj.rewards.push(outcome.reward);
    }
}
