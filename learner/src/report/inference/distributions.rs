//! Student's t and the standard normal distribution: tails and quantiles, computed
//! here from `metapolicy_common::math` (a pure-Rust libm). A statistics crate calls
//! the platform's libm, whose last bits differ between hosts (glibc picks a variant
//! by CPU), and a p-value or an interval in report.json must have the same bits on
//! any machine (`clippy.toml` keeps f64's own transcendental methods out).
//!
//! Student's t tail is the regularized incomplete beta function,
//! P(T > t) = I_x(dof/2, 1/2) / 2 with x = dof / (dof + t^2), evaluated by its
//! continued fraction (modified Lentz); a quantile is found by bisection on the
//! tail, to the last bit.

use metapolicy_common::math;

/// Student's t distribution with `dof` degrees of freedom (centred, unit scale).
#[derive(Clone, Copy, Debug)]
pub struct StudentT {
    dof: f64,
}

impl StudentT {
    /// `None` unless `dof` is positive and finite.
    pub fn new(dof: f64) -> Option<StudentT> {
        (dof > 0.0 && dof.is_finite()).then_some(StudentT { dof })
    }

    /// P(T > t).
    pub fn sf(&self, t: f64) -> f64 {
        if t.is_nan() {
            return f64::NAN;
        }
        let half_tail = self.both_tails(t) / 2.0;
        if t > 0.0 { half_tail } else { 1.0 - half_tail }
    }

    /// P(T < t).
    pub fn cdf(&self, t: f64) -> f64 {
        if t.is_nan() {
            return f64::NAN;
        }
        let half_tail = self.both_tails(t) / 2.0;
        if t < 0.0 { half_tail } else { 1.0 - half_tail }
    }

    /// P(|T| > |t|) = I_x(dof/2, 1/2), x = dof / (dof + t^2), 1 - x computed apart
    /// so that a small t keeps its precision.
    fn both_tails(&self, t: f64) -> f64 {
        if t.is_infinite() {
            return 0.0;
        }
        let t2 = t * t;
        let denominator = self.dof + t2;
        regularized_beta(
            self.dof / 2.0,
            0.5,
            self.dof / denominator,
            t2 / denominator,
        )
    }

    /// The t with P(T < t) = `p`, for p in (0, 1); NaN outside.
    pub fn quantile(&self, p: f64) -> f64 {
        if !(p > 0.0 && p < 1.0) {
            return f64::NAN;
        }
        if p == 0.5 {
            return 0.0;
        }
        // By symmetry, the |t| whose upper tail is the smaller of p and 1 - p (each
        // exact on its own side: 1 - p of a tiny p would round to 1), with p's sign.
        let (tail, sign) = if p < 0.5 { (p, -1.0) } else { (1.0 - p, 1.0) };
        // The upper tail decreases in t: bracket it, then halve to the last bit.
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        while self.sf(hi) > tail {
            lo = hi;
            hi *= 2.0;
            if hi > 1e300 {
                return sign * f64::INFINITY;
            }
        }
        loop {
            let mid = lo + (hi - lo) / 2.0;
            if mid <= lo || mid >= hi {
                return sign * hi;
            }
            if self.sf(mid) > tail {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
}

/// Student's t quantile `q` at `dof` degrees of freedom; NaN for a `dof` that is not
/// positive and finite.
pub fn t_quantile(q: f64, dof: f64) -> f64 {
    StudentT::new(dof).map_or(f64::NAN, |d| d.quantile(q))
}

/// P(Z < z) for the standard normal.
pub fn normal_cdf(z: f64) -> f64 {
    math::erfc(-z / std::f64::consts::SQRT_2) / 2.0
}

/// P(Z > z) for the standard normal.
pub fn normal_sf(z: f64) -> f64 {
    math::erfc(z / std::f64::consts::SQRT_2) / 2.0
}

/// I_x(a, b), with y = 1 - x given apart. The continued fraction converges fast
/// below x = (a + 1) / (a + b + 2); above, I_x(a, b) = 1 - I_y(b, a).
fn regularized_beta(a: f64, b: f64, x: f64, y: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if y <= 0.0 {
        return 1.0;
    }
    let ln_beta = math::ln_gamma(a) + math::ln_gamma(b) - math::ln_gamma(a + b);
    // x^a y^b / B(a, b), the factor in front of the fraction.
    let front = math::exp(a * math::ln(x) + b * math::ln(y) - ln_beta);
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_fraction(b, a, y) / b
    }
}

/// The continued fraction of I_x(a, b) (its terms d_{2m} and d_{2m+1}), by the
/// modified Lentz method.
fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-16;
    const MAX_TERMS: usize = 10_000;
    let not_tiny = |v: f64| if v.abs() < TINY { TINY } else { v };
    let mut c = 1.0;
    let mut d = 1.0 / not_tiny(1.0 - (a + b) * x / (a + 1.0));
    let mut h = d;
    for m in 1..=MAX_TERMS {
        let m = m as f64;
        let even = m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m));
        d = 1.0 / not_tiny(1.0 + even * d);
        c = not_tiny(1.0 + even / c);
        h *= d * c;
        let odd = -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
        d = 1.0 / not_tiny(1.0 + odd * d);
        c = not_tiny(1.0 + odd / c);
        let step = d * c;
        h *= step;
        if (step - 1.0).abs() < EPS {
            break;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Within `tol` relative to b below 1, absolute above.
    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().clamp(1e-300, 1.0)
    }

