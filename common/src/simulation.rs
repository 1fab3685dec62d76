//! What a rollout worker simulates: an experiment's domain, its policy network and
//! basis policies, built once from the config and the basis policy files. The
//! learner's local workers and the remote `worker --connect` use this one type, so
//! an episode is the same function of (weights, run seed, iteration, index)
//! wherever it runs.

use std::sync::Arc;

use crate::config::{ExperimentConfig, PolicyKind};
use crate::domains::Domain;
use crate::networks::PolicyNetwork;
use crate::networks::input_scaling::InputScaling;
use crate::policies::Policy;
use crate::policies::file::PolicyFile;
use crate::policies::network::Architecture;
use crate::rollout::{Controller, Trajectory, rollout, training_episode_seed};
use crate::{Error, Result};

/// An experiment's simulation; [`Simulation::fork`] gives each rollout thread its own
/// domain (policies and network are shared, read-only).
pub struct Simulation {
    domain: Box<dyn Domain>,
    architecture: Architecture,
    input_scaling: Option<InputScaling>,
    network: Arc<dyn PolicyNetwork>,
    basis: Arc<Vec<Box<dyn Policy>>>,
    policy: PolicyKind,
    run_seed: u64,
    /// The weights the last training episode ran, prepared.
    prepared: Option<PreparedWeights>,
}

/// A weight vector and its acting form (the network's weights transposed for single
/// steps), made once and shared by the episodes that run it.
pub struct PreparedWeights {
    params: Arc<Vec<f64>>,
    acting: Vec<f64>,
}

impl PreparedWeights {
    /// The acting form of the weights.
    pub fn acting(&self) -> &[f64] {
        &self.acting
    }
}

impl Simulation {
    /// Builds the simulation of `cfg` over the basis policies in `files` (none for a
    /// new-policy experiment); each must fit the domain.
    pub fn new(cfg: &ExperimentConfig, files: &[PolicyFile]) -> Result<Self> {
        let domain = cfg.domain.build()?;
        let basis: Vec<Box<dyn Policy>> = files
            .iter()
            .map(|f| {
                let p = f.build()?;
                p.fits(domain.as_ref())
                    .map_err(|misfit| Error::PolicyMismatch {
                        policy: f.name.clone(),
                        kind: f.policy.kind(),
                        domain: domain.name().to_string(),
                        misfit,
                    })?;
                Ok(p)
            })
            .collect::<Result<_>>()?;
        if cfg.train.policy == PolicyKind::Meta && basis.is_empty() {
            return Err(Error::invalid(
                "basis",
                "a meta-policy needs at least one basis policy (none came from the domain, \
                 [basis] files or distractors)",
            ));
        }
        let architecture =
            Architecture::for_experiment(cfg, domain.obs_dim(), domain.action_space(), basis.len());
        // Before anything of the network's size is allocated, here or on a worker.
        crate::footprint::Footprint::of(&architecture, cfg.train.batch_size)
            .check(crate::footprint::memory_limit_gib(cfg))?;
        let input_scaling = if cfg.train.normalize_observations {
            let bounds = domain.observation_bounds();
            let scaling = InputScaling::from_bounds(&bounds.low, &bounds.high);
            scaling.check(domain.obs_dim()).map_err(|message| {
                Error::invalid(
                    "train.normalize_observations",
                    format!("the domain's observation bounds give no usable scaling: {message}"),
                )
            })?;
            Some(scaling)
        } else {
            None
        };
        Ok(Simulation {
            network: Arc::from(architecture.build_scaled(input_scaling.as_ref())),
            architecture,
            input_scaling,
            domain,
            basis: Arc::new(basis),
            policy: cfg.train.policy,
            run_seed: cfg.seed,
            prepared: None,
        })
    }

    /// The same simulation with a domain of its own, for another thread.
    pub fn fork(&self) -> Simulation {
        Simulation {
            domain: self.domain.box_clone(),
            architecture: self.architecture.clone(),
            input_scaling: self.input_scaling.clone(),
            network: self.network.clone(),
            basis: self.basis.clone(),
            policy: self.policy,
            run_seed: self.run_seed,
            prepared: None,
        }
    }

    /// Training episode `episode` of `iteration` with the weights `params`: prepared
    /// for acting once per weight version (the `Arc` every episode of an iteration
    /// shares), not once per episode.
    pub fn training_episode(
        &mut self,
        params: &Arc<Vec<f64>>,
        iteration: u64,
        episode: u64,
    ) -> Result<Trajectory> {
        let current = self
            .prepared
            .as_ref()
            .is_some_and(|w| Arc::ptr_eq(&w.params, params));
        if !current {
            self.prepared = Some(self.prepare(params.clone())?);
        }
        let weights = self.prepared.take().expect("prepared just above");
        let seed = training_episode_seed(self.run_seed, iteration, episode);
        let trajectory = self.episode(&weights, seed);
        self.prepared = Some(weights);
        trajectory
    }

    /// `params` in the form the network acts from, checked against its size.
    pub fn prepare(&self, params: Arc<Vec<f64>>) -> Result<PreparedWeights> {
        let expected = self.network.parameter_count();
        if params.len() != expected {
            return Err(Error::ParameterCount {
                got: params.len(),
                expected,
            });
        }
        let acting = self.network.acting_parameters(&params);
        Ok(PreparedWeights { params, acting })
    }

    /// One episode from `seed` with prepared weights.
    pub fn episode(&mut self, weights: &PreparedWeights, seed: u64) -> Result<Trajectory> {
        // Weights another simulation prepared, for another network, are refused.
        let expected = self.network.parameter_count();
        if weights.acting.len() != expected {
            return Err(Error::ParameterCount {
                got: weights.acting.len(),
                expected,
            });
        }
        let controller = match self.policy {
            PolicyKind::Meta => Controller::Meta { basis: &self.basis },
            PolicyKind::New => Controller::Direct,
        };
        let (domain, network) = (&mut self.domain, self.network.as_ref());
        crate::episode::retrying_lost(seed, || {
            rollout(domain.as_mut(), network, &weights.acting, &controller, seed)
        })
    }

    pub fn domain(&self) -> &dyn Domain {
        self.domain.as_ref()
    }

    pub fn architecture(&self) -> &Architecture {
        &self.architecture
    }

    /// The observation scaling in front of the network, if the config asks for one.
    pub fn input_scaling(&self) -> Option<&InputScaling> {
        self.input_scaling.as_ref()
    }

    pub fn network(&self) -> &dyn PolicyNetwork {
        self.network.as_ref()
    }

    pub fn basis(&self) -> &[Box<dyn Policy>] {
        &self.basis
    }
}
