//! One TRPO update (10 CG iterations, line search) of the meta-policy networks on a
//! batch of 4000 steps: the categorical MLP (2 x 32 tanh) and the categorical GRU (32);
//! and of the MLP on a Car-SD-run-like batch of 1,000 steps in two episodes. The
//! batch is the speed probe's (`metapolicy_learner::probe`), which a report records.

use criterion::{Criterion, criterion_group, criterion_main};
use metapolicy_common::networks::categorical_gru::CategoricalGru;
use metapolicy_common::networks::categorical_mlp::CategoricalMlp;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_learner::compute_pool::ComputePool;
use metapolicy_learner::probe::synthetic_batch as batch;
use metapolicy_learner::trpo::{self, TrpoConfig};

fn bench(
    c: &mut Criterion,
    name: &str,
    net: &dyn PolicyNetwork,
    (b, adv): (EpisodeBatch, Vec<f64>),
) {
    // As the learner binary does at start (large buffers stay on the heap).
    metapolicy_common::allocator::keep_large_blocks_on_heap();
    let params = net.initial_parameters(3);
    let cfg = TrpoConfig::default();
    let mut group = c.benchmark_group("trpo_update");
    group.sample_size(10);
    for threads in [1, 2] {
        let pool = ComputePool::new(threads).expect("spawning the pool");
        group.bench_function(format!("{name}_threads_{threads}"), |bench| {
            bench.iter(|| {
                let mut p = params.clone();
                trpo::update(net, &mut p, &b, &adv, &cfg, &pool, &|| false)
            })
        });
    }
    group.finish();
}

fn mlp(c: &mut Criterion) {
    bench(
        c,
        "categorical_mlp_batch_4000",
        &CategoricalMlp::new(4, &[32, 32], 2),
        batch(40, 100),
    );
    bench(
        c,
        "categorical_mlp_batch_1000",
        &CategoricalMlp::new(4, &[32, 32], 2),
        batch(2, 500),
    );
}

fn gru(c: &mut Criterion) {
    bench(
        c,
        "categorical_gru_batch_4000",
        &CategoricalGru::new(4, 32, 2),
        batch(40, 100),
    );
}

criterion_group!(benches, mlp, gru);
criterion_main!(benches);
