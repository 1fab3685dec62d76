//! Trust Region Policy Optimization (Schulman et al. 2015), as rllab's TRPO does it
//! (NPO with the ConjugateGradientOptimizer):
//!
//! ```text
//!   L(theta)  = -mean_t( pi_theta(a_t|s_t) / pi_old(a_t|s_t) * A_t )   surrogate loss (1)
//!   KL(theta) =  mean_t( KL(pi_old(.|s_t) || pi_theta(.|s_t)) )         constraint      (2)
//!   g = grad L(theta_old);  H = Hessian of KL at theta_old (exact Fisher)              (3)
//!   x = H^-1 g by 10 conjugate-gradient iterations on v -> H v + damping v              (4)
//!   step = sqrt(2 delta / x'Hx) x                                                        (5)
//!   theta = theta_old - 0.8^j step for the first j in 0..15 with
//!           L(theta) < L(theta_old) and KL(theta) <= delta                               (6)
//! ```
//! If no j is accepted the parameters stay at theta_old.
//!
//! Every mean over the batch is computed on a fixed split of it into [`Shards`]
//! (whole episodes for a recurrent network, runs of steps otherwise): each shard's
//! sum on some thread of the [`ComputePool`], the shards' sums added in shard order.
//! The split depends on the batch alone, so the bits do not depend on the number of
//! update threads (or of rollout workers). With `fvp_subsample` < 1, H in (3)-(5) is
//! the mean over a fixed, evenly spaced subset of the shards ([`Shards::fisher_subset`]).

use metapolicy_common::interrupt;
use metapolicy_common::math::exp;
use metapolicy_common::networks::distributions::ActionRef;
use metapolicy_common::networks::{Cache, EpisodeBatch, PolicyNetwork};

use crate::compute_pool::ComputePool;
use crate::shards::action_dim;
pub use crate::shards::{SHARD_STEPS, Shards};

pub use metapolicy_common::config::TrpoConfig;

/// What one update did.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateStats {
    pub loss_before: f64,
    pub loss_after: f64,
    /// Mean KL(old || new) of the accepted step (0 when rejected).
    pub mean_kl: f64,
    /// Mean entropy of the old policy over the batch.
    pub entropy: f64,
    pub accepted: bool,
    pub backtracks: usize,
}

/// The action of step t, as the network's distribution sees it.
pub fn action(batch: &EpisodeBatch, t: usize, dim: usize) -> ActionRef<'_> {
    if batch.discrete_actions.is_empty() {
        ActionRef::Continuous(&batch.continuous_actions[t * dim..(t + 1) * dim])
    } else {
        ActionRef::Discrete(batch.discrete_actions[t])
    }
}

/// Adds the shards' vectors in shard order.
fn sum_in_order(parts: Vec<Vec<f64>>) -> Vec<f64> {
    let mut parts = parts.into_iter();
    let mut total = parts.next().unwrap_or_default();
    for p in parts {
        for (t, x) in total.iter_mut().zip(p) {
            *t += x;
        }
    }
    total
}

/// (1) summed over one shard: sum_t ratio_t A_t.
fn surrogate_sum(
    net: &dyn PolicyNetwork,
    batch: &EpisodeBatch,
    old_dist: &[f64],
    new_dist: &[f64],
    advantages: &[f64],
) -> f64 {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let dim = action_dim(batch);
    (0..batch.steps())
        .map(|t| {
            let a = action(batch, t, dim);
            let ratio = exp(dist.log_prob(&new_dist[t * p..(t + 1) * p], a)
                - dist.log_prob(&old_dist[t * p..(t + 1) * p], a));
            ratio * advantages[t]
        })
        .sum()
}

/// (2) summed over one shard.
fn kl_sum(net: &dyn PolicyNetwork, old_dist: &[f64], new_dist: &[f64]) -> f64 {
    let dist = net.distribution();
    let p = dist.parameter_count();
    (0..old_dist.len() / p)
        .map(|t| dist.kl(&old_dist[t * p..(t + 1) * p], &new_dist[t * p..(t + 1) * p]))
        .sum()
}

