//! What moving one iteration over the wire costs the CPU, without the network: the
//! weight broadcast (encode + decode of the meta-policy's parameters) and the batch
//! transfer (encode + decode + validation of 20,000 steps in 400 episodes of 50 steps,
//! Car-SD-shaped: 4 observations, 2 choices).

use criterion::{Criterion, criterion_group, criterion_main};
use metapolicy_common::domains::{ActionSpace, ValueRanges};
use metapolicy_proto::wire::{
    TrajectoryShape, trajectory_from_message, weights_from_message, weights_to_message,
};
use metapolicy_proto::worker_message::Body;
use metapolicy_proto::{Trajectory, TrajectoryBatch, Weights, WorkerMessage};
use prost::Message;

const EPISODES: u64 = 400;
const STEPS: usize = 50;
/// The Car-SD meta-policy MLP (4 -> 32 -> 32 -> 2).
const PARAMETERS: usize = 4 * 32 + 32 + 32 * 32 + 32 + 32 * 2 + 2;

fn trajectory(episode: u64) -> Trajectory {
    Trajectory {
        version: 3,
        iteration: 3,
        episode,
        obs_dim: 4,
        observations: (0..STEPS * 4).map(|i| i as f64 * 0.01).collect(),
        actions: (0..STEPS).map(|i| (i % 2) as u32).collect(),
        rewards: vec![-1.0; STEPS],
        terminated: true,
        continuous_actions: Vec::new(),
        success: true,
    }
}

fn bench(c: &mut Criterion) {
    let params: Vec<f64> = (0..PARAMETERS).map(|i| i as f64 * 1e-3).collect();
    let weights = weights_to_message(3, &params);
    c.bench_function(
        "weight broadcast: encode + decode (1,282 parameters)",
        |b| {
            b.iter(|| {
                let w = Weights::decode(weights.encode_to_vec().as_slice()).unwrap();
                weights_from_message(&w, PARAMETERS).unwrap()
            })
        },
    );

    let shape = TrajectoryShape {
        obs_dim: 4,
        actions: ActionSpace::Discrete { n: 2 },
        horizon: 500,
        ranges: ValueRanges {
            observation_low: vec![-1e3; 4],
            observation_high: vec![1e3; 4],
            reward: 1e3,
        },
    };
    // As workers send them: a message per episode, or batches of 8.
    for per_message in [1usize, 8] {
        let messages: Vec<Vec<u8>> = (0..EPISODES)
            .collect::<Vec<_>>()
            .chunks(per_message)
            .map(|episodes| {
                WorkerMessage {
                    body: Some(Body::Trajectories(TrajectoryBatch {
                        trajectories: episodes.iter().map(|&e| trajectory(e)).collect(),
                    })),
                }
                .encode_to_vec()
            })
            .collect();
        let name = format!(
            "batch transfer: decode + validate 20,000 steps, {per_message} episode(s) a message"
        );
        c.bench_function(&name, |b| {
            b.iter(|| {
                let mut steps = 0;
                for m in &messages {
                    let Some(Body::Trajectories(batch)) =
                        WorkerMessage::decode(m.as_slice()).unwrap().body
                    else {
                        unreachable!()
                    };
                    for t in batch.trajectories {
                        steps += trajectory_from_message(t, &shape).unwrap().len();
                    }
                }
                steps
            })
        });
    }
    c.bench_function(
        "batch transfer: encode 20,000 steps, one message per episode",
        |b| {
            b.iter(|| {
                (0..EPISODES)
                    .map(|e| {
                        WorkerMessage {
                            body: Some(Body::Trajectories(TrajectoryBatch {
                                trajectories: vec![trajectory(e)],
                            })),
                        }
                        .encode_to_vec()
                        .len()
                    })
                    .sum::<usize>()
            })
        },
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
