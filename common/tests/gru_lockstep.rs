//! The GRU advances a batch's episodes in lockstep (one matrix product per step for
//! all the episodes still running) and hoists its input products out of the step loop.
//! Neither may move a bit: on a ragged batch (episodes of 1 to 130 steps, not sorted
//! by length) `forward`, `jvp` and `vjp` give the hashes recorded from the
//! step-by-step implementation they replace.

use metapolicy_common::networks::categorical_gru::CategoricalGru;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_common::seed;

fn fnv(values: &[f64]) -> u64 {
    values.iter().fold(0xcbf2_9ce4_8422_2325, |h, v| {
        (h ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[test]
fn ragged_batch_gives_the_step_by_step_bits() {
    let net = CategoricalGru::new(4, 32, 3);
    let mut rng = seed::rng(21);
    let lengths = [17usize, 1, 130, 5, 64, 64, 2, 33];
    let steps: usize = lengths.iter().sum();
    let mut episode_starts = Vec::new();
    let mut start = 0;
    for len in lengths {
        episode_starts.push(start);
        start += len;
    }
    let params: Vec<f64> = net
        .initial_parameters(5)
        .iter()
        .map(|p| p + seed::uniform(&mut rng, -0.3, 0.3))
        .collect();
    let batch = EpisodeBatch {
        obs_dim: 4,
        observations: (0..steps * 4)
            .map(|_| seed::uniform(&mut rng, -3.0, 3.0))
            .collect(),
        discrete_actions: (0..steps)
            .map(|_| (seed::uniform(&mut rng, 0.0, 3.0) as usize).min(2))
            .collect(),
        continuous_actions: Vec::new(),
        episode_starts,
    };
    let direction: Vec<f64> = (0..params.len())
        .map(|_| seed::standard_normal(&mut rng))
        .collect();
    let output_grad: Vec<f64> = (0..steps * 3)
        .map(|_| seed::standard_normal(&mut rng))
        .collect();
    let (outputs, cache) = net.forward(&params, &batch);
    let jvp = net.jvp(&params, &batch, &cache, &direction);
    let vjp = net.vjp(&params, &batch, &cache, &output_grad);
    let got = [fnv(&outputs), fnv(&jvp), fnv(&vjp)];
    assert_eq!(
        got,
        [
            0x296c_a5e7_6986_9551,
            0x1d64_9ab5_1376_9edb,
            0xfc75_5fd4_741f_b7b1
        ],
        "{got:#018x?}"
    );
}
