//! What a domain says about its basis policies and its drawings, so that no code
//! outside `domains/` needs to know one domain from another:
//!
//! - [`DomainConfig::basis_recipe`]: the map each basis policy is made on, and the
//!   task on which SPEC 3.2 / 3.4 says they must fail alone and succeed composed;
//! - [`DomainConfig::without_noise`], [`DomainConfig::with_exploring_starts`]: the
//!   variants basis training and the baselines use;
//! - [`DomainConfig::basis_training_maps`]: the dynamics each basis policy knew
//!   (the transition estimator's densities);
//! - [`DomainConfig::layout`]: what a switching map draws.

use super::DomainConfig;
use super::car_sd::{CarSdConfig, SplitDynamics};
use super::hybrid::{HybridConfig, HybridWorld, LinearModel};
use crate::Result;

/// How a domain's basis policies are made and checked.
#[derive(Clone, Debug)]
pub struct BasisRecipe {
    /// One entry per basis policy, in the order the meta-policy sees them.
    pub policies: Vec<BasisMap>,
    /// The task the basis policies are composed on; `None` where a single policy is
    /// the whole solution (Car-Barrier's viable policy).
    pub mixed: Option<MixedTask>,
}

/// One basis policy: where it is made and what it must show there.
#[derive(Clone, Debug)]
pub struct BasisMap {
    /// The policy's name (and file stem).
    pub name: String,
    /// The map it is made on, with the experiment's sensing noise (a trainer that
    /// learns noiselessly removes it).
    pub map: DomainConfig,
    /// Keeps this policy's training and evaluation seeds apart from the others'.
    pub salt: u64,
    /// The criterion "reaches the goal on its own map" (success >= 90%), as worded.
    pub own_map_claim: String,
    /// The criterion on the mixed task alone, as worded (with `MixedTask::alone_below`).
    pub alone_claim: String,
    /// Hybrid Control: the linear model the policy controls (its LQR gain is the
    /// policy); `None` for the trained car policies.
    pub linear_model: Option<LqrTarget>,
}

/// The model an LQR basis policy is computed for.
#[derive(Clone, Debug)]
pub struct LqrTarget {
    pub model: LinearModel,
    /// The control bound of the domain.
    pub u_max: f64,
    /// What the policy file records about the model.
    pub metadata: serde_json::Value,
}

/// The task that mixes the basis policies' dynamics (noiseless).
#[derive(Clone, Debug)]
pub struct MixedTask {
    pub map: DomainConfig,
    /// A basis policy alone must succeed in less than this share of episodes.
    pub alone_below: f64,
    /// The region-matched composition of the first `composed` policies (region k
    /// -> policy k) must succeed in >= 90%.
    pub composed: usize,
    /// That criterion, as worded.
    pub composed_claim: String,
}

/// What a switching map draws of a domain, in the coordinates of `Domain::state`.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// [xmin, xmax, ymin, ymax]
    pub room: [f64; 4],
    pub goal: [f64; 2],
    pub goal_radius: f64,
    /// The radius of a dynamics region around the goal (Car-SD's slip region).
    pub region_radius: Option<f64>,
    /// [xmin, xmax, ymin, ymax] of a barrier.
    pub barrier: Option<[f64; 4]>,
}

impl DomainConfig {
    /// The same domain with sensing noise off.
    pub fn without_noise(&self) -> DomainConfig {
        let mut d = self.clone();
        match &mut d {
            DomainConfig::Rccar(c) => c.noise = None,
            DomainConfig::CarSd(c) => c.noise = None,
            DomainConfig::CarBarrier(c) => c.noise = None,
            DomainConfig::Hybrid(c) => c.noise = None,
            DomainConfig::External(_) | DomainConfig::Registered(_) => {}
        }
        d
    }

    /// The same domain with this share of episodes starting anywhere (the car rooms
    /// that support it; the others are returned unchanged).
    pub fn with_exploring_starts(&self, share: f64) -> DomainConfig {
        let mut d = self.clone();
        match &mut d {
            DomainConfig::CarSd(c) => c.exploring_starts = share,
            DomainConfig::CarBarrier(c) => c.exploring_starts = share,
            DomainConfig::Rccar(_)
            | DomainConfig::Hybrid(_)
            | DomainConfig::External(_)
            | DomainConfig::Registered(_) => {}
        }
        d
    }

    /// The basis policies this domain is composed from, or `None` for a domain with
    /// no basis-policy recipe (`rccar`, RLPy's room for cross-checks; `external`,
    /// whose basis policies are its server's or the config's files).
    pub fn basis_recipe(&self) -> Option<BasisRecipe> {
        match self {
            DomainConfig::CarSd(sd) => Some(car_sd_recipe(sd)),
            DomainConfig::CarBarrier(_) => {
                let name = "car-barrier-viable".to_string();
                Some(BasisRecipe {
                    policies: vec![BasisMap {
                        own_map_claim: format!("{name} reaches the goal"),
                        alone_claim: String::new(),
                        name,
                        map: self.clone(),
                        salt: 1,
                        linear_model: None,
                    }],
                    mixed: None,
                })
            }
            DomainConfig::Hybrid(h) => Some(hybrid_recipe(h)),
            DomainConfig::Rccar(_) | DomainConfig::External(_) | DomainConfig::Registered(_) => {
                None
            }
        }
    }

