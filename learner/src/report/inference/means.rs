//! Tests on means over seeds: the paired t test (the seeds' differences), Welch's t
//! test (two samples that are not pairs), and non-inferiority and equivalence
//! within a margin as one or two one-sided tests. Each gives its two-sided 95% t
//! interval of the effect.

use super::distributions::{StudentT, t_quantile};
use super::{Side, TestName, TestResult};

/// Mean and sample variance (n - 1) of `xs`.
fn mean_var(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var)
}

/// P(T > t) and P(T < t) for Student's t with `dof` degrees of freedom; a zero
/// standard error gives t = +-inf (or 0 when the effect is exactly the null).
fn tails(t: f64, dof: f64) -> (f64, f64) {
    if t == f64::INFINITY {
        return (0.0, 1.0);
    }
    if t == f64::NEG_INFINITY {
        return (1.0, 0.0);
    }
    match StudentT::new(dof) {
        Some(dist) if t.is_finite() => (dist.sf(t), dist.cdf(t)),
        _ => (f64::NAN, f64::NAN),
    }
}

/// The 0.975 quantile of Student's t.
fn t_975(dof: f64) -> f64 {
    t_quantile(0.975, dof)
}

/// A t test of `estimate` (standard error `se`, `dof` degrees of freedom) against
/// `null` on `side`.
fn t_test(
    test: TestName,
    side: Side,
    n: usize,
    (estimate, se, dof): (f64, f64, f64),
    null: f64,
) -> TestResult {
    let t = if se > 0.0 {
        (estimate - null) / se
    } else if estimate > null {
        f64::INFINITY
    } else if estimate < null {
        f64::NEG_INFINITY
    } else {
        0.0
    };
    let (above, below) = if se == 0.0 && estimate == null {
        (1.0, 1.0)
    } else {
        tails(t, dof)
    };
    let (p_value, p_opposite) = side.p_values(above, below);
    let half = t_975(dof) * se;
    TestResult {
        test,
        side,
        n,
        estimate,
        interval: (estimate - half, estimate + half),
        statistic: t,
        p_value,
        p_opposite,
    }
}

/// A test with too few values to compute: every figure NaN.
fn too_few(test: TestName, side: Side, n: usize, estimate: f64) -> TestResult {
    TestResult {
        test,
        side,
        n,
        estimate,
        interval: (f64::NAN, f64::NAN),
        statistic: f64::NAN,
        p_value: f64::NAN,
        p_opposite: f64::NAN,
    }
}

/// The one-sample t test of the mean of `values` (one per seed) against `bound`.
pub fn one_sample_t(values: &[f64], bound: f64, side: Side) -> TestResult {
    paired(TestName::OneSampleT, values, bound, side)
}

/// The least-squares slope of `y` on `x` against 0 (t with n - 2 degrees of
/// freedom): a trend over a sweep's runs.
pub fn slope_t(x: &[f64], y: &[f64], side: Side) -> TestResult {
    let test = TestName::SlopeT;
    let n = x.len().min(y.len());
    if n < 3 {
        return too_few(test, side, n, f64::NAN);
    }
    let nf = n as f64;
    let mx = x[..n].iter().sum::<f64>() / nf;
    let my = y[..n].iter().sum::<f64>() / nf;
    let sxx: f64 = x[..n].iter().map(|v| (v - mx).powi(2)).sum();
    if sxx == 0.0 {
        return too_few(test, side, n, f64::NAN);
    }
    let slope = x
        .iter()
        .zip(y)
        .map(|(a, b)| (a - mx) * (b - my))
        .sum::<f64>()
        / sxx;
    let sse: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (b - my - slope * (a - mx)).powi(2))
        .sum();
    let se = (sse / (nf - 2.0) / sxx).sqrt();
    t_test(test, side, n, (slope, se, nf - 2.0), 0.0)
}

/// The paired t test of the differences `d` (one per seed) against `null`.
pub fn paired_t(d: &[f64], null: f64, side: Side) -> TestResult {
    paired(TestName::PairedT, d, null, side)
}

fn paired(test: TestName, d: &[f64], null: f64, side: Side) -> TestResult {
    let n = d.len();
    if n < 2 {
        return too_few(test, side, n, d.first().copied().unwrap_or(f64::NAN));
    }
    let (mean, var) = mean_var(d);
    let se = (var / n as f64).sqrt();
    t_test(test, side, n, (mean, se, (n - 1) as f64), null)
}

