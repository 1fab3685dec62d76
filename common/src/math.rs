//! Bit-reproducible transcendental functions.
//!
//! The platform `libm` behind `f64::sin` and friends differs between hosts in the last
//! bits, which would make a run's results depend on which machine simulated which
//! episode. Every simulation and policy computation goes through these pure-Rust
//! versions instead (`sqrt` is exact in IEEE 754, so `f64::sqrt` is already safe).

pub use std::f64::consts::PI;

#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}

#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

#[inline]
pub fn tan(x: f64) -> f64 {
    libm::tan(x)
}

#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}

#[inline]
pub fn tanh(x: f64) -> f64 {
    libm::tanh(x)
}

#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

#[inline]
pub fn pow(x: f64, y: f64) -> f64 {
    libm::pow(x, y)
}

#[inline]
pub fn log10(x: f64) -> f64 {
    libm::log10(x)
}

#[inline]
pub fn hypot(x: f64, y: f64) -> f64 {
    libm::hypot(x, y)
}

/// ln |Gamma(x)|.
#[inline]
pub fn ln_gamma(x: f64) -> f64 {
    libm::lgamma(x)
}

/// The complementary error function, 1 - erf(x), accurate in the tail.
#[inline]
pub fn erfc(x: f64) -> f64 {
    libm::erfc(x)
}

// exp(x) = 2^m * 2^(j/64) * exp(r), with x = (64 m + j) ln2/64 + r, |r| <= ln2/128.
const EXP_INV_STEP: f64 = 64.0 / std::f64::consts::LN_2;
// ln2/64 split in two; EXP_STEP_HI ends in 32 zero bits so k * EXP_STEP_HI is exact.
const EXP_STEP_HI: f64 = 0.010_830_417_275_428_772;
const EXP_STEP_LO: f64 = 7.420_820_373_486_988e-9;
const EXP_ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52

/// The degree-5 polynomial for exp(r) and the table entry: 2^(j/64) exp(r).
#[inline(always)]
fn exp_mantissa(x: f64, kf: f64, j: usize) -> f64 {
    let r = (x - kf * EXP_STEP_HI) - kf * EXP_STEP_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0)))));
    EXP2[j] * p
}

/// exp(x) within a few ulps of `exp` for |x| <= 708, inlined: the RBF features call
/// it for every active kernel, where `libm::exp`'s call and special cases cost more
/// than the rest of the feature computation. Pure arithmetic, so it gives the same
/// bits everywhere. Where 2^m would leave the normal range it gives 0 below and
/// infinity above (a softmax's exp(l - max) with a far-behind logit, a log-std that
/// drifted), never the wrapped exponent's garbage; NaN stays NaN.
#[inline]
pub fn exp_fast(x: f64) -> f64 {
    let kf = (x * EXP_INV_STEP + EXP_ROUND) - EXP_ROUND;
    if kf < -1022.0 * 64.0 {
        return 0.0;
    }
    if kf >= 1024.0 * 64.0 {
        return f64::INFINITY;
    }
    let k = kf as i64;
    let m = k >> 6;
    let scale = f64::from_bits(((m + 1023) as u64) << 52);
    exp_mantissa(x, kf, (k & 63) as usize) * scale
}

/// `exp_fast` in a form a loop over a slice vectorises, for -709 <= x <= 709: the
/// integer k from the rounding constant's bits instead of a float-to-int conversion,
/// and 2^m by a logical shift (k + 1023 * 64 >= 0 there). The same operations on the
/// same values, so the same bits as `exp_fast` (a test checks).
#[inline(always)]
pub(crate) fn exp_lanes(x: f64) -> f64 {
    let y = x * EXP_INV_STEP + EXP_ROUND;
    let kf = y - EXP_ROUND;
    let bits = y.to_bits();
    // k = bits - EXP_ROUND's bits; its low 6 bits are zero, so k & 63 = bits & 63.
    let biased = bits
        .wrapping_sub(EXP_ROUND.to_bits())
        .wrapping_add(1023 * 64);
    let scale = f64::from_bits((biased >> 6) << 52);
    exp_mantissa(x, kf, (bits & 63) as usize) * scale
}

include!("exp2_table.rs");

/// tanh(x) from `exp_fast`: (1 - e^{-2|x|}) / (1 + e^{-2|x|}) with the sign of x.
/// Within about 1e-16 absolutely of `tanh` (relatively less precise near 0, which a
/// network activation does not mind), and much cheaper than libm's.
#[inline]
pub fn tanh_fast(x: f64) -> f64 {
    let a = x.abs().min(40.0);
    let t = exp_fast(-2.0 * a);
    ((1.0 - t) / (1.0 + t)).copysign(x)
}

/// `tanh_fast` in a form a loop over a slice vectorises (`exp_lanes`, as -2|x| >=
/// -80): the same bits as `tanh_fast` (a test checks).
#[inline(always)]
pub fn tanh_lanes(x: f64) -> f64 {
    let a = x.abs().min(40.0);
    let t = exp_lanes(-2.0 * a);
    ((1.0 - t) / (1.0 + t)).copysign(x)
}

