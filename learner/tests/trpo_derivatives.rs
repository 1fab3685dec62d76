//! TRPO's derivatives against finite differences (f64, relative error <= 1e-5) for
//! the categorical MLP, the categorical GRU and the Gaussian MLP; and the update's
//! guarantees: an accepted step keeps mean KL <= step_size and improves the
//! surrogate, a rejected one leaves the parameters unchanged.

use metapolicy_common::networks::categorical_gru::CategoricalGru;
use metapolicy_common::networks::categorical_mlp::CategoricalMlp;
use metapolicy_common::networks::gaussian_mlp::GaussianMlp;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_common::seed;
use metapolicy_learner::compute_pool::ComputePool;
use metapolicy_learner::trpo::{self, TrpoConfig};

/// Three episodes (5, 7 and 4 steps) of random observations and actions.
fn batch(obs_dim: usize, actions: Result<usize, usize>, s: u64) -> EpisodeBatch {
    batch_of(obs_dim, actions, s, 16, vec![0, 5, 12])
}

fn batch_of(
    obs_dim: usize,
    actions: Result<usize, usize>,
    s: u64,
    steps: usize,
    episode_starts: Vec<usize>,
) -> EpisodeBatch {
    let mut rng = seed::rng(s);
    let mut b = EpisodeBatch {
        obs_dim,
        episode_starts,
        ..Default::default()
    };
    b.observations = (0..steps * obs_dim)
        .map(|_| seed::uniform(&mut rng, -2.0, 2.0))
        .collect();
    match actions {
        Ok(k) => {
            b.discrete_actions = (0..steps)
                .map(|_| (seed::uniform(&mut rng, 0.0, k as f64) as usize).min(k - 1))
                .collect()
        }
        Err(dim) => {
            b.continuous_actions = (0..steps * dim)
                .map(|_| seed::uniform(&mut rng, -1.0, 1.0))
                .collect()
        }
    }
    b
}

/// Parameters away from the symmetric initialisation (biases non-zero too).
fn params(net: &dyn PolicyNetwork, s: u64) -> Vec<f64> {
    let mut rng = seed::rng(s ^ 0xabc);
    net.initial_parameters(s)
        .into_iter()
        .map(|p| p + 0.3 * seed::standard_normal(&mut rng))
        .collect()
}

fn direction(n: usize, s: u64) -> Vec<f64> {
    let mut rng = seed::rng(s ^ 0x5eed);
    (0..n).map(|_| seed::standard_normal(&mut rng)).collect()
}

fn add(p: &[f64], v: &[f64], eps: f64) -> Vec<f64> {
    p.iter().zip(v).map(|(a, b)| a + eps * b).collect()
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let diff: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let scale = a
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
        .max(b.iter().map(|x| x * x).sum::<f64>().sqrt());
    diff / scale.max(1e-300)
}

fn networks() -> Vec<(&'static str, Box<dyn PolicyNetwork>, EpisodeBatch)> {
    vec![
        (
            "categorical MLP",
            Box::new(CategoricalMlp::new(4, &[32, 32], 3)),
            batch(4, Ok(3), 1),
        ),
        (
            "categorical GRU",
            Box::new(CategoricalGru::new(4, 32, 3)),
            batch(4, Ok(3), 2),
        ),
        (
            "Gaussian MLP",
            Box::new(GaussianMlp::new(2, &[32, 32], 2, -0.5)),
            batch(2, Err(2), 3),
        ),
    ]
}

const EPS: f64 = 1e-5;

#[test]
fn jvp_and_vjp_match_finite_differences() {
    for (name, net, b) in networks() {
        let theta = params(net.as_ref(), 7);
        let v = direction(theta.len(), 1);
        let (out, cache) = net.forward(&theta, &b);
        let (plus, _) = net.forward(&add(&theta, &v, EPS), &b);
        let (minus, _) = net.forward(&add(&theta, &v, -EPS), &b);
        let fd: Vec<f64> = plus
            .iter()
            .zip(&minus)
            .map(|(p, m)| (p - m) / (2.0 * EPS))
            .collect();
        let jv = net.jvp(&theta, &b, &cache, &v);
        let e = relative_error(&jv, &fd);
        assert!(e <= 1e-5, "{name}: jvp relative error {e}");
        // <g, J v> = <J' g, v> ties the VJP to the checked JVP.
        let g = direction(out.len(), 2);
        let lhs: f64 = g.iter().zip(&jv).map(|(a, b)| a * b).sum();
        let rhs: f64 = net
            .vjp(&theta, &b, &cache, &g)
            .iter()
            .zip(&v)
            .map(|(a, b)| a * b)
            .sum();
        assert!(
            (lhs - rhs).abs() <= 1e-9 * lhs.abs().max(1.0),
            "{name}: <g,Jv> {lhs} vs <J'g,v> {rhs}"
        );
    }
}

