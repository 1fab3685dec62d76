//! Speed of the simulation core: one Car-SD step, one rbf-q greedy action, and
//! Q(lambda) training throughput.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use metapolicy_common::domains::car_sd::CarSdConfig;
use metapolicy_common::domains::{Action, Domain};
use metapolicy_common::policies::q_lambda::{self, QLambdaConfig};
use metapolicy_common::policies::rbf_q::{RbfQParameters, RbfQPolicy};
use metapolicy_common::seed;

fn car_sd_step(c: &mut Criterion) {
    let mut domain = CarSdConfig::default().build();
    domain.reset(1);
    let actions = [
        Action::Discrete(5),
        Action::Discrete(2),
        Action::Discrete(8),
        Action::Discrete(4),
    ];
    let mut i = 0usize;
    c.bench_function("car_sd_step", |b| {
        b.iter(|| {
            let out = domain.step(black_box(&actions[i & 3])).unwrap();
            i += 1;
            if out.done() || i.is_multiple_of(200) {
                domain.reset(i as u64);
            }
            black_box(out)
        })
    });
}

/// A 2000-kernel, 9-action policy with kernels placed as the trainer places them.
fn rbf_policy() -> RbfQPolicy {
    let domain = CarSdConfig::default().build();
    let bounds = domain.observation_bounds();
    let cfg = QLambdaConfig::default();
    let mut rng = seed::rng(3);
    let centres: Vec<Vec<f64>> = (0..cfg.kernels)
        .map(|_| {
            (0..4)
                .map(|j| seed::uniform(&mut rng, bounds.low[j], bounds.high[j]))
                .collect()
        })
        .collect();
    let widths = (0..4)
        .map(|j| cfg.width_fraction[j] * (bounds.high[j] - bounds.low[j]))
        .collect();
    let weights = (0..cfg.kernels * 9)
        .map(|_| seed::uniform(&mut rng, -1.0, 1.0))
        .collect();
    RbfQPolicy::from_parameters(RbfQParameters {
        centres,
        widths,
        angular: bounds.angular,
        normalized: true,
        cutoff: cfg.cutoff,
        actions: 9,
        weights,
    })
    .unwrap()
}

/// States as an rbf-q basis policy meets them inside a rollout: consecutive steps of
/// Car-SD episodes under random actions (neighbouring queries share kernels, which
/// stay in the L1 cache).
fn episode_states() -> Vec<[f64; 4]> {
    let mut domain = CarSdConfig::default().build();
    let mut rng = seed::rng(6);
    let mut states = Vec::with_capacity(1024);
    domain.reset(1);
    while states.len() < 1024 {
        let o = domain.observation();
        states.push([o[0], o[1], o[2], o[3]]);
        let a = (seed::uniform(&mut rng, 0.0, 9.0) as usize).min(8);
        let out = domain.step(&Action::Discrete(a)).unwrap();
        if out.done() {
            domain.reset(states.len() as u64);
        }
    }
    states
}

/// States drawn uniformly over the room: every query misses the L1 cache.
fn random_states() -> Vec<[f64; 4]> {
    let mut rng = seed::rng(5);
    (0..1024)
        .map(|_| {
            [
                seed::uniform(&mut rng, -3.5, 3.5),
                seed::uniform(&mut rng, -2.0, 2.0),
                seed::uniform(&mut rng, -0.3, 0.3),
                seed::uniform(&mut rng, -std::f64::consts::PI, std::f64::consts::PI),
            ]
        })
        .collect()
}

fn rbf_q_greedy(c: &mut Criterion) {
    let policy = rbf_policy();
    let mut group = c.benchmark_group("rbf_q_greedy_action");
    for (name, states) in [
        ("along_episodes", episode_states()),
        ("random_states", random_states()),
    ] {
        let mut i = 0usize;
        group.bench_function(name, |b| {
            b.iter(|| {
                i += 1;
                black_box(policy.greedy(black_box(&states[i & 1023])))
            })
        });
    }
    group.finish();
}

fn q_lambda_training(c: &mut Criterion) {
    let mut group = c.benchmark_group("q_lambda");
    group.sample_size(10);
    group.bench_function("train_200_episodes_car_sd_d1", |b| {
        b.iter(|| {
            let mut domain = CarSdConfig {
                dynamics: metapolicy_common::domains::car_sd::SplitDynamics::D1,
                ..Default::default()
            }
            .build();
            let cfg = QLambdaConfig {
                episodes: 200,
                ..Default::default()
            };
            black_box(q_lambda::train(&mut domain, &cfg).unwrap().steps)
        })
    });
    group.finish();
}

criterion_group!(benches, car_sd_step, rbf_q_greedy, q_lambda_training);
criterion_main!(benches);
