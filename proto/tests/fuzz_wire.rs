//! Fuzzing the learner's trajectory validation (issue 12): decoded protobuf of
//! arbitrary content, and arbitrary well-typed trajectories, must be accepted only
//! when they have the experiment's shape, and never panic. For a longer campaign:
//!
//! ```sh
//! PROPTEST_CASES=200000 cargo test --release -p metapolicy-proto --test fuzz_wire
//! ```

use metapolicy_common::domains::{ActionSpace, ValueRanges};
use metapolicy_proto::wire::{TrajectoryShape, trajectory_from_message};
use metapolicy_proto::worker_message::Body;
use metapolicy_proto::{Trajectory, WorkerMessage};
use proptest::prelude::*;
use prost::Message;

fn shapes() -> [TrajectoryShape; 2] {
    [
        TrajectoryShape {
            obs_dim: 4,
            actions: ActionSpace::Discrete { n: 2 },
            horizon: 50,
            ranges: ValueRanges {
                observation_low: vec![-10.0, -5.0, 0.0, -3.0],
                observation_high: vec![10.0, 5.0, 8.0, 3.0],
                reward: 9.0,
            },
        },
        TrajectoryShape {
            obs_dim: 2,
            actions: ActionSpace::Continuous {
                dim: 2,
                max_norm: f64::INFINITY,
            },
            horizon: 50,
            ranges: ValueRanges {
                observation_low: vec![-1e9, -1e9],
                observation_high: vec![1e9, 1e9],
                reward: 1e12,
            },
        },
    ]
}

/// Checks what validation promises about an accepted trajectory.
fn check(t: Trajectory, shape: &TrajectoryShape) -> Result<(), TestCaseError> {
    if let Ok(ok) = trajectory_from_message(t, shape) {
        let steps = ok.rewards.len();
        prop_assert!(steps >= 1 && steps <= shape.horizon);
        prop_assert_eq!(ok.observations.len(), steps * shape.obs_dim);
        let r = &shape.ranges;
        for (i, x) in ok.observations.iter().enumerate() {
            let d = i % shape.obs_dim;
            prop_assert!(*x >= r.observation_low[d] && *x <= r.observation_high[d]);
        }
        prop_assert!(ok.rewards.iter().all(|x| x.abs() <= r.reward));
        prop_assert!(ok.continuous_actions.iter().all(|x| x.abs() <= 1e9));
        match shape.actions {
            ActionSpace::Discrete { n } => {
                prop_assert_eq!(ok.choices.len(), steps);
                prop_assert!(ok.choices.iter().all(|&c| c < n));
            }
            ActionSpace::Continuous { dim, .. } => {
                prop_assert_eq!(ok.continuous_actions.len(), steps * dim);
            }
        }
    }
    Ok(())
}

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -10.0..10.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => any::<f64>(),
    ]
}

prop_compose! {
    fn trajectory()(
        steps in 0usize..60,
        obs_dim in 0u32..6,
        extra in -2i64..3,
        action_bound in 1u32..4,
        continuous in any::<bool>(),
        seed_numbers in prop::collection::vec(number(), 0..400),
    ) -> Trajectory {
        let take = |n: usize, from: usize| -> Vec<f64> {
            (0..n).map(|i| seed_numbers.get((from + i) % seed_numbers.len().max(1)).copied().unwrap_or(0.0)).collect()
        };
        let obs = (steps as i64 * i64::from(obs_dim) + extra).max(0) as usize;
        Trajectory {
            version: 1,
            iteration: 1,
            episode: 3,
            obs_dim,
            observations: take(obs, 0),
            actions: if continuous { Vec::new() } else { (0..steps as u32).map(|i| i % action_bound).collect() },
            rewards: take(steps, 7),
            terminated: steps % 2 == 0,
            continuous_actions: if continuous { take((steps as i64 * 2 + extra).max(0) as usize, 3) } else { Vec::new() },
            success: steps % 3 == 0,
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: ProptestConfig::default().cases.max(512),
        ..ProptestConfig::default()
    })]

    #[test]
    fn decoded_bytes_of_any_content_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2000)) {
        if let Ok(WorkerMessage { body: Some(Body::Trajectories(batch)) }) = WorkerMessage::decode(bytes.as_slice()) {
            for t in batch.trajectories {
                for shape in &shapes() {
                    check(t.clone(), shape)?;
                }
            }
        }
        if let Ok(t) = Trajectory::decode(bytes.as_slice()) {
            for shape in &shapes() {
                check(t.clone(), shape)?;
            }
        }
        // Weights are accepted only as the expected count of finite f64s.
        if let Ok(w) = metapolicy_proto::Weights::decode(bytes.as_slice()) {
            for expected in [0, 1, 4, w.parameters.len() / 8] {
                if let Ok(params) = metapolicy_proto::wire::weights_from_message(&w, expected) {
                    prop_assert_eq!(params.len(), expected);
                    prop_assert!(params.iter().all(|p| p.is_finite()));
                }
            }
        }
    }

    #[test]
    fn well_typed_trajectories_are_accepted_only_with_the_right_shape(t in trajectory()) {
        for shape in &shapes() {
            check(t.clone(), shape)?;
        }
    }
}
