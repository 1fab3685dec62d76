//! A rollout's single steps (from the acting parameters: weights transposed once)
//! give the bits of the batched `forward` the learner trains on, for every network.

use metapolicy_common::networks::categorical_gru::CategoricalGru;
use metapolicy_common::networks::categorical_mlp::CategoricalMlp;
use metapolicy_common::networks::gaussian_mlp::GaussianMlp;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_common::seed;

fn check(name: &str, net: &dyn PolicyNetwork, obs_dim: usize, choices: Option<usize>) {
    let mut rng = seed::rng(11);
    let steps = 37;
    // Away from the initialisation (non-zero biases), like a trained network.
    let params: Vec<f64> = net
        .initial_parameters(4)
        .iter()
        .map(|p| p + seed::uniform(&mut rng, -0.3, 0.3))
        .collect();
    let batch = EpisodeBatch {
        obs_dim,
        observations: (0..steps * obs_dim)
            .map(|_| seed::uniform(&mut rng, -3.0, 3.0))
            .collect(),
        discrete_actions: choices.map_or_else(Vec::new, |k| {
            (0..steps)
                .map(|_| (seed::uniform(&mut rng, 0.0, k as f64) as usize).min(k - 1))
                .collect()
        }),
        continuous_actions: Vec::new(),
        episode_starts: vec![0],
    };
    let (batched, _) = net.forward(&params, &batch);
    let acting = net.acting_parameters(&params);
    assert_eq!(acting.len(), params.len(), "{name}");
    let mut memory = net.initial_memory(&acting);
    let mut stepped = Vec::new();
    for t in 0..steps {
        stepped.extend(net.step(&acting, &mut memory, batch.observation(t)));
        if choices.is_some() {
            net.record_action(&mut memory, batch.discrete_actions[t]);
        }
    }
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&stepped), bits(&batched), "{name}");
}

#[test]
fn single_steps_give_the_batched_forwards_bits() {
    check(
        "categorical MLP",
        &CategoricalMlp::new(4, &[32, 32], 9),
        4,
        Some(9),
    );
    check(
        "categorical MLP, 2 choices",
        &CategoricalMlp::new(4, &[32, 32], 2),
        4,
        Some(2),
    );
    check(
        "categorical GRU",
        &CategoricalGru::new(4, 32, 3),
        4,
        Some(3),
    );
    check(
        "Gaussian MLP",
        &GaussianMlp::new(2, &[32, 32], 2, -0.5),
        2,
        None,
    );
}
