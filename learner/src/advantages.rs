//! Discounted returns and generalised advantage estimation (GAE), as rllab computes
//! them for each episode:
//!
//!   R_t      = sum_l gamma^l r_{t+l}                           (returns, to fit the baseline)
//!   delta_t  = r_t + gamma b_{t+1} - b_t,  b_T = 0              (TD residuals)
//!   A_t      = sum_l (gamma lambda)^l delta_{t+l}               (advantages)
//!
//! then the advantages of the whole batch are centred and scaled to unit variance,
//! and the baseline's fit is scored by the share of the returns' variance it explains.

/// y_t = x_t + factor y_{t+1}, from the end.
pub fn discount_cumsum(x: &[f64], factor: f64) -> Vec<f64> {
    let mut out = vec![0.0; x.len()];
    let mut acc = 0.0;
    for t in (0..x.len()).rev() {
        acc = x[t] + factor * acc;
        out[t] = acc;
    }
    out
}

/// GAE advantages of one episode, given its rewards and baseline values.
pub fn gae(rewards: &[f64], baselines: &[f64], discount: f64, gae_lambda: f64) -> Vec<f64> {
    let n = rewards.len();
    let deltas: Vec<f64> = (0..n)
        .map(|t| {
            let next = if t + 1 < n { baselines[t + 1] } else { 0.0 };
            rewards[t] + discount * next - baselines[t]
        })
        .collect();
    discount_cumsum(&deltas, discount * gae_lambda)
}

/// (A - mean) / (std + 1e-8) over the batch, in place.
pub fn center_and_scale(advantages: &mut [f64]) {
    let n = advantages.len().max(1) as f64;
    let mean = advantages.iter().sum::<f64>() / n;
    let var = advantages
        .iter()
        .map(|a| (a - mean) * (a - mean))
        .sum::<f64>()
        / n;
    let std = var.sqrt();
    advantages
        .iter_mut()
        .for_each(|a| *a = (*a - mean) / (std + 1e-8));
}

/// How much of the returns' variance the baseline explains (rllab's
/// explained_variance_1d): 1 - Var(returns - predictions) / Var(returns).
pub fn explained_variance(predictions: &[f64], returns: &[f64]) -> f64 {
    let var = |x: &[f64]| {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64
    };
    let vy = var(returns);
    if vy < 1e-8 {
        return if var(predictions) < 1e-8 { 1.0 } else { 0.0 };
    }
    let diff: Vec<f64> = returns
        .iter()
        .zip(predictions)
        .map(|(y, p)| y - p)
        .collect();
    1.0 - var(&diff) / vy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discounted_sums_by_hand() {
        assert_eq!(
            discount_cumsum(&[1.0, 2.0, 3.0], 0.5),
            vec![1.0 + 0.5 * (2.0 + 0.5 * 3.0), 2.0 + 1.5, 3.0]
        );
    }

    #[test]
    fn gae_with_lambda_one_is_returns_minus_baseline() {
        let r = [1.0, -2.0, 0.5, 3.0];
        let b = [0.3, 0.1, -0.2, 0.7];
        let a = gae(&r, &b, 0.9, 1.0);
        let ret = discount_cumsum(&r, 0.9);
        for t in 0..4 {
            assert!((a[t] - (ret[t] - b[t])).abs() < 1e-12);
        }
    }

    #[test]
    fn centred_advantages_have_zero_mean_unit_std() {
        let mut a = vec![1.0, 2.0, 3.0, 10.0];
        center_and_scale(&mut a);
        let mean: f64 = a.iter().sum::<f64>() / 4.0;
        let var: f64 = a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
        assert!(mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-6);
    }
}