    /// Quantiles as scipy.stats.t.ppf gives them (1.11), and tails known exactly.
    #[test]
    fn known_quantiles_and_tails() {
        let t = |dof: f64| StudentT::new(dof).unwrap();
        for (dof, p, q) in [
            (1.0, 0.975, 12.706204736174694),
            (4.0, 0.975, 2.776_445_105_197_793_4),
            (9.0, 0.975, 2.262157162798205),
            (29.0, 0.95, 1.6991270265334972),
            (4.0, 0.8, 0.940_964_577_235_181_6),
            (2.5, 0.99, 5.353111173030872),
        ] {
            let got = t(dof).quantile(p);
            assert!(
                (got - q).abs() < 1e-12 * q,
                "qt({p}, {dof}) = {got}, not {q}"
            );
            assert!((t(dof).cdf(q) - p).abs() < 1e-14, "pt({q}, {dof})");
            assert!((t(dof).sf(-q) - p).abs() < 1e-14);
            assert!(close(t(dof).quantile(1.0 - p), -got, 1e-12));
        }
        // Cauchy (1 dof): P(T > t) = 1/2 - atan(t)/pi, near 0 too (where statrs
        // rounds to 1/2).
        for x in [1e-9, 0.3, 1.0, 7.0] {
            let exact = 0.5 - math::atan2(x, 1.0) / std::f64::consts::PI;
            assert!(close(t(1.0).sf(x), exact, 1e-14), "{x}");
        }
        assert_eq!(t(3.0).sf(0.0), 0.5);
        assert_eq!(t(3.0).sf(f64::INFINITY), 0.0);
        assert_eq!(t(3.0).cdf(f64::NEG_INFINITY), 0.0);
        assert!(t(3.0).quantile(1.0).is_nan() && t(3.0).quantile(0.0).is_nan());
        assert_eq!(t(3.0).quantile(0.5), 0.0);
        // A lower quantile too small for 1 - p to hold it (scipy: -185.039...).
        assert!(close(t(9.0).quantile(1e-17), -185.0392101562915, 1e-11));
        assert!(close(t(9.0).quantile(1e-10), -30.737330949971977, 1e-11));
        assert!(StudentT::new(0.0).is_none() && StudentT::new(f64::NAN).is_none());
    }