/// The estimate, standard error and Welch-Satterthwaite degrees of freedom of
/// mean(a) - mean(b); `None` with fewer than two values in either.
fn welch_parts(a: &[f64], b: &[f64]) -> Option<(f64, f64, f64)> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let ((ma, va), (mb, vb)) = (mean_var(a), mean_var(b));
    let (qa, qb) = (va / a.len() as f64, vb / b.len() as f64);
    let se = (qa + qb).sqrt();
    let dof = if se > 0.0 {
        (qa + qb).powi(2) / (qa * qa / (a.len() - 1) as f64 + qb * qb / (b.len() - 1) as f64)
    } else {
        (a.len() + b.len() - 2) as f64
    };
    Some((ma - mb, se, dof))
}

/// Welch's t test of mean(a) - mean(b) against `null`, for samples that are not
/// pairs (different seeds, basis sets or episodes).
pub fn welch(a: &[f64], b: &[f64], null: f64, side: Side) -> TestResult {
    match welch_parts(a, b) {
        Some(parts) => t_test(TestName::Welch, side, a.len().min(b.len()), parts, null),
        None => too_few(TestName::Welch, side, a.len().min(b.len()), f64::NAN),
    }
}

/// Non-inferiority of paired differences `d` = a - b (higher is better): a is no
/// worse than b by `margin` or more. H0: mean(d) <= -margin, one-sided.
pub fn paired_non_inferior(d: &[f64], margin: f64) -> TestResult {
    paired(TestName::PairedNonInferiority, d, -margin, Side::Greater)
}

/// Non-inferiority for samples that are not pairs (Welch).
pub fn welch_non_inferior(a: &[f64], b: &[f64], margin: f64) -> TestResult {
    let test = TestName::WelchNonInferiority;
    match welch_parts(a, b) {
        Some(parts) => t_test(test, Side::Greater, a.len().min(b.len()), parts, -margin),
        None => too_few(test, Side::Greater, a.len().min(b.len()), f64::NAN),
    }
}

/// Equivalence of paired differences within `margin` (two one-sided tests):
/// holds when both mean(d) > -margin and mean(d) < +margin reject, so its p-value is
/// the larger of the two; does not hold when the mean lies beyond either margin
/// (the smaller of the two opposite tests' p-values, doubled for looking both ways).
pub fn paired_equivalent(d: &[f64], margin: f64) -> TestResult {
    let test = TestName::PairedEquivalence;
    let lower = paired(test, d, -margin, Side::Greater);
    let upper = paired(test, d, margin, Side::Less);
    TestResult {
        statistic: if lower.p_value >= upper.p_value {
            lower.statistic
        } else {
            upper.statistic
        },
        p_value: lower.p_value.max(upper.p_value),
        p_opposite: (2.0 * lower.p_opposite.min(upper.p_opposite)).min(1.0),
        // Two one-sided tests at alpha decide as the 90% interval inside the
        // margins does: that interval is the one shown.
        interval: ninety_percent(&lower, d.len()),
        // One-sided as a claim: "inside the margin" (its opposite, "outside").
        ..lower
    }
}