#[test]
fn surrogate_gradient_matches_finite_differences() {
    for (name, net, b) in networks() {
        let theta_old = params(net.as_ref(), 11);
        let (old_dist, _) = net.forward(&theta_old, &b);
        // Away from theta_old, so the likelihood ratios are not all one.
        let theta = add(&theta_old, &direction(theta_old.len(), 3), 0.05);
        let adv = direction(b.steps(), 4);
        let (new_dist, cache) = net.forward(&theta, &b);
        let grad =
            trpo::surrogate_gradient(net.as_ref(), &theta, &b, &cache, &old_dist, &new_dist, &adv);
        let loss = |p: &[f64]| {
            trpo::surrogate_loss(net.as_ref(), &b, &old_dist, &net.forward(p, &b).0, &adv)
        };
        // Coordinate by coordinate on a spread of parameters, and along a direction.
        let coords: Vec<usize> = (0..theta.len())
            .step_by((theta.len() / 40).max(1))
            .collect();
        let fd: Vec<f64> = coords
            .iter()
            .map(|&i| {
                let mut e = vec![0.0; theta.len()];
                e[i] = 1.0;
                (loss(&add(&theta, &e, EPS)) - loss(&add(&theta, &e, -EPS))) / (2.0 * EPS)
            })
            .collect();
        let analytic: Vec<f64> = coords.iter().map(|&i| grad[i]).collect();
        let e = relative_error(&analytic, &fd);
        assert!(e <= 1e-5, "{name}: surrogate gradient relative error {e}");
        let v = direction(theta.len(), 5);
        let fd_dir = (loss(&add(&theta, &v, EPS)) - loss(&add(&theta, &v, -EPS))) / (2.0 * EPS);
        let an_dir: f64 = grad.iter().zip(&v).map(|(a, b)| a * b).sum();
        assert!(
            (fd_dir - an_dir).abs() <= 1e-5 * an_dir.abs().max(1e-3),
            "{name}: directional {an_dir} vs {fd_dir}"
        );
    }
}

#[test]
fn fisher_vector_product_matches_the_finite_difference_hessian_of_the_kl() {
    for (name, net, b) in networks() {
        let theta = params(net.as_ref(), 13);
        let (dist, cache) = net.forward(&theta, &b);
        // The KL gradient itself first (it is what the Hessian is taken of).
        let away = add(&theta, &direction(theta.len(), 6), 0.05);
        let kl_grad = trpo::kl_gradient(net.as_ref(), &away, &b, &dist);
        let kl = |p: &[f64]| trpo::mean_kl(net.as_ref(), &dist, &net.forward(p, &b).0);
        let u = direction(theta.len(), 7);
        let fd = (kl(&add(&away, &u, EPS)) - kl(&add(&away, &u, -EPS))) / (2.0 * EPS);
        let an: f64 = kl_grad.iter().zip(&u).map(|(a, b)| a * b).sum();
        assert!(
            (fd - an).abs() <= 1e-5 * an.abs(),
            "{name}: KL gradient {an} vs {fd}"
        );
        // H v at theta_old against a central difference of the KL gradient.
        let v = direction(theta.len(), 8);
        let hv = trpo::fisher_vector_product(net.as_ref(), &theta, &b, &cache, &dist, &v, 0.0);
        let gp = trpo::kl_gradient(net.as_ref(), &add(&theta, &v, EPS), &b, &dist);
        let gm = trpo::kl_gradient(net.as_ref(), &add(&theta, &v, -EPS), &b, &dist);
        let fd: Vec<f64> = gp
            .iter()
            .zip(&gm)
            .map(|(p, m)| (p - m) / (2.0 * EPS))
            .collect();
        let e = relative_error(&hv, &fd);
        assert!(
            e <= 1e-5,
            "{name}: Fisher-vector product relative error {e}"
        );
        // Damping adds damping * v.
        let damped = trpo::fisher_vector_product(net.as_ref(), &theta, &b, &cache, &dist, &v, 0.5);
        for ((d, h), vi) in damped.iter().zip(&hv).zip(&v) {
            assert!((d - h - 0.5 * vi).abs() < 1e-12);
        }
    }
}

