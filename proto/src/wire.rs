//! What both ends of the rollout protocol must agree on, beside the `.proto`: the
//! protocol version, the largest message, the heartbeat stamp, and the trajectory
//! conversions (with the checks a received trajectory must pass).

use metapolicy_common::domains::{ActionSpace, ValueRanges};
use metapolicy_common::rollout::Trajectory;

/// The protocol version both sides speak; a learner refuses workers of another.
pub const PROTOCOL_VERSION: u32 = 1;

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
