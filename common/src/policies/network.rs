//! `trpo`: a policy this system trained (categorical MLP or GRU, Gaussian MLP), as a
//! basis policy or as the final policy of a run.

use serde::{Deserialize, Serialize};

use super::{InvalidParameters, Memory, Policy};
use crate::config::{ExperimentConfig, PolicyKind};
use crate::domains::{Action, ActionSpace};
use crate::networks::categorical_gru::CategoricalGru;
use crate::networks::categorical_mlp::CategoricalMlp;
use crate::networks::distributions::Distribution;
use crate::networks::gaussian_mlp::GaussianMlp;
use crate::networks::input_scaling::{InputScaling, ScaledInput};
use crate::networks::{NetworkKind, PolicyNetwork};
use crate::seed::SimRng;

/// The architecture of a trained network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "network", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Architecture {
    CategoricalMlp {
        obs_dim: usize,
        hidden: Vec<usize>,
        choices: usize,
    },
    CategoricalGru {
        obs_dim: usize,
        hidden: usize,
        choices: usize,
    },
    GaussianMlp {
        obs_dim: usize,
        hidden: Vec<usize>,
        dim: usize,
    },
}

impl Architecture {
    pub fn build(&self) -> Box<dyn PolicyNetwork> {
        match self {
            Architecture::CategoricalMlp {
                obs_dim,
                hidden,
                choices,
            } => Box::new(CategoricalMlp::new(*obs_dim, hidden, *choices)),
            Architecture::CategoricalGru {
                obs_dim,
                hidden,
                choices,
            } => Box::new(CategoricalGru::new(*obs_dim, *hidden, *choices)),
            Architecture::GaussianMlp {
                obs_dim,
                hidden,
                dim,
            } => Box::new(GaussianMlp::new(*obs_dim, hidden, *dim, 0.0)),
        }
    }

    /// The network an experiment trains: categorical over the basis policies for a
    /// meta-policy, over the domain's actions for a new discrete policy, Gaussian for
    /// a new continuous one.
    pub fn for_experiment(
        cfg: &ExperimentConfig,
        obs_dim: usize,
        action_space: &ActionSpace,
        basis: usize,
    ) -> Architecture {
        let t = &cfg.train;
        let choices = match (t.policy, action_space) {
            (PolicyKind::Meta, _) => Some(basis),
            (PolicyKind::New, ActionSpace::Discrete { n }) => Some(*n),
            (PolicyKind::New, ActionSpace::Continuous { .. }) => None,
        };
        match (choices, t.network, action_space) {
            (Some(choices), NetworkKind::Mlp, _) => Architecture::CategoricalMlp {
                obs_dim,
                hidden: t.hidden_sizes.clone(),
                choices,
            },
            (Some(choices), NetworkKind::Gru, _) => Architecture::CategoricalGru {
                obs_dim,
                hidden: t.gru_hidden,
                choices,
            },
            (None, _, ActionSpace::Continuous { dim, .. }) => Architecture::GaussianMlp {
                obs_dim,
                hidden: t.hidden_sizes.clone(),
                dim: *dim,
            },
            (None, _, ActionSpace::Discrete { .. }) => unreachable!("discrete spaces have choices"),
        }
    }

    /// What the network's outputs choose among: its categories, or a vector of the
    /// Gaussian's dimension (unbounded: the domain clips it).
    pub fn action_space(&self) -> ActionSpace {
        match self {
            Architecture::CategoricalMlp { choices, .. }
            | Architecture::CategoricalGru { choices, .. } => ActionSpace::Discrete { n: *choices },
            Architecture::GaussianMlp { dim, .. } => ActionSpace::Continuous {
                dim: *dim,
                max_norm: f64::INFINITY,
            },
        }
    }

    /// The seeded initial parameters of a network to train; a Gaussian policy's
    /// log standard deviations start at `initial_log_std`.
    pub fn initial_parameters(&self, seed: u64, initial_log_std: f64) -> Vec<f64> {
        match self {
            Architecture::GaussianMlp {
                obs_dim,
                hidden,
                dim,
            } => GaussianMlp::new(*obs_dim, hidden, *dim, initial_log_std).initial_parameters(seed),
            other => other.build().initial_parameters(seed),
        }
    }