#[test]
fn accepted_steps_respect_the_trust_region_and_rejected_ones_change_nothing() {
    let (mut accepted, mut rejected) = (0, 0);
    for (name, net, b) in networks() {
        for trial in 0..12u64 {
            let mut theta = params(net.as_ref(), 100 + trial);
            let before = theta.clone();
            let adv = direction(b.steps(), 200 + trial);
            // Mostly the paper's settings; some with one try and a large step so
            // that the line search can fail.
            let cfg = if trial % 3 == 2 {
                TrpoConfig {
                    step_size: 2.0,
                    max_backtracks: 1,
                    ..Default::default()
                }
            } else {
                TrpoConfig {
                    step_size: [0.001, 0.01][trial as usize % 2],
                    ..Default::default()
                }
            };
            let stats = trpo::update(
                net.as_ref(),
                &mut theta,
                &b,
                &adv,
                &cfg,
                &ComputePool::new(1).unwrap(),
                &|| false,
            )
            .expect("never stopped");
            let (old_dist, _) = net.forward(&before, &b);
            let (new_dist, _) = net.forward(&theta, &b);
            if stats.accepted {
                accepted += 1;
                let kl = trpo::mean_kl(net.as_ref(), &old_dist, &new_dist);
                assert!(kl <= cfg.step_size, "{name}: KL {kl} > {}", cfg.step_size);
                let loss_after = trpo::surrogate_loss(net.as_ref(), &b, &old_dist, &new_dist, &adv);
                assert!(
                    loss_after < stats.loss_before,
                    "{name}: loss {loss_after} !< {}",
                    stats.loss_before
                );
                assert_eq!(loss_after, stats.loss_after);
                assert_ne!(theta, before);
            } else {
                rejected += 1;
                assert_eq!(
                    theta, before,
                    "{name}: a rejected update moved the parameters"
                );
                assert_eq!(stats.mean_kl, 0.0);
            }
        }
    }
    assert!(accepted >= 20, "only {accepted} accepted updates");
    assert!(rejected >= 1, "no rejected update was exercised");
}

#[test]
fn a_stop_at_any_point_abandons_the_update_and_leaves_the_parameters() {
    for (name, net, b) in networks() {
        let theta = params(net.as_ref(), 7);
        let adv = direction(b.steps(), 8);
        let cfg = TrpoConfig::default();
        // How many times an uninterrupted update asks.
        let asked = std::cell::Cell::new(0usize);
        let mut full = theta.clone();
        let pool = ComputePool::new(2).unwrap();
        let finished = trpo::update(net.as_ref(), &mut full, &b, &adv, &cfg, &pool, &|| {
            asked.set(asked.get() + 1);
            false
        });
        assert!(finished.is_some(), "{name}");
        let asks = asked.get();
        assert!(asks >= cfg.cg_iterations, "{name}: asked only {asks} times");
        for stop_at in 0..asks {
            let calls = std::cell::Cell::new(0usize);
            let mut p = theta.clone();
            let out = trpo::update(net.as_ref(), &mut p, &b, &adv, &cfg, &pool, &|| {
                calls.set(calls.get() + 1);
                calls.get() > stop_at
            });
            assert!(out.is_none(), "{name}: a stop at ask {stop_at} was ignored");
            assert_eq!(p, theta, "{name}: parameters changed by a stopped update");
        }
    }
}

