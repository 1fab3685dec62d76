//! `lqr`: the discrete-time LQR gain of a linear model, acting as u = -K e with |u|
//! clipped to `u_max`.
//!
//! The gain comes from iterating the discrete Riccati equation
//!   P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA,   K = (R + B'PB)^-1 B'PA
//! to a fixed point (nalgebra, f64).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::{InvalidParameters, Memory, Policy};
use crate::domains::{Action, ActionSpace};
use crate::seed::SimRng;

/// The LQR solve failed (not stabilisable, or a singular R + B'PB).
#[derive(Debug, thiserror::Error)]
#[error("LQR: {0}")]
pub struct LqrError(String);

/// Solves the discrete algebraic Riccati equation by fixed-point iteration and returns
/// the gain K (inputs x states).
pub fn discrete_lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LqrError> {
    let mut p = q.clone();
    for _ in 0..100_000 {
        let btp = b.transpose() * &p;
        let s = r + &btp * b;
        let s_inv = s
            .try_inverse()
            .ok_or_else(|| LqrError("R + B'PB is singular".into()))?;
        let k = &s_inv * &btp * a;
        let next = q + a.transpose() * &p * a - a.transpose() * &p * b * &k;
        let change = (&next - &p).abs().max();
        if !change.is_finite() {
            return Err(LqrError(
                "the Riccati iteration diverged (is (A, B) stabilisable?)".into(),
            ));
        }
        p = next;
        if change <= 1e-12 * p.abs().max().max(1.0) {
            let btp = b.transpose() * &p;
            let s_inv = (r + &btp * b)
                .try_inverse()
                .ok_or_else(|| LqrError("R + B'PB is singular".into()))?;
            return Ok(s_inv * btp * a);
        }
    }
    Err(LqrError(
        "the Riccati iteration did not converge in 100000 iterations".into(),
    ))
}

/// What an `lqr` policy file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqrParameters {
    /// K, one row per control input.
    pub gain: Vec<Vec<f64>>,
    pub u_max: f64,
}

/// u = -K e, norm-clipped.
#[derive(Clone, Debug)]
pub struct LqrPolicy {
    gain: DMatrix<f64>,
    u_max: f64,
    action_space: ActionSpace,
}

impl LqrPolicy {
    pub fn new(gain: DMatrix<f64>, u_max: f64) -> Self {
        let action_space = ActionSpace::Continuous {
            dim: gain.nrows(),
            max_norm: u_max,
        };
        LqrPolicy {
            gain,
            u_max,
            action_space,
        }
    }

    pub fn from_parameters(p: &LqrParameters) -> Result<Self, InvalidParameters> {
        Self::checked(p).map_err(InvalidParameters)
    }

    fn checked(p: &LqrParameters) -> Result<Self, String> {
        let rows = p.gain.len();
        let cols = p.gain.first().map_or(0, Vec::len);
        if rows == 0 || cols == 0 {
            return Err("lqr gain is empty".into());
        }
        if let Some((i, row)) = p.gain.iter().enumerate().find(|(_, r)| r.len() != cols) {
            return Err(format!(
                "lqr gain row {i} has {} entries, row 0 has {cols}",
                row.len()
            ));
        }
        let sound =
            super::within_scale(p.gain.iter().flatten()) && p.u_max.is_finite() && p.u_max > 0.0;
        if !sound {
            return Err(format!(
                "lqr gain and u_max must be finite, the gain at most {:e} in magnitude, u_max > 0",
                super::MAX_PARAMETER
            ));
        }
        Ok(LqrPolicy::new(
            DMatrix::from_fn(rows, cols, |i, j| p.gain[i][j]),
            p.u_max,
        ))
    }

    pub fn parameters(&self) -> LqrParameters {
        LqrParameters {
            gain: (0..self.gain.nrows())
                .map(|i| self.gain.row(i).iter().copied().collect())
                .collect(),
            u_max: self.u_max,
        }
    }

    pub fn gain(&self) -> &DMatrix<f64> {
        &self.gain
    }
}

impl Policy for LqrPolicy {
    fn kind(&self) -> &'static str {
        "lqr"
    }

    fn obs_dim(&self) -> usize {
        self.gain.ncols()
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn act(&self, obs: &[f64], _memory: &mut Memory, _rng: &mut SimRng) -> Action {
        let u = -(&self.gain * DVector::from_column_slice(obs));
        let norm = u.norm();
        let u = if norm > self.u_max {
            u * (self.u_max / norm)
        } else {
            u
        };
        Action::Continuous(u.iter().copied().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_riccati_matches_closed_form() {
        // a = b = q = r = 1: P solves P = 1 + P - P^2/(1+P)  =>  P^2 - P - 1 = 0.
        let one = DMatrix::from_element(1, 1, 1.0);
        let k = discrete_lqr(&one, &one, &one, &one).unwrap();
        let p = (1.0 + 5f64.sqrt()) / 2.0;
        assert!((k[(0, 0)] - p / (1.0 + p)).abs() < 1e-10);
    }

    #[test]
    fn gain_stabilises_a_rotated_unstable_model() {
        let a = DMatrix::from_row_slice(2, 2, &[1.05, 0.02, -0.01, 1.03]);
        let b = DMatrix::from_row_slice(2, 2, &[0.0, -1.0, 1.0, 0.0]);
        let i = DMatrix::identity(2, 2);
        let k = discrete_lqr(&a, &b, &i, &i).unwrap();
        let closed = &a - &b * &k;
        let spectral = closed
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max);
        assert!(spectral < 1.0, "closed loop spectral radius {spectral}");
    }
}
