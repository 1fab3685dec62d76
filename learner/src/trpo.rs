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

use metapolicy_common::math::exp;
use metapolicy_common::networks::distributions::ActionRef;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};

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

fn action_dim(batch: &EpisodeBatch) -> usize {
    batch.continuous_actions.len() / batch.steps().max(1)
}

/// (1): the surrogate loss at `new_dist` given the old distribution parameters.
pub fn surrogate_loss(
    net: &dyn PolicyNetwork,
    batch: &EpisodeBatch,
    old_dist: &[f64],
    new_dist: &[f64],
    advantages: &[f64],
) -> f64 {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let dim = action_dim(batch);
    let n = batch.steps();
    let total: f64 = (0..n)
        .map(|t| {
            let a = action(batch, t, dim);
            let ratio = exp(dist.log_prob(&new_dist[t * p..(t + 1) * p], a)
                - dist.log_prob(&old_dist[t * p..(t + 1) * p], a));
            ratio * advantages[t]
        })
        .sum();
    -total / n as f64
}

/// d(1)/d theta at `params` (whose forward pass gave `new_dist` and `cache`).
pub fn surrogate_gradient(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    cache: &metapolicy_common::networks::Cache,
    old_dist: &[f64],
    new_dist: &[f64],
    advantages: &[f64],
) -> Vec<f64> {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let dim = action_dim(batch);
    let n = batch.steps();
    let mut g = vec![0.0; n * p];
    for t in 0..n {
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

/// (2): the mean KL from the old distribution parameters to `new_dist`.
pub fn mean_kl(net: &dyn PolicyNetwork, old_dist: &[f64], new_dist: &[f64]) -> f64 {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let n = old_dist.len() / p;
    (0..n)
        .map(|t| dist.kl(&old_dist[t * p..(t + 1) * p], &new_dist[t * p..(t + 1) * p]))
        .sum::<f64>()
        / n as f64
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

/// (3): H v, the exact Fisher-vector product at `params` (= theta_old): the
/// network's Jacobian, the distribution's Fisher matrix, the Jacobian transposed.
pub fn fisher_vector_product(
    net: &dyn PolicyNetwork,
    params: &[f64],
    batch: &EpisodeBatch,
    cache: &metapolicy_common::networks::Cache,
    dist_params: &[f64],
    v: &[f64],
    damping: f64,
) -> Vec<f64> {
    let dist = net.distribution();
    let p = dist.parameter_count();
    let n = batch.steps();
    let jv = net.jvp(params, batch, cache, v);
    let mut fjv = vec![0.0; n * p];
    for t in 0..n {
        dist.fisher_apply(
            &dist_params[t * p..(t + 1) * p],
            &jv[t * p..(t + 1) * p],
            &mut fjv[t * p..(t + 1) * p],
        );
    }
    fjv.iter_mut().for_each(|x| *x /= n as f64);
    let mut hv = net.vjp(params, batch, cache, &fjv);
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

/// One TRPO update of `params` on `batch` with (centred) `advantages`. `stop` is
/// asked between the products (a few ms apart): when it says so, the update is
/// abandoned with `params` untouched and `None` returned.
pub fn update(
    net: &dyn PolicyNetwork,
    params: &mut [f64],
    batch: &EpisodeBatch,
    advantages: &[f64],
    cfg: &TrpoConfig,
    stop: &dyn Fn() -> bool,
) -> Option<UpdateStats> {
    let (old_dist, cache) = net.forward(params, batch);
    let dist = net.distribution();
    let p = dist.parameter_count();
    let n = batch.steps();
    let entropy = (0..n)
        .map(|t| dist.entropy(&old_dist[t * p..(t + 1) * p]))
        .sum::<f64>()
        / n.max(1) as f64;
    let loss_before = surrogate_loss(net, batch, &old_dist, &old_dist, advantages);
    let g = surrogate_gradient(net, params, batch, &cache, &old_dist, &old_dist, advantages);
    let rejected = |loss_after| UpdateStats {
        loss_before,
        loss_after,
        mean_kl: 0.0,
        entropy,
        accepted: false,
        backtracks: cfg.max_backtracks,
    };
    let fvp =
        |v: &[f64]| fisher_vector_product(net, params, batch, &cache, &old_dist, v, cfg.cg_damping);
    let x = conjugate_gradient(fvp, &g, cfg.cg_iterations, stop)?;
    let xhx = dot(&x, &fvp(&x));
    if !(xhx.is_finite() && xhx > 0.0) {
        return Some(rejected(loss_before));
    }
    let scale = (2.0 * cfg.step_size / xhx).sqrt();
    let old = params.to_vec();
    let mut candidate = vec![0.0; params.len()];
    for j in 0..cfg.max_backtracks {
        if stop() {
            return None;
        }
        let frac = cfg.backtrack_ratio.powi(j as i32) * scale;
        for i in 0..candidate.len() {
            candidate[i] = old[i] - frac * x[i];
        }
        let (new_dist, _) = net.forward(&candidate, batch);
        let loss = surrogate_loss(net, batch, &old_dist, &new_dist, advantages);
        let kl = mean_kl(net, &old_dist, &new_dist);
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