/// Wraps an angle into [-pi, pi] the way RLPy's `wrap` does: add or subtract 2 pi
/// while outside (not a modulo, so values already inside keep their exact bits).
#[inline]
pub fn wrap_angle(mut theta: f64) -> f64 {
    let period = 2.0 * PI;
    // Far out of range (or not a number), the loops below would take forever: take
    // the remainder first (exact in IEEE arithmetic). Headings in range never get here,
    // so their bits are unchanged.
    if !theta.is_finite() {
        return f64::NAN;
    }
    if theta.abs() > 64.0 * PI {
        theta %= period;
    }
    while theta > PI {
        theta -= period;
    }
    while theta < -PI {
        theta += period;
    }
    theta
}

/// Clamps `x` into `[lo, hi]` (RLPy's `bound`).
#[inline]
pub fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    x.max(lo).min(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_keeps_inside_values_and_wraps_outside_ones() {
        assert_eq!(wrap_angle(1.0), 1.0);
        assert!((wrap_angle(PI + 0.5) - (-PI + 0.5)).abs() < 1e-15);
        assert!((wrap_angle(-PI - 0.5) - (PI - 0.5)).abs() < 1e-15);
        assert!((wrap_angle(7.0 * PI) - PI).abs() < 1e-12);
        // Huge and non-finite angles end at once (a huge `dt` once looped forever).
        for theta in [1e12, -1e308, f64::MAX] {
            let w = wrap_angle(theta);
            assert!((-PI..=PI).contains(&w), "{theta} -> {w}");
        }
        assert!(wrap_angle(f64::INFINITY).is_nan() && wrap_angle(f64::NAN).is_nan());
    }

    #[test]
    fn exp_fast_is_within_a_few_ulps_of_libm() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -700.0 + i as f64 * 0.0070001;
            let (a, b) = (exp_fast(x), exp(x));
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        assert_eq!(exp_fast(0.0), 1.0);
    }

    #[test]
    fn exp_lanes_gives_exp_fasts_bits() {
        let mut rng = crate::seed::rng(4);
        let ends = [-709.0, -708.5, -708.4, 0.0, -0.0, 1e-300, 709.0];
        let random = (0..200_000).map(|_| crate::seed::uniform(&mut rng, -709.0, 709.0));
        for x in ends.into_iter().chain(random) {
            assert_eq!(exp_lanes(x).to_bits(), exp_fast(x).to_bits(), "x = {x}");
        }
    }

    #[test]
    fn exp_fast_saturates_outside_the_normal_range() {
        // Before the range checks these gave a wrapped exponent's garbage (exp(-1000)
        // about -1.3e182, exp(-709.5) -inf, exp(710.5) -0).
        for x in [-709.0, -745.0, -1000.0, -1e300, f64::NEG_INFINITY] {
            assert_eq!(exp_fast(x), 0.0, "x = {x}");
        }
        for x in [710.0, 1000.0, 1e300, f64::INFINITY] {
            assert_eq!(exp_fast(x), f64::INFINITY, "x = {x}");
        }
        assert!(exp_fast(f64::NAN).is_nan());
        // Continuous at both ends of the range it computes.
        let mut last = 0.0;
        for i in 0..4000 {
            let x = -709.0 + i as f64 * 0.001;
            let y = exp_fast(x);
            assert!(y >= last && y < 1e-306, "x = {x}: {y}");
            last = y;
        }
        let top = exp_fast(709.7);
        assert!(top.is_finite() && top > 1e308, "{top}");
    }

    #[test]
    fn tanh_lanes_gives_tanh_fasts_bits() {
        let mut rng = crate::seed::rng(9);
        let specials = [
            0.0,
            -0.0,
            1e-300,
            -1e-300,
            40.0,
            -40.0,
            1e300,
            f64::INFINITY,
        ];
        let random = (0..200_000).map(|i| {
            let scale = [1e-8, 1e-3, 1.0, 5.0, 30.0, 100.0][i % 6];
            crate::seed::uniform(&mut rng, -scale, scale)
        });
        for x in specials.into_iter().chain(random) {
            assert_eq!(tanh_lanes(x).to_bits(), tanh_fast(x).to_bits(), "x = {x:e}");
            assert_eq!(
                tanh_lanes(-x).to_bits(),
                tanh_fast(-x).to_bits(),
                "x = {:e}",
                -x
            );
        }
    }

    #[test]
    fn tanh_fast_is_close_to_tanh() {
        for i in 0..100_000 {
            let x = -30.0 + i as f64 * 0.0006;
            assert!((tanh_fast(x) - tanh(x)).abs() < 4e-16, "x = {x}");
        }
        assert_eq!(tanh_fast(1000.0), 1.0);
        assert_eq!(tanh_fast(-1000.0), -1.0);
    }

    #[test]
    #[allow(clippy::disallowed_methods)] // the platform's, to compare with
    fn libm_matches_std_closely() {
        for i in 0..1000 {
            let x = -10.0 + i as f64 * 0.02;
            assert!((sin(x) - x.sin()).abs() < 1e-15);
            assert!((exp(x) - x.exp()).abs() <= 1e-15 * x.exp().max(1.0));
        }
    }
}