/// d(1)/d theta over one shard, of a batch of `n` steps in all.
#[allow(clippy::too_many_arguments)]
fn surrogate_gradient_part(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    cache: &Cache,
    old_dist: &[f64],
    new_dist: &[f64],
    advantages: &[f64],
    n: usize,
) -> Vec<f64> {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let dim = action_dim(batch);
    let mut g = vec![0.0; batch.steps() * p];
    for t in 0..batch.steps() {
        let a = action(batch, t, dim);
        let (o, w) = (&old_dist[t * p..(t + 1) * p], &new_dist[t * p..(t + 1) * p]);
        let ratio = exp(dist.log_prob(w, a) - dist.log_prob(o, a));
        let row = &mut g[t * p..(t + 1) * p];
        dist.log_prob_grad(w, a, row);
        let scale = -ratio * advantages[t] / n as f64;
        row.iter_mut().for_each(|x| *x *= scale);
    }
    net.vjp(params, batch, cache, &g)
}

/// (3) over one shard, of a batch of `n` steps in all, without the damping: the
/// network's Jacobian, the distribution's Fisher matrix, the Jacobian transposed.
fn fisher_vector_part(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    cache: &Cache,
    metric: &[f64],
    v: &[f64],
    n: usize,
) -> Vec<f64> {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let jv = net.jvp(params, batch, cache, v);
    let mut fjv = vec![0.0; batch.steps() * p];
    for t in 0..batch.steps() {
        let step = t * p..(t + 1) * p;
        dist.apply_fisher(&metric[step.clone()], &jv[step.clone()], &mut fjv[step]);
    }
    fjv.iter_mut().for_each(|x| *x /= n as f64);
    net.vjp(params, batch, cache, &fjv)
}

/// The Fisher metric of every step of `dist_params` (see
/// [`metapolicy_common::networks::distributions::Distribution::fisher_metric`]).
fn fisher_metrics(net: &dyn PolicyNetwork, dist_params: &[f64]) -> Vec<f64> {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let mut m = vec![0.0; dist_params.len()];
    for (d, o) in dist_params.chunks_exact(p).zip(m.chunks_exact_mut(p)) {
        dist.fisher_metric(d, o);
    }
    m
}

/// (1): the surrogate loss at `new_dist` given the old distribution parameters.
pub fn surrogate_loss(
    net: &dyn PolicyNetwork,
    batch: &EpisodeBatch,
    old_dist: &[f64],
    new_dist: &[f64],
    advantages: &[f64],
) -> f64 {
    -surrogate_sum(net, batch, old_dist, new_dist, advantages) / batch.steps() as f64
}

/// d(1)/d theta at `params` (whose forward pass gave `new_dist` and `cache`).
pub fn surrogate_gradient(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    cache: &Cache,
    old_dist: &[f64],
    new_dist: &[f64],
    advantages: &[f64],
) -> Vec<f64> {
    let n = batch.steps();
    surrogate_gradient_part(net, params, batch, cache, old_dist, new_dist, advantages, n)
}

/// (2): the mean KL from the old distribution parameters to `new_dist`.
pub fn mean_kl(net: &dyn PolicyNetwork, old_dist: &[f64], new_dist: &[f64]) -> f64 {
    let n = old_dist.len() / net.distribution().parameter_count();
    kl_sum(net, old_dist, new_dist) / n as f64
}

/// d(2)/d theta at `params`: used by tests to check the Fisher-vector product.
pub fn kl_gradient(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    old_dist: &[f64],
) -> Vec<f64> {
    let (new_dist, cache) = net.forward(params, batch);
    let dist = net.distribution();
    let p = dist.parameter_count();
    let n = batch.steps();
    let mut g = vec![0.0; n * p];
    for t in 0..n {
        dist.kl_grad_new(
            &old_dist[t * p..(t + 1) * p],
            &new_dist[t * p..(t + 1) * p],
            &mut g[t * p..(t + 1) * p],
        );
        g[t * p..(t + 1) * p]
            .iter_mut()
            .for_each(|x| *x /= n as f64);
    }
    net.vjp(params, batch, &cache, &g)
}