    /// The basis policies the domain itself offers: an external domain's server's
    /// own, or a registered domain's (as `environment` policy files, in the
    /// domain's order; an external domain connects to its server to read its spec);
    /// `None` for the built-in domains, whose basis policies come from their recipe
    /// or from files.
    pub fn offered_basis(&self) -> Result<Option<Vec<crate::policies::file::PolicyFile>>> {
        use crate::policies::file::{PolicyFile, PolicyParameters};
        use crate::policies::offered::OfferedParameters;
        let domain: Box<dyn super::Domain> = match self {
            DomainConfig::External(external) => Box::new(external.build()?),
            DomainConfig::Registered(registered) => registered.build()?,
            _ => return Ok(None),
        };
        let files = domain
            .offered_policies()
            .iter()
            .enumerate()
            .map(|(index, name)| {
                PolicyFile::new(
                    name.clone(),
                    domain.obs_dim(),
                    domain.action_space().clone(),
                    PolicyParameters::Environment(OfferedParameters { index }),
                )
            })
            .collect();
        Ok(Some(files))
    }

    /// The noiseless dynamics each of `policies` basis policies was made in, in the
    /// recipe's order and repeating it (the random distractors were made nowhere; they
    /// get the recipe's maps in turn).
    pub fn basis_training_maps(&self, policies: usize) -> Result<Vec<Box<dyn super::Domain>>> {
        let maps: Vec<DomainConfig> = match self.basis_recipe() {
            Some(recipe) => recipe.policies.into_iter().map(|p| p.map).collect(),
            None => vec![self.clone()],
        };
        maps.iter()
            .cycle()
            .take(policies)
            .map(|m| m.without_noise().build())
            .collect()
    }

    /// What a switching map draws of this domain (`None`: the domain has no map; an
    /// external domain's positions are drawn in the box they span).
    pub fn layout(&self) -> Option<Layout> {
        Some(match self {
            DomainConfig::External(_) | DomainConfig::Registered(_) => return None,
            DomainConfig::CarSd(c) => Layout {
                room: c.room.into(),
                goal: c.goal,
                goal_radius: c.goal_radius,
                region_radius: (c.dynamics == SplitDynamics::Split).then_some(c.slip_radius),
                barrier: None,
            },
            DomainConfig::CarBarrier(c) => Layout {
                room: c.room.into(),
                goal: c.goal,
                goal_radius: c.goal_radius,
                region_radius: None,
                barrier: Some(c.barrier.into()),
            },
            DomainConfig::Rccar(c) => Layout {
                room: c.room.into(),
                goal: c.goal,
                goal_radius: c.goal_radius,
                region_radius: None,
                barrier: None,
            },
            // Hybrid Control's state is the error e = p - g: the map in error coordinates.
            DomainConfig::Hybrid(c) => Layout {
                room: [
                    -c.goal[0],
                    c.map_size - c.goal[0],
                    -c.goal[1],
                    c.map_size - c.goal[1],
                ],
                goal: [0.0, 0.0],
                goal_radius: c.success_radius,
                region_radius: None,
                barrier: None,
            },
        })
    }
}

/// Car-SD: a policy on a D1-only map and one on a D2-only map; the split task mixes
/// them (region 0 is the slip region, D1's).
fn car_sd_recipe(sd: &CarSdConfig) -> BasisRecipe {
    let task = "the split-dynamics task";
    let policies = [
        ("car-sd-d1", SplitDynamics::D1),
        ("car-sd-d2", SplitDynamics::D2),
    ]
    .into_iter()
    .enumerate()
    .map(|(i, (name, dynamics))| BasisMap {
        name: name.into(),
        map: DomainConfig::CarSd(CarSdConfig {
            dynamics,
            ..sd.clone()
        }),
        salt: 1 + i as u64,
        own_map_claim: format!("{name} reaches the goal on its own map"),
        alone_claim: format!("{name} alone on {task}"),
        linear_model: None,
    })
    .collect();
    BasisRecipe {
        policies,
        mixed: Some(MixedTask {
            map: DomainConfig::CarSd(CarSdConfig {
                noise: None,
                ..sd.clone()
            }),
            alone_below: 0.4,
            composed: 2,
            composed_claim: format!("the region-matched composition on {task}"),
        }),
    }
}

/// Hybrid Control: the LQR controller of every model, each on a map with its model
/// everywhere; the partitioned map mixes the first `partition_psi_deg.len()`.
fn hybrid_recipe(h: &HybridConfig) -> BasisRecipe {
    let world = HybridWorld::generate(h);
    let policies = world
        .models
        .iter()
        .enumerate()
        .map(|(i, model)| {
            let name = format!("hybrid-lqr-{i}");
            BasisMap {
                own_map_claim: format!("{name} reaches the goal on its own model's map"),
                alone_claim: format!("{name} alone on the partitioned map (at most 20%)"),
                name,
                map: DomainConfig::Hybrid(HybridConfig {
                    single_model: Some(i as i64),
                    ..h.clone()
                }),
                salt: 1 + i as u64,
                linear_model: Some(LqrTarget {
                    model: model.clone(),
                    u_max: h.u_max,
                    metadata: serde_json::json!({
                        "model": i,
                        "psi_deg": model.psi.to_degrees(),
                        "map_seed": h.map_seed,
                    }),
                }),
            }
        })
        .collect();
    BasisRecipe {
        policies,
        mixed: Some(MixedTask {
            map: DomainConfig::Hybrid(HybridConfig {
                noise: None,
                ..h.clone()
            }),
            alone_below: 0.2 + 1e-12,
            composed: h.partition_psi_deg.len(),
            composed_claim: "the region-matched composition on the partitioned map".into(),
        }),
    }
}
