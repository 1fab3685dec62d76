//! What both ends of the rollout protocol must agree on, beside the `.proto`: the
//! protocol version, the largest message, the heartbeat stamp, the weights' and the
//! trajectories' conversions (with the checks a received message must pass).

use metapolicy_common::domains::{ActionSpace, ValueRanges};
use metapolicy_common::rollout::Trajectory;

/// The protocol version both sides speak; a learner refuses workers of another.
/// (2: weights as bytes.)
pub const PROTOCOL_VERSION: u32 = 2;

/// Largest message accepted or sent (a 500-step trajectory is ~30 KiB).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// Largest magnitude of a continuous action in a trajectory (a policy's sample, which
/// no domain bounds before clipping): small enough that no batch's sums and
/// variances can overflow to infinity. Observations and rewards are held to the
/// domain's own [`ValueRanges`].
pub const MAX_ABS_VALUE: f64 = 1e9;

/// A heartbeat stamped with the sender's wall clock (for logs; never for ordering).
pub fn heartbeat_now() -> crate::Heartbeat {
    crate::Heartbeat {
        unix_millis: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
    }
}

/// The message of weights `version`: `params` as little-endian f64s, encoded once
/// and shared (cloning the message clones a reference to its bytes).
pub fn weights_to_message(version: u64, params: &[f64]) -> crate::Weights {
    let mut bytes = Vec::with_capacity(params.len() * 8);
    for p in params {
        bytes.extend_from_slice(&p.to_le_bytes());
    }
    crate::Weights {
        version,
        parameters: bytes.into(),
    }
}

/// Why received weights were refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InvalidWeights {
    #[error("weights version {version}: {bytes} bytes is not a whole number of f64s")]
    Ragged { version: u64, bytes: usize },
    #[error(
        "weights version {version} has {got} parameters, the experiment's network has {expected}"
    )]
    Count {
        version: u64,
        got: usize,
        expected: usize,
    },
    #[error("weights version {version}: parameter {index} is not finite")]
    NotFinite { version: u64, index: usize },
}

/// The parameters of a weights message, which must be `expected` finite f64s.
pub fn weights_from_message(
    w: &crate::Weights,
    expected: usize,
) -> Result<Vec<f64>, InvalidWeights> {
    let version = w.version;
    if !w.parameters.len().is_multiple_of(8) {
        return Err(InvalidWeights::Ragged {
            version,
            bytes: w.parameters.len(),
        });
    }
    let got = w.parameters.len() / 8;
    if got != expected {
        return Err(InvalidWeights::Count {
            version,
            got,
            expected,
        });
    }
    let params: Vec<f64> = w
        .parameters
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect();
    match params.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(InvalidWeights::NotFinite { version, index }),
        None => Ok(params),
    }
}

/// Which episode a trajectory message answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeId {
    pub iteration: u64,
    pub episode: u64,
    /// The weights version the episode was simulated with.
    pub version: u64,
}

/// The message of a simulated episode.
pub fn trajectory_to_message(t: Trajectory, id: EpisodeId) -> crate::Trajectory {
    crate::Trajectory {
        version: id.version,
        iteration: id.iteration,
        episode: id.episode,
        obs_dim: t.obs_dim as u32,
        observations: t.observations,
        actions: t.choices.iter().map(|&c| c as u32).collect(),
        rewards: t.rewards,
        terminated: t.terminated,
        continuous_actions: t.continuous_actions,
        success: t.success,
    }
}

/// What a trajectory of an experiment must look like.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryShape {
    pub obs_dim: usize,
    /// The network's actions: discrete choices, or continuous vectors.
    pub actions: ActionSpace,
    /// Most steps in an episode.
    pub horizon: usize,
    /// What the domain's observations and rewards can be.
    pub ranges: ValueRanges,
}

