//! Several methods' curves on shared axes, over seeds: the report's figures.

use std::fmt::Write;

use super::{Frame, PALETTE, document, escape, fmt};

/// One method's curve across seeds: the mean per iteration and a band around it
/// (the 95% interval of the mean for learning curves).
pub struct SeedCurve {
    pub label: String,
    /// x (iteration), centre (the mean), band low, band high.
    pub points: Vec<[f64; 4]>,
    /// The final policies' evaluation return: mean and its interval (low, high),
    /// drawn as a marker right of the last iteration, apart from the training
    /// batches' curve.
    pub final_evaluation: Option<[f64; 3]>,
}

/// A method that does not learn: a horizontal line at its mean.
pub struct Level {
    pub label: String,
    pub value: f64,
}

/// Most points a curve may have for each to get a marker.
const MARKED_UP_TO: usize = 30;
/// Most distinct x values that get a tick each when they are all whole numbers.
const COUNT_TICKS_UP_TO: usize = 12;

/// Several methods' curves on shared axes: mean over seeds (line) and the 95% CI of
/// the mean (band), with fixed baselines as dashed horizontal lines; the legend is
/// below the plot, clear of the data. A curve of few points gets a marker on each,
/// so a single point still shows.
pub fn comparison_curves(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[SeedCurve],
    levels: &[Level],
) -> String {
    figure(title, x_label, y_label, curves, levels, false)
}

/// [`comparison_curves`] over a sweep of counts (distractors, controllers): when the
/// x values are few whole numbers, x has a tick at each and none between.
pub fn sweep_curves(title: &str, x_label: &str, y_label: &str, curves: &[SeedCurve]) -> String {
    figure(title, x_label, y_label, curves, &[], true)
}

fn figure(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[SeedCurve],
    levels: &[Level],
    sweep: bool,
) -> String {
    let mut svg = String::new();
    let ys = curves
        .iter()
        .flat_map(|c| c.points.iter().flat_map(|p| [p[2], p[3]]))
        .chain(
            curves
                .iter()
                .filter_map(|c| c.final_evaluation)
                .flat_map(|e| [e[1], e[2]]),
        )
        .chain(levels.iter().map(|l| l.value))
        .filter(|v| v.is_finite());
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return document(760.0, 480.0, title, "");
    }
    let pad = 0.05 * (hi - lo).max(1.0);
    let counts = if sweep { count_ticks(curves) } else { None };
    let x = match &counts {
        Some(xs) => {
            let (a, b) = (xs[0], xs[xs.len() - 1]);
            let margin = (0.06 * (b - a)).max(0.5);
            (a - margin, b + margin)
        }
        None => {
            let x_max = curves
                .iter()
                .filter_map(|c| c.points.last().map(|p| p[0]))
                .fold(1.0, f64::max);
            // Room right of the last iteration for the final evaluations.
            let room = if curves.iter().any(|c| c.final_evaluation.is_some()) {
                1.06
            } else {
                1.0
            };
            (0.0, x_max * room)
        }
    };
    let f = Frame {
        left: 80.0,
        top: 40.0,
        width: 600.0,
        height: 340.0,
        x,
        y: (lo - pad, hi + pad),
        x_ticks: counts,
    };
    f.axes(&mut svg, x_label, y_label);
    for (i, c) in curves.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let mut band: Vec<String> = c
            .points
            .iter()
            .map(|p| format!("{:.2},{:.2}", f.px(p[0]), f.py(p[3])))
            .collect();
        band.extend(
            c.points
                .iter()
                .rev()
                .map(|p| format!("{:.2},{:.2}", f.px(p[0]), f.py(p[2]))),
        );
        let line: Vec<String> = c
            .points
            .iter()
            .map(|p| format!("{:.2},{:.2}", f.px(p[0]), f.py(p[1])))
            .collect();
        let _ = write!(
            svg,
            r##"<polygon points="{}" fill="{colour}" fill-opacity="0.15" stroke="none"/><polyline points="{}" fill="none" stroke="{colour}" stroke-width="2"/>"##,
            band.join(" "),
            line.join(" ")
        );
        if c.points.len() <= MARKED_UP_TO {
            for p in &c.points {
                let _ = write!(svg, "{}", marker(f.px(p[0]), f.py(p[1]), colour));
            }
        }
        if let Some([mean, lo, hi]) = c.final_evaluation.filter(|e| e[0].is_finite()) {
            // Side by side, one step apart per curve, right of the last iteration.
            let x = f.px(f.x.1) - 8.0 - 7.0 * (curves.len() - 1 - i) as f64;
            let (lo, hi) = (
                if lo.is_finite() { lo } else { mean },
                if hi.is_finite() { hi } else { mean },
            );
            let (y, y_lo, y_hi) = (f.py(mean), f.py(lo), f.py(hi));
            let _ = write!(
                svg,
                r##"<line x1="{x:.2}" y1="{y_lo:.2}" x2="{x:.2}" y2="{y_hi:.2}" stroke="{colour}" stroke-width="1.5"/><path d="M {x:.2} {:.2} L {:.2} {y:.2} L {x:.2} {:.2} L {:.2} {y:.2} Z" fill="{colour}" stroke="white" stroke-width="1"/>"##,
                y - 5.0,
                x + 4.0,
                y + 5.0,
                x - 4.0
            );
        }
    }
    for (i, l) in levels.iter().enumerate() {
        let colour = PALETTE[(curves.len() + i) % PALETTE.len()];
        let y = f.py(l.value);
        let _ = write!(
            svg,
            r##"<line x1="{}" y1="{y:.2}" x2="{}" y2="{y:.2}" stroke="{colour}" stroke-width="1.5" stroke-dasharray="6,4"/>"##,
            f.left,
            f.left + f.width
        );
    }
    // Legend below the plot, clear of the curves.
    let entries = curves.len() + levels.len();
    let (lx, ly) = (f.left, f.top + f.height + 58.0);
    let _ = write!(
        svg,
        r##"<g font-size="12"><rect x="{lx}" y="{}" width="460" height="{}" fill="white" fill-opacity="0.9" stroke="#ccc"/>"##,
        ly - 4.0,
        18.0 * entries as f64 + 8.0
    );
    for (i, c) in curves.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let y = ly + 18.0 * i as f64 + 8.0;
        // A curve without a band (a profile, one seed) says nothing of one.
        let banded = c.points.iter().any(|p| p[2] != p[1] || p[3] != p[1]);
        let what = match (banded, c.final_evaluation.is_some()) {
            (true, true) => " (mean, 95% CI over seeds; ◆ final evaluation)",
            (true, false) => " (mean, 95% CI of the mean over seeds)",
            (false, true) => " (◆ final evaluation)",
            (false, false) => "",
        };
        let _ = write!(
            svg,
            r##"<rect x="{}" y="{}" width="26" height="10" fill="{colour}" fill-opacity="0.15"/><line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{colour}" stroke-width="2"/><text x="{}" y="{}">{}{what}</text>"##,
            lx + 6.0,
            y - 5.0,
            lx + 6.0,
            lx + 32.0,
            lx + 38.0,
            y + 4.0,
            escape(&c.label)
        );
        if !c.points.is_empty() && c.points.len() <= MARKED_UP_TO {
            let _ = write!(svg, "{}", marker(lx + 19.0, y, colour));
        }
    }
    for (i, l) in levels.iter().enumerate() {
        let colour = PALETTE[(curves.len() + i) % PALETTE.len()];
        let y = ly + 18.0 * (curves.len() + i) as f64 + 8.0;
        let _ = write!(
            svg,
            r##"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{colour}" stroke-width="1.5" stroke-dasharray="6,4"/><text x="{}" y="{}">{} ({})</text>"##,
            lx + 6.0,
            lx + 32.0,
            lx + 38.0,
            y + 4.0,
            escape(&l.label),
            fmt(l.value)
        );
    }
    svg.push_str("</g>");
    document(760.0, ly + 18.0 * entries as f64 + 16.0, title, &svg)
}