#[test]
fn the_update_gives_the_same_bits_for_any_number_of_threads() {
    let pools: Vec<ComputePool> = [1, 2, 3, 8]
        .into_iter()
        .map(|n| ComputePool::new(n).unwrap())
        .collect();
    // Episodes of 1 to 300 steps, 1,500 steps in all: many shards, some cut mid-episode.
    let mut starts = vec![0];
    for len in [1, 300, 7, 250, 129, 128, 64, 200, 3, 180] {
        starts.push(starts.last().unwrap() + len);
    }
    let steps = 1_500;
    for (name, net, _) in networks() {
        let b = match name {
            "Gaussian MLP" => batch_of(2, Err(2), 5, steps, starts.clone()),
            _ => batch_of(4, Ok(3), 6, steps, starts.clone()),
        };
        let shards = trpo::Shards::split(&b, &vec![0.0; steps], net.is_recurrent());
        assert!(
            shards.parts.len() >= 5,
            "{name}: {} shards",
            shards.parts.len()
        );
        for trial in 0..3u64 {
            let theta = params(net.as_ref(), 300 + trial);
            let adv = direction(b.steps(), 400 + trial);
            let cfg = TrpoConfig::default();
            let runs: Vec<_> = pools
                .iter()
                .map(|pool| {
                    let mut p = theta.clone();
                    let stats = trpo::update(net.as_ref(), &mut p, &b, &adv, &cfg, pool, &|| false);
                    (p, format!("{stats:?}"))
                })
                .collect();
            for (run, pool) in runs.iter().zip(&pools).skip(1) {
                assert_eq!(
                    run,
                    &runs[0],
                    "{name}: {} threads differ from 1",
                    pool.threads()
                );
            }
            // Against the whole batch summed at once: only the order of the sums differs.
            let mut whole = theta.clone();
            let stats = trpo::update_unsharded(net.as_ref(), &mut whole, &b, &adv, &cfg);
            let e = relative_error(&runs[0].0, &whole);
            assert!(
                e < 1e-9,
                "{name}: sharded and whole updates differ by {e} ({stats:?})"
            );
        }
    }
}

#[test]
fn a_fisher_subsample_is_thread_independent_and_keeps_the_full_batch_trust_region() {
    let pools: Vec<ComputePool> = [1, 2, 3]
        .into_iter()
        .map(|n| ComputePool::new(n).unwrap())
        .collect();
    let mut starts = vec![0];
    for len in [90, 300, 7, 250, 129, 128, 64, 200, 3, 329] {
        starts.push(starts.last().unwrap() + len);
    }
    starts.pop();
    let steps = 1_500;
    let mut accepted = 0;
    for (name, net, _) in networks() {
        let b = match name {
            "Gaussian MLP" => batch_of(2, Err(2), 7, steps, starts.clone()),
            _ => batch_of(4, Ok(3), 8, steps, starts.clone()),
        };
        let shards = trpo::Shards::split(&b, &vec![0.0; steps], net.is_recurrent());
        let subset = shards.fisher_subset(0.3);
        assert!(
            !subset.is_empty() && subset.len() < shards.parts.len(),
            "{name}: {subset:?} of {}",
            shards.parts.len()
        );
        let theta = params(net.as_ref(), 500);
        let adv = direction(steps, 501);
        let run = |cfg: &TrpoConfig, pool: &ComputePool| {
            let mut p = theta.clone();
            let stats = trpo::update(net.as_ref(), &mut p, &b, &adv, cfg, pool, &|| false)
                .expect("never stopped");
            (p, stats)
        };
        let sub = TrpoConfig {
            fvp_subsample: 0.3,
            step_size: 0.01,
            ..Default::default()
        };
        let runs: Vec<_> = pools.iter().map(|pool| run(&sub, pool)).collect();
        for (r, pool) in runs.iter().zip(&pools).skip(1) {
            assert_eq!(
                r,
                &runs[0],
                "{name}: {} threads differ from 1",
                pool.threads()
            );
        }
        let full = run(
            &TrpoConfig {
                step_size: 0.01,
                ..Default::default()
            },
            &pools[0],
        );
        assert_ne!(full.0, runs[0].0, "{name}: the subsample changed nothing");
        let (p, stats) = &runs[0];
        if stats.accepted {
            accepted += 1;
            // The line search checks the KL on the whole batch, whatever H saw.
            let (old_dist, _) = net.forward(&theta, &b);
            let (new_dist, _) = net.forward(p, &b);
            let kl = trpo::mean_kl(net.as_ref(), &old_dist, &new_dist);
            assert!(kl <= 0.01, "{name}: KL {kl}");
        }
    }
    assert!(accepted >= 2, "only {accepted} subsampled steps accepted");
}