/// Why a received trajectory was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum InvalidTrajectory {
    #[error("episode {episode} has {steps} steps; 1..={horizon} allowed")]
    Length {
        episode: u64,
        steps: usize,
        horizon: usize,
    },
    #[error(
        "episode {episode}: {values} observation values for {steps} steps of dimension {obs_dim}"
    )]
    Observations {
        episode: u64,
        values: usize,
        steps: usize,
        obs_dim: usize,
    },
    #[error("episode {episode}: non-finite numbers")]
    NonFinite { episode: u64 },
    #[error(
        "episode {episode}: step {step}'s observation {dimension} is {value:e}, outside the domain's range [{low:e}, {high:e}]"
    )]
    ObservationRange {
        episode: u64,
        step: usize,
        dimension: usize,
        value: f64,
        low: f64,
        high: f64,
    },
    #[error(
        "episode {episode}: step {step}'s reward {value:e} is beyond the domain's largest (|r| <= {bound:e})"
    )]
    RewardRange {
        episode: u64,
        step: usize,
        value: f64,
        bound: f64,
    },
    #[error(
        "episode {episode}: the action value {value:e} is beyond any policy's scale (|a| <= {MAX_ABS_VALUE:e})"
    )]
    ActionScale { episode: u64, value: f64 },
    #[error("episode {episode}: {actions} actions for {steps} steps")]
    ActionCount {
        episode: u64,
        actions: usize,
        steps: usize,
    },
    #[error("episode {episode}: action {action} out of range 0..{choices}")]
    ActionRange {
        episode: u64,
        action: u32,
        choices: usize,
    },
    #[error("episode {episode}: {values} action values for {steps} steps")]
    ActionValues {
        episode: u64,
        values: usize,
        steps: usize,
    },
}