    /// Changes `params` of a categorical network so that it picks `choice` with
    /// about `probability` at every input, the rest spread evenly: the output layer's
    /// weights (its state-dependent part, still learned) shrunk a hundredfold, its
    /// biases log(p (k - 1) / (1 - p)) for `choice` and 0 for the others. Both
    /// categorical networks end with that layer, W_o (k x n) then b_o (k). Returns
    /// the probability the biases alone give (1 for a single choice), or `None` for
    /// a Gaussian network or a choice out of range.
    pub fn lean_towards(&self, params: &mut [f64], choice: usize, probability: f64) -> Option<f64> {
        let (n, k) = match self {
            Architecture::CategoricalMlp {
                obs_dim,
                hidden,
                choices,
            } => (hidden.last().copied().unwrap_or(*obs_dim), *choices),
            Architecture::CategoricalGru {
                hidden, choices, ..
            } => (*hidden, *choices),
            Architecture::GaussianMlp { .. } => return None,
        };
        if choice >= k || params.len() < k * n + k {
            return None;
        }
        if k == 1 {
            return Some(1.0);
        }
        let start = params.len() - (k * n + k);
        let (weights, biases) = params[start..].split_at_mut(k * n);
        weights.iter_mut().for_each(|w| *w *= 0.01);
        let lean = crate::math::ln(probability * (k - 1) as f64 / (1.0 - probability));
        for (j, b) in biases.iter_mut().enumerate() {
            *b = if j == choice { lean } else { 0.0 };
        }
        let e = crate::math::exp(lean);
        Some(e / (e + (k - 1) as f64))
    }

    /// The network with its observations scaled first, when `scaling` is given.
    pub fn build_scaled(&self, scaling: Option<&InputScaling>) -> Box<dyn PolicyNetwork> {
        match scaling {
            Some(s) => Box::new(ScaledInput::new(self.build(), s.clone())),
            None => self.build(),
        }
    }

    pub fn obs_dim(&self) -> usize {
        match self {
            Architecture::CategoricalMlp { obs_dim, .. }
            | Architecture::CategoricalGru { obs_dim, .. }
            | Architecture::GaussianMlp { obs_dim, .. } => *obs_dim,
        }
    }
}

/// What a `trpo` policy file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkParameters {
    pub architecture: Architecture,
    /// Observation scaling applied before the network (`train.normalize_observations`);
    /// absent in files of unscaled networks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_scaling: Option<InputScaling>,
    pub parameters: Vec<f64>,
}

/// A trained network acting as a policy: samples from its distribution.
pub struct NetworkPolicy {
    network: Box<dyn PolicyNetwork>,
    /// The parameters in the network's acting form (made once, at load).
    acting: Vec<f64>,
    obs_dim: usize,
    action_space: ActionSpace,
    recurrent: bool,
}

impl NetworkPolicy {
    pub fn from_parameters(p: &NetworkParameters) -> Result<Self, InvalidParameters> {
        Self::checked(p).map_err(InvalidParameters)
    }

    fn checked(p: &NetworkParameters) -> Result<Self, String> {
        if let Some(scaling) = &p.input_scaling {
            scaling.check(p.architecture.obs_dim())?;
        }
        let network = p.architecture.build_scaled(p.input_scaling.as_ref());
        if network.parameter_count() != p.parameters.len() {
            return Err(format!(
                "trpo network has {} parameters, its architecture needs {}",
                p.parameters.len(),
                network.parameter_count()
            ));
        }
        if !super::within_scale(&p.parameters) {
            return Err(format!(
                "trpo network parameters must be finite and at most {:e} in magnitude",
                super::MAX_PARAMETER
            ));
        }
        let action_space = match network.distribution() {
            Distribution::Categorical { n } => ActionSpace::Discrete { n },
            Distribution::DiagGaussian { dim } => ActionSpace::Continuous {
                dim,
                max_norm: f64::INFINITY,
            },
        };
        let recurrent = matches!(p.architecture, Architecture::CategoricalGru { .. });
        Ok(NetworkPolicy {
            acting: network.acting_parameters(&p.parameters),
            network,
            obs_dim: p.architecture.obs_dim(),
            action_space,
            recurrent,
        })
    }
}

impl Policy for NetworkPolicy {
    fn kind(&self) -> &'static str {
        "trpo"
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn initial_memory(&self) -> Memory {
        self.network.initial_memory(&self.acting)
    }

    fn act(&self, obs: &[f64], memory: &mut Memory, rng: &mut SimRng) -> Action {
        let d = self.network.step(&self.acting, memory, obs);
        match self.network.distribution() {
            dist @ Distribution::Categorical { .. } => {
                let a = dist.sample_discrete(&d, rng);
                self.network.record_action(memory, a);
                Action::Discrete(a)
            }
            dist @ Distribution::DiagGaussian { .. } => {
                Action::Continuous(dist.sample_continuous(&d, rng))
            }
        }
    }

    /// A recurrent policy that does not act still updates its state, with the
    /// action that was executed as its previous action (its GRU input).
    fn observe(&self, obs: &[f64], taken: &Action, memory: &mut Memory) {
        if self.recurrent {
            self.network.step(&self.acting, memory, obs);
            if let Action::Discrete(a) = taken {
                self.network.record_action(memory, *a);
            }
        }
    }

    fn is_recurrent(&self) -> bool {
        self.recurrent
    }
}