/// The 90% t interval of a one-sample result's estimate, from its 95% one.
fn ninety_percent(r: &TestResult, n: usize) -> (f64, f64) {
    if n < 2 {
        return r.interval;
    }
    let dof = (n - 1) as f64;
    let se = (r.interval.1 - r.interval.0) / 2.0 / t_975(dof);
    let t_95 = t_quantile(0.95, dof);
    (r.estimate - t_95 * se, r.estimate + t_95 * se)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slope_by_hand() {
        // (0, 1), (1, 1), (2, 5), (3, 5): sxx 5, sxy 8, slope 1.6; residuals 0.4,
        // -1.2, 1.2, -0.4: sse 3.2 over 2 dof, se = sqrt(1.6 / 5), t = 2.828.
        let r = slope_t(&[0.0, 1.0, 2.0, 3.0], &[1.0, 1.0, 5.0, 5.0], Side::Greater);
        assert!((r.estimate - 1.6).abs() < 1e-12);
        assert!((r.statistic - 1.6 / (1.6f64 / 5.0).sqrt()).abs() < 1e-9);
        // t(2): P(T > t) = (1 - t / sqrt(t^2 + 2)) / 2 = (1 - sqrt(0.8)) / 2.
        let want = (1.0 - 0.8f64.sqrt()) / 2.0;
        assert!((r.p_value - want).abs() < 1e-9, "{}", r.p_value);
        assert_eq!(
            slope_t(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0], Side::Greater).n,
            3
        );
    }
    use crate::report::inference::Decision;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    /// d = 1, 2, 3, 4, 5: mean 3, sd sqrt(2.5), se 0.70711, t = 4.24264 on 4 dof;
    /// P(T4 > 4.24264) = 0.0066178 (scipy's `t.sf`).
    #[test]
    fn paired_t_by_hand() {
        let r = paired_t(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.0, Side::Greater);
        close(r.estimate, 3.0, 1e-12);
        close(r.statistic, 3.0 / (2.5f64 / 5.0).sqrt(), 1e-12);
        close(r.p_value, 0.006_617_8, 1e-7);
        close(r.p_opposite, 1.0 - 0.006_617_8, 1e-7);
        // 3 +- 2.776445 x 0.707107
        close(r.interval.0, 3.0 - 2.776_445 * (0.5f64).sqrt(), 1e-5);
        assert_eq!(r.decision(), Decision::Holds);
        let two = paired_t(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.0, Side::TwoSided);
        close(two.p_value, 0.013_235_6, 1e-7);
        let less = paired_t(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.0, Side::Less);
        assert_eq!(less.decision(), Decision::DoesNotHold);
    }

    /// a = 1..5 (var 2.5), b = 2, 4, 6, 8, 10, 12 (var 14): diff -4, se
    /// sqrt(0.5 + 2.3333) = 1.68325, t = -2.37635, Welch dof
    /// 2.8333^2 / (0.25/4 + 5.4444/5) = 6.97226; P(T < t) = 0.024642 (scipy's
    /// `ttest_ind(equal_var=False)`).
    #[test]
    fn welch_by_hand() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        let b = [2.0, 4.0, 6.0, 8.0, 10.0, 12.0];
        let r = welch(&a, &b, 0.0, Side::Less);
        close(r.estimate, -4.0, 1e-12);
        close(r.statistic, -4.0 / (0.5f64 + 14.0 / 6.0).sqrt(), 1e-12);
        let q: (f64, f64) = (0.5, 14.0 / 6.0);
        let dof = (q.0 + q.1).powi(2) / (q.0 * q.0 / 4.0 + q.1 * q.1 / 5.0);
        close(dof, 6.972_256, 1e-6);
        close(r.p_value, 0.024_642_2, 1e-7);
        assert_eq!(r.decision(), Decision::Holds);
    }

    /// The same differences on each side of a margin: mean 1, se 0.5 (d = 0, 0.5,
    /// 1, 1.5, 2 has sd 0.79057, se 0.35355).
    #[test]
    fn non_inferiority_and_equivalence_on_each_side_of_the_margin() {
        let d = [-1.0, -0.5, 0.0, 0.5, 1.0].map(|x| x + 1.0);
        // A worse by at most 0.2? mean(d) = 1 > -0.2 by far: holds.
        assert_eq!(paired_non_inferior(&d, 0.2).decision(), Decision::Holds);
        let shifted = d.map(|x| x - 3.0);
        // mean -2, well below -0.2: does not hold.
        assert_eq!(
            paired_non_inferior(&shifted, 0.2).decision(),
            Decision::DoesNotHold
        );
        // Equivalent within 2.5: t = (1 + 2.5) / 0.35355 and (1 - 2.5) / 0.35355, both
        // beyond t_{0.95, 4}: holds; within 0.5, the mean 1 lies past the margin:
        // (1 - 0.5) / 0.35355 = 1.414 on the upper test, p = 0.885, so it holds not,
        // and the opposite test (mean > 0.5) has p 0.115, doubled 0.23: inconclusive.
        let wide = paired_equivalent(&d, 2.5);
        assert_eq!(wide.decision(), Decision::Holds);
        // Its interval is the 90% one: 1 +- t_{0.95, 4} x 0.35355 = 1 +- 0.7538.
        close(wide.interval.0, 1.0 - 2.131_847 * 0.353_553, 1e-5);
        close(wide.interval.1, 1.0 + 2.131_847 * 0.353_553, 1e-5);
        let narrow = paired_equivalent(&d, 0.5);
        assert_eq!(narrow.decision(), Decision::Inconclusive);
        close(narrow.p_opposite, 2.0 * 0.115_1, 2e-3);
        // Within 0.1 of a mean of 3 with se 0.354: the mean is clearly outside.
        let far = paired_equivalent(&d.map(|x| x + 2.0), 0.1);
        assert_eq!(far.decision(), Decision::DoesNotHold);
    }

    #[test]
    fn degenerate_samples_give_infinite_t_or_no_test() {
        let r = paired_t(&[2.0, 2.0, 2.0], 0.0, Side::Greater);
        assert_eq!(r.statistic, f64::INFINITY);
        assert_eq!(r.p_value, 0.0);
        let same = paired_t(&[0.0, 0.0, 0.0], 0.0, Side::Greater);
        assert_eq!(same.decision(), Decision::Inconclusive);
        assert!(paired_t(&[1.0], 0.0, Side::Greater).p_value.is_nan());
        assert_eq!(
            welch(&[1.0], &[2.0, 3.0], 0.0, Side::Greater).decision(),
            Decision::Inconclusive
        );
    }
}