/// The trajectory in a message, once its shape is checked against `shape`. The
/// message's episode id is the caller's to check against what it assigned.
pub fn trajectory_from_message(
    t: crate::Trajectory,
    shape: &TrajectoryShape,
) -> Result<Trajectory, InvalidTrajectory> {
    let episode = t.episode;
    let steps = t.rewards.len();
    if steps == 0 || steps > shape.horizon {
        return Err(InvalidTrajectory::Length {
            episode,
            steps,
            horizon: shape.horizon,
        });
    }
    if t.obs_dim as usize != shape.obs_dim || t.observations.len() != steps * shape.obs_dim {
        return Err(InvalidTrajectory::Observations {
            episode,
            values: t.observations.len(),
            steps,
            obs_dim: shape.obs_dim,
        });
    }
    if t.observations
        .iter()
        .chain(&t.rewards)
        .chain(&t.continuous_actions)
        .any(|x| !x.is_finite())
    {
        return Err(InvalidTrajectory::NonFinite { episode });
    }
    if let Some((step, dimension, value)) = shape.ranges.observation_outside(&t.observations) {
        return Err(InvalidTrajectory::ObservationRange {
            episode,
            step,
            dimension,
            value,
            low: shape.ranges.observation_low[dimension],
            high: shape.ranges.observation_high[dimension],
        });
    }
    let bound = shape.ranges.reward;
    if let Some((step, &value)) = t.rewards.iter().enumerate().find(|(_, r)| r.abs() > bound) {
        return Err(InvalidTrajectory::RewardRange {
            episode,
            step,
            value,
            bound,
        });
    }
    if let Some(&value) = t
        .continuous_actions
        .iter()
        .find(|x| x.abs() > MAX_ABS_VALUE)
    {
        return Err(InvalidTrajectory::ActionScale { episode, value });
    }
    match shape.actions {
        ActionSpace::Discrete { n } => {
            if t.actions.len() != steps || !t.continuous_actions.is_empty() {
                return Err(InvalidTrajectory::ActionCount {
                    episode,
                    actions: t.actions.len(),
                    steps,
                });
            }
            if let Some(&bad) = t.actions.iter().find(|&&c| c as usize >= n) {
                return Err(InvalidTrajectory::ActionRange {
                    episode,
                    action: bad,
                    choices: n,
                });
            }
        }
        ActionSpace::Continuous { dim, .. } => {
            if t.continuous_actions.len() != steps * dim || !t.actions.is_empty() {
                return Err(InvalidTrajectory::ActionValues {
                    episode,
                    values: t.continuous_actions.len(),
                    steps,
                });
            }
        }
    }
    Ok(Trajectory {
        obs_dim: shape.obs_dim,
        choices: t.actions.iter().map(|&c| c as usize).collect(),
        observations: t.observations,
        continuous_actions: t.continuous_actions,
        rewards: t.rewards,
        positions: Vec::new(),
        measures: Vec::new(),
        terminated: t.terminated,
        success: t.success,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_come_back_bit_for_bit_or_are_refused_by_name() {
        let params = [0.1, -0.0, f64::MIN_POSITIVE, 1e300, -3.25];
        let w = weights_to_message(7, &params);
        let back = weights_from_message(&w, 5).unwrap();
        let bits = |v: &[f64]| v.iter().map(|p| p.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&params));
        assert_eq!(
            weights_from_message(&w, 6).unwrap_err().to_string(),
            "weights version 7 has 5 parameters, the experiment's network has 6"
        );
        let ragged = crate::Weights {
            version: 7,
            parameters: w.parameters.slice(..13),
        };
        assert_eq!(
            weights_from_message(&ragged, 5),
            Err(InvalidWeights::Ragged {
                version: 7,
                bytes: 13
            })
        );
        let nan = weights_to_message(7, &[0.0, f64::NAN, f64::INFINITY]);
        assert_eq!(
            weights_from_message(&nan, 3),
            Err(InvalidWeights::NotFinite {
                version: 7,
                index: 1
            })
        );
    }

    fn shape() -> TrajectoryShape {
        TrajectoryShape {
            obs_dim: 2,
            actions: ActionSpace::Discrete { n: 3 },
            horizon: 10,
            ranges: ValueRanges {
                observation_low: vec![0.0, -1.0],
                observation_high: vec![2.0, 3.0],
                reward: 5.0,
            },
        }
    }

    fn trajectory() -> Trajectory {
        Trajectory {
            obs_dim: 2,
            observations: vec![0.0, 1.0, 2.0, 3.0],
            choices: vec![0, 2],
            rewards: vec![-1.0, 5.0],
            terminated: true,
            success: true,
            ..Default::default()
        }
    }

    const ID: EpisodeId = EpisodeId {
        iteration: 3,
        episode: 4,
        version: 3,
    };

    #[test]
    fn a_trajectory_survives_the_round_trip() {
        let m = trajectory_to_message(trajectory(), ID);
        assert_eq!((m.iteration, m.episode, m.version), (3, 4, 3));
        assert_eq!(trajectory_from_message(m, &shape()), Ok(trajectory()));
    }

    #[test]
    fn bad_shapes_are_refused_with_their_reason() {
        let mut m = trajectory_to_message(trajectory(), ID);
        m.actions[1] = 3;
        assert_eq!(
            trajectory_from_message(m, &shape())
                .unwrap_err()
                .to_string(),
            "episode 4: action 3 out of range 0..3"
        );
        let mut m = trajectory_to_message(trajectory(), ID);
        m.rewards[0] = f64::NAN;
        assert!(matches!(
            trajectory_from_message(m, &shape()),
            Err(InvalidTrajectory::NonFinite { episode: 4 })
        ));
        let mut m = trajectory_to_message(trajectory(), ID);
        m.rewards[1] = 5.5;
        assert_eq!(
            trajectory_from_message(m, &shape())
                .unwrap_err()
                .to_string(),
            "episode 4: step 1's reward 5.5e0 is beyond the domain's largest (|r| <= 5e0)"
        );
        let mut m = trajectory_to_message(trajectory(), ID);
        m.observations[3] = 3.25;
        assert!(matches!(
            trajectory_from_message(m, &shape()),
            Err(InvalidTrajectory::ObservationRange {
                step: 1,
                dimension: 1,
                ..
            })
        ));
        let mut m = trajectory_to_message(trajectory(), ID);
        m.observations[0] = -1e-3;
        assert!(matches!(
            trajectory_from_message(m, &shape()),
            Err(InvalidTrajectory::ObservationRange {
                step: 0,
                dimension: 0,
                ..
            })
        ));
        let mut m = trajectory_to_message(trajectory(), ID);
        m.observations.pop();
        assert!(matches!(
            trajectory_from_message(m, &shape()),
            Err(InvalidTrajectory::Observations { values: 3, .. })
        ));
        let mut m = trajectory_to_message(trajectory(), ID);
        m.rewards = vec![0.0; 11];
        assert!(matches!(
            trajectory_from_message(m, &shape()),
            Err(InvalidTrajectory::Length { steps: 11, .. })
        ));
    }
}
