//! Seed derivation and the simulation random number generator.
//!
//! Every random draw of a run comes from a generator seeded by [`derive`] from the run
//! seed and the draw's coordinates (iteration, episode index, purpose), never from a
//! shared stream, so the draws do not depend on which worker ran what, or in which
//! order. ChaCha8 is value-stable across platforms and crate versions.

use rand::{Rng, SeedableRng};

/// The generator used for everything that must be reproducible.
pub type SimRng = rand_chacha::ChaCha8Rng;

/// Purposes that keep derived streams apart when they share coordinates.
pub mod stream {
    pub const EPISODE: u64 = 0x4550_4953;
    pub const NOISE: u64 = 0x4e4f_4953;
    pub const POLICY: u64 = 0x504f_4c49;
    pub const MAP: u64 = 0x4d41_5053;
    pub const TRAINING: u64 = 0x5452_4149;
    pub const EVALUATION: u64 = 0x4556_414c;
    pub const EXPLORING: u64 = 0x4558_504c;
    pub const BANDIT: u64 = 0x4241_4e44;
    pub const DISTILL: u64 = 0x4449_5354;
}

/// SplitMix64 finaliser: a bijective mix with good avalanche.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A seed that depends on `base` and every coordinate in `parts`, in order.
pub fn derive(base: u64, parts: &[u64]) -> u64 {
    parts.iter().fold(mix(base), |acc, &p| mix(acc ^ mix(p)))
}

/// A fresh generator for `seed`.
pub fn rng(seed: u64) -> SimRng {
    SimRng::seed_from_u64(seed)
}

/// A uniform draw from `[lo, hi)`.
#[inline]
pub fn uniform(rng: &mut SimRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A standard normal draw (Box-Muller on the bit-reproducible `math` functions).
pub fn standard_normal(rng: &mut SimRng) -> f64 {
    // 1 - u lies in (0, 1], so the logarithm is finite.
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * crate::math::ln(u1)).sqrt() * crate::math::cos(2.0 * crate::math::PI * u2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derive_depends_on_every_coordinate_and_order() {
        let a = derive(1, &[2, 3]);
        assert_ne!(a, derive(1, &[3, 2]));
        assert_ne!(a, derive(2, &[2, 3]));
        assert_ne!(a, derive(1, &[2, 4]));
        assert_eq!(a, derive(1, &[2, 3]));
    }

    #[test]
    fn normal_draws_have_unit_moments() {
        let mut r = rng(7);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| standard_normal(&mut r)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
    }
}