/// (3): H v, the exact Fisher-vector product at `params` (= theta_old), damped.
pub fn fisher_vector_product(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    cache: &Cache,
    dist_params: &[f64],
    v: &[f64],
    damping: f64,
) -> Vec<f64> {
    let metric = fisher_metrics(net, dist_params);
    let mut hv = fisher_vector_part(net, params, batch, cache, &metric, v, batch.steps());
    for (h, &vi) in hv.iter_mut().zip(v) {
        *h += damping * vi;
    }
    hv
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// (4): solves A x = b for symmetric positive definite A given as `apply`; `None`
/// when `stop` says so between two products.
pub fn conjugate_gradient(
    apply: impl Fn(&[f64]) -> Vec<f64>,
    b: &[f64],
    iterations: usize,
    stop: &dyn Fn() -> bool,
) -> Option<Vec<f64>> {
    let mut x = vec![0.0; b.len()];
    let mut r = b.to_vec();
    let mut p = b.to_vec();
    let mut rr = dot(&r, &r);
    for _ in 0..iterations {
        if rr < 1e-10 {
            break;
        }
        if stop() {
            return None;
        }
        let ap = apply(&p);
        let alpha = rr / dot(&p, &ap);
        for i in 0..x.len() {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        let rr_new = dot(&r, &r);
        let beta = rr_new / rr;
        for i in 0..p.len() {
            p[i] = r[i] + beta * p[i];
        }
        rr = rr_new;
    }
    Some(x)
}

/// One TRPO update of `params` on `batch` with (centred) `advantages`, its products
/// spread over `pool`. `stop` is asked between the products (a few ms apart): when
/// it says so, the update is abandoned with `params` untouched and `None` returned.
pub fn update(
    net: &dyn PolicyNetwork,
    params: &mut [f64],
    batch: &EpisodeBatch,
    advantages: &[f64],
    cfg: &TrpoConfig,
    pool: &ComputePool,
    stop: &dyn Fn() -> bool,
) -> Option<UpdateStats> {
    let shards = Shards::split(batch, advantages, net.is_recurrent());
    update_on(net, params, &shards, cfg, pool, stop)
}

/// As [`update`] with the whole batch as one shard: the single-threaded reference
/// the tests compare with (a subsample of one shard is the whole batch, so this
/// reference always uses the full Fisher matrix).
pub fn update_unsharded(
    net: &dyn PolicyNetwork,
    params: &mut [f64],
    batch: &EpisodeBatch,
    advantages: &[f64],
    cfg: &TrpoConfig,
) -> UpdateStats {
    let shards = Shards::whole(batch, advantages);
    update_on(
        net,
        params,
        &shards,
        cfg,
        &ComputePool::new(1).expect("one thread spawns none"),
        &|| false,
    )
    .expect("never stopped")
}

fn update_on(
    net: &dyn PolicyNetwork,
    params: &mut [f64],
    shards: &Shards,
    cfg: &TrpoConfig,
    pool: &ComputePool,
    stop: &dyn Fn() -> bool,
) -> Option<UpdateStats> {
    let (parts, n) = (&shards.parts, shards.steps);
    let dist = net.distribution();
    let p = dist.parameter_count();
    let theta_old: &[f64] = params;
    // A signal also ends the shards' work at once (a pass of a large network takes
    // seconds): each shard's work is `abandonable`, and every result is read only
    // after `halted()` said no, so no work cut short is ever used (the signal's flag
    // stays set once raised).
    let halted = || stop() || interrupt::requested();
    // The old distribution of every shard, its forward pass's cache and its Fisher
    // metric: all at theta_old, so made once for the gradient and every product.
    let old: Vec<(Vec<f64>, Cache, Vec<f64>)> = pool.map(parts.len(), |s| {
        interrupt::abandonable(|| {
            let (d, cache) = net.forward(theta_old, &parts[s].0);
            let metric = fisher_metrics(net, &d);
            (d, cache, metric)
        })
        .unwrap_or_default()
    });
    if halted() {
        return None;
    }
    let entropy = old
        .iter()
        .map(|(d, _, _)| {
            (0..d.len() / p)
                .map(|t| dist.entropy(&d[t * p..(t + 1) * p]))
                .sum::<f64>()
        })
        .sum::<f64>()
        / n.max(1) as f64;
    // (1) and its gradient at theta_old.
    let sums = pool.map(parts.len(), |s| {
        interrupt::abandonable(|| {
            let ((b, adv), (d, cache, _)) = (&parts[s], &old[s]);
            let loss = surrogate_sum(net, b, d, d, adv);
            let grad = surrogate_gradient_part(net, theta_old, b, cache, d, d, adv, n);
            (loss, grad)
        })
        .unwrap_or_default()
    });
    if halted() {
        return None;
    }
    let loss_before = -sums.iter().map(|(l, _)| l).sum::<f64>() / n as f64;
    let g = sum_in_order(sums.into_iter().map(|(_, g)| g).collect());
    let rejected = |loss_after| UpdateStats {
        loss_before,
        loss_after,
        mean_kl: 0.0,
        entropy,
        accepted: false,
        backtracks: cfg.max_backtracks,
    };
    // (3)-(4): x = H^-1 g, H averaged over the shards `fisher` (all of them unless
    // `fvp_subsample` < 1).
    let fisher = shards.fisher_subset(cfg.fvp_subsample);
    let fisher_steps: usize = fisher.iter().map(|&s| parts[s].0.steps()).sum();
    let fvp = |v: &[f64]| {
        let mut hv = sum_in_order(pool.map(fisher.len(), |i| {
            let s = fisher[i];
            let ((b, _), (_, cache, metric)) = (&parts[s], &old[s]);
            interrupt::abandonable(|| {
                fisher_vector_part(net, theta_old, b, cache, metric, v, fisher_steps)
            })
            .unwrap_or_else(|| vec![0.0; v.len()])
        }));
        for (h, &vi) in hv.iter_mut().zip(v) {
            *h += cfg.cg_damping * vi;
        }
        hv
    };
    let x = conjugate_gradient(fvp, &g, cfg.cg_iterations, &halted)?;
    // (5): the step's scale.
    let xhx = dot(&x, &fvp(&x));
    if halted() {
        return None;
    }
    if !(xhx.is_finite() && xhx > 0.0) {
        return Some(rejected(loss_before));
    }
    let scale = (2.0 * cfg.step_size / xhx).sqrt();
    // (6): the line search.
    let old_params = theta_old.to_vec();
    let mut candidate = vec![0.0; old_params.len()];
    for j in 0..cfg.max_backtracks {
        if halted() {
            return None;
        }
        let frac = cfg.backtrack_ratio.powi(j as i32) * scale;
        for i in 0..candidate.len() {
            candidate[i] = old_params[i] - frac * x[i];
        }
        let sums = pool.map(parts.len(), |s| {
            let ((b, adv), (d, _, _)) = (&parts[s], &old[s]);
            interrupt::abandonable(|| {
                let (new_dist, _) = net.forward(&candidate, b);
                (
                    surrogate_sum(net, b, d, &new_dist, adv),
                    kl_sum(net, d, &new_dist),
                )
            })
            .unwrap_or_default()
        });
        if halted() {
            return None;
        }
        let loss = -sums.iter().map(|(l, _)| l).sum::<f64>() / n as f64;
        let kl = sums.iter().map(|(_, k)| k).sum::<f64>() / n as f64;
        if loss < loss_before && kl <= cfg.step_size {
            params.copy_from_slice(&candidate);
            return Some(UpdateStats {
                loss_before,
                loss_after: loss,
                mean_kl: kl,
                entropy,
                accepted: true,
                backtracks: j,
            });
        }
    }
    // Nothing accepted: the parameters stay where they were.
    Some(rejected(loss_before))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shards(count: usize) -> Shards {
        Shards {
            parts: (0..count)
                .map(|_| (EpisodeBatch::default(), Vec::new()))
                .collect(),
            steps: 0,
        }
    }

    #[test]
    fn the_fisher_subset_is_evenly_spaced_and_never_empty() {
        assert_eq!(shards(8).fisher_subset(1.0), (0..8).collect::<Vec<_>>());
        assert_eq!(shards(8).fisher_subset(0.25), vec![0, 4]);
        assert_eq!(shards(8).fisher_subset(0.5), vec![0, 2, 4, 6]);
        assert_eq!(shards(10).fisher_subset(0.3), vec![0, 3, 6]);
        assert_eq!(shards(8).fisher_subset(1e-9), vec![0]);
        assert_eq!(shards(1).fisher_subset(0.1), vec![0]);
        assert!(shards(0).fisher_subset(0.5).is_empty());
    }
}