    /// scipy.stats (1.17.1) at dof and t over the ranges the report uses: to 1e-11,
    /// relative in the tails (ln B(dof/2, 1/2) from two ln-gammas near 2,600 loses
    /// ~3e-13 at 999 dof). (statrs, which this module replaces, is off by 1e-12 at
    /// 999 dof and gives exactly 1/2 for P(T > 1e-9) at 1 dof.)
    #[test]
    fn agrees_with_scipy() {
        const SF: [(f64, f64, f64); 42] = [
            (1.0, -6.0, 0.9474315432887466),
            (1.0, -0.3, 0.5927735790777423),
            (1.0, 0.01, 0.496817007235093),
            (1.0, 1.0, 0.25000000000000006),
            (1.0, 2.2, 0.13579974878009188),
            (1.0, 8.0, 0.039583424160565546),
            (1.0, 40.0, 0.007956089912025812),
            (2.5, -6.0, 0.9923591350572385),
            (2.5, -0.3, 0.6063288142524014),
            (2.5, 0.01, 0.49638199717895415),
            (2.5, 1.0, 0.20203051363913682),
            (2.5, 2.2, 0.06645699270983456),
            (2.5, 8.0, 0.0038283220655217234),
            (2.5, 40.0, 7.09781714524669e-05),
            (4.0, -6.0, 0.9980587314765197),
            (4.0, -0.3, 0.6104392858612702),
            (4.0, 0.01, 0.49625007812294925),
            (4.0, 1.0, 0.18695048315002943),
            (4.0, 2.2, 0.046326335089817296),
            (4.0, 8.0, 0.0006619484546085836),
            (4.0, 40.0, 1.1670081613006339e-06),
            (9.0, -6.0, 0.9998987503389661),
            (9.0, -0.3, 0.6145046481292376),
            (9.0, 0.01, 0.49611972276816263),
            (9.0, 1.0, 0.1717181980689568),
            (9.0, 2.2, 0.027670286399305823),
            (9.0, 8.0, 1.1067408404700078e-05),
            (9.0, 40.0, 9.491499224669911e-12),
            (30.0, -6.0, 0.9999993028615617),
            (30.0, -0.3, 0.6168769473578236),
            (30.0, 0.01, 0.49604374628658887),
            (30.0, 1.0, 0.1626543077130151),
            (30.0, 2.2, 0.017824219998417892),
            (30.0, 8.0, 3.1329112378503795e-09),
            (30.0, 40.0, 6.863022597203209e-28),
            (999.0, -6.0, 0.9999999986218655),
            (999.0, -0.3, 0.6178802167150942),
            (999.0, 0.01, 0.4960116419642474),
            (999.0, 1.0, 0.15877633008820613),
            (999.0, 2.2, 0.014017626963336013),
            (999.0, 8.0, 1.7149991288817997e-15),
            (999.0, 40.0, 6.213210598135905e-210),
        ];
        const QUANTILE: [(f64, f64, f64); 30] = [
            (1.0, 0.6, 0.32491969623290634),
            (1.0, 0.8, 1.3763819204711738),
            (1.0, 0.95, 6.313751514675037),
            (1.0, 0.975, 12.706204736174694),
            (1.0, 0.999, 318.30883898555015),
            (2.5, 0.6, 0.2814595127485477),
            (2.5, 0.8, 1.0101638747222512),
            (2.5, 0.95, 2.5582186141359355),
            (2.5, 0.975, 3.5746548420036817),
            (2.5, 0.999, 13.82219311086596),
            (4.0, 0.6, 0.2707222947075976),
            (4.0, 0.8, 0.9409645772351816),
            (4.0, 0.95, 2.1318467863266495),
            (4.0, 0.975, 2.7764451051977934),
            (4.0, 0.999, 7.173182219782307),
            (9.0, 0.6, 0.260955336473911),
            (9.0, 0.8, 0.8834038596855346),
            (9.0, 0.95, 1.833112932656237),
            (9.0, 0.975, 2.262157162798205),
            (9.0, 0.999, 4.296805662729918),
            (30.0, 0.6, 0.2556053649519128),
            (30.0, 0.8, 0.8537672614712979),
            (30.0, 0.95, 1.697260886593957),
            (30.0, 0.975, 2.0422724563012378),
            (30.0, 0.999, 3.3851848668293045),
            (999.0, 0.6, 0.2534145833303675),
            (999.0, 0.8, 0.8419811822589467),
            (999.0, 0.95, 1.646380345427535),
            (999.0, 0.975, 1.9623414611334493),
            (999.0, 0.999, 3.098410361753312),
        ];
        const NORMAL_SF: [(f64, f64); 9] = [
            (-8.0, 0.9999999999999993),
            (-3.0, 0.9986501019683699),
            (-1.96, 0.9750021048517795),
            (-0.5, 0.6914624612740131),
            (0.0, 0.5),
            (0.7, 0.24196365222307303),
            (1.645, 0.049984905539121376),
            (2.5, 0.006209665325776132),
            (6.0, 9.865876450376946e-10),
        ];
        for (dof, t, sf) in SF {
            let ours = StudentT::new(dof).unwrap();
            assert!(
                close(ours.sf(t), sf, 1e-11),
                "sf({t}, {dof}) = {}, not {sf}",
                ours.sf(t)
            );
            assert!(close(ours.cdf(-t), sf, 1e-11), "cdf({}, {dof})", -t);
        }
        for (dof, p, q) in QUANTILE {
            let got = StudentT::new(dof).unwrap().quantile(p);
            assert!(
                close(got, q, 1e-11),
                "quantile({p}, {dof}) = {got}, not {q}"
            );
        }
        for (z, sf) in NORMAL_SF {
            assert!(close(normal_sf(z), sf, 1e-14), "normal sf({z})");
            assert!(close(normal_cdf(-z), sf, 1e-14), "normal cdf({})", -z);
        }
    }
}
