//! rllab's linear feature baseline: a ridge regression of the discounted returns on
//! per-step features of the observation and the time step.
//!
//!   features(t) = [clip(o_t, -10, 10), clip(o_t, -10, 10)^2, t/100, (t/100)^2, (t/100)^3, 1]
//!   w = argmin |F w - R|^2 + reg |w|^2,  reg = 1e-5 (x10 while the solve fails)

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The fitted coefficients (none before the first fit: the baseline predicts 0).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinearFeatureBaseline {
    pub coefficients: Option<Vec<f64>>,
}

/// Features per step for observations of `obs_dim` (the coefficients a fit has).
pub fn feature_width(obs_dim: usize) -> usize {
    2 * obs_dim + 4
}

/// The features of steps 0..len of one episode, row-major.
pub fn features(observations: &[f64], obs_dim: usize, len: usize) -> (Vec<f64>, usize) {
    let width = feature_width(obs_dim);
    let mut f = Vec::with_capacity(len * width);
    for t in 0..len {
        let o = &observations[t * obs_dim..(t + 1) * obs_dim];
        f.extend(o.iter().map(|x| x.clamp(-10.0, 10.0)));
        f.extend(o.iter().map(|x| x.clamp(-10.0, 10.0).powi(2)));
        let al = t as f64 / 100.0;
        f.extend([al, al * al, al * al * al, 1.0]);
    }
    (f, width)
}

impl LinearFeatureBaseline {
    /// Predicted values of the steps of one episode.
    pub fn predict(&self, observations: &[f64], obs_dim: usize, len: usize) -> Vec<f64> {
        let Some(w) = &self.coefficients else {
            return vec![0.0; len];
        };
        let (f, width) = features(observations, obs_dim, len);
        (0..len)
            .map(|t| {
                f[t * width..(t + 1) * width]
                    .iter()
                    .zip(w)
                    .map(|(a, b)| a * b)
                    .sum()
            })
            .collect()
    }

    /// Refits on episodes given as (observations, discounted returns) pairs.
    pub fn fit(&mut self, episodes: &[(&[f64], &[f64])], obs_dim: usize) {
        let width = feature_width(obs_dim);
        let mut ftf = DMatrix::<f64>::zeros(width, width);
        let mut ftr = DVector::<f64>::zeros(width);
        for (obs, returns) in episodes {
            let (f, _) = features(obs, obs_dim, returns.len());
            for (t, &r) in returns.iter().enumerate() {
                let row = &f[t * width..(t + 1) * width];
                for i in 0..width {
                    ftr[i] += row[i] * r;
                    for j in 0..width {
                        ftf[(i, j)] += row[i] * row[j];
                    }
                }
            }
        }
        let mut reg = 1e-5;
        for _ in 0..5 {
            let a = &ftf + DMatrix::<f64>::identity(width, width) * reg;
            if let Some(w) = a
                .lu()
                .solve(&ftr)
                .filter(|w| w.iter().all(|x| x.is_finite()))
            {
                self.coefficients = Some(w.iter().copied().collect());
                return;
            }
            reg *= 10.0;
        }
    }
}