/// A point's marker: a filled circle with a white rim, visible over bands and lines.
fn marker(x: f64, y: f64, colour: &str) -> String {
    format!(
        r##"<circle cx="{x:.2}" cy="{y:.2}" r="3.5" fill="{colour}" stroke="white" stroke-width="1"/>"##
    )
}

/// The curves' x values, sorted, when they are few whole numbers (counts).
fn count_ticks(curves: &[SeedCurve]) -> Option<Vec<f64>> {
    let mut xs: Vec<f64> = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p[0]))
        .collect();
    if xs.is_empty() || xs.iter().any(|x| !x.is_finite() || x.fract() != 0.0) {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    (xs.len() <= COUNT_TICKS_UP_TO).then_some(xs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(xs: &[f64]) -> SeedCurve {
        SeedCurve {
            final_evaluation: None,
            label: "iterations to reach 50".into(),
            points: xs
                .iter()
                .map(|&x| [x, 10.0 * x, 9.0 * x, 11.0 * x])
                .collect(),
        }
    }

    #[test]
    fn a_sweep_over_counts_has_a_tick_at_each_count_and_a_marker_at_each_point() {
        let svg = sweep_curves(
            "controllers",
            "controllers",
            "iterations",
            &[sweep(&[4.0, 8.0, 12.0, 16.0])],
        );
        for tick in ["4", "8", "12", "16"] {
            assert!(svg.contains(&format!(">{tick}</text>")), "no tick {tick}");
        }
        // No tick between the counts (a round-number axis would have 5, 10, 15).
        assert!(!svg.contains(">10</text>") && !svg.contains(">5</text>"));
        // 4 points and the legend's sample.
        assert_eq!(svg.matches("<circle").count(), 5);
    }

    #[test]
    fn a_single_point_still_shows_and_learning_curves_keep_round_ticks() {
        let one = sweep_curves("one", "distractors", "it", &[sweep(&[3.0])]);
        assert_eq!(one.matches("<circle").count(), 2);
        // A short learning curve (whole-number iterations) keeps its round ticks.
        let short: Vec<f64> = (0..10).map(f64::from).collect();
        let curve = comparison_curves("short", "iteration", "return", &[sweep(&short)], &[]);
        assert!(curve.contains(">0</text>") && !curve.contains(">1</text>"));
        let long: Vec<f64> = (0..200).map(f64::from).collect();
        let curve = comparison_curves("long", "iteration", "return", &[sweep(&long)], &[]);
        assert_eq!(curve.matches("<circle").count(), 0);
        assert!(curve.contains(">100</text>"));
    }
}
