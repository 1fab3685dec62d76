//! The run's plots, as self-contained SVG (no fonts or plotting libraries needed to
//! make them; any browser shows them):
//! - `learning_curve.svg`: average return per iteration with the batch's +-1 std band,
//!   and the share of episodes that reached the goal;
//! - `switching_map.svg`: rollouts of the final policy drawn on the room, each step
//!   coloured by the basis policy that acted (the paper's stitched figure).

use std::fmt::Write;

use metapolicy_common::domains::Layout;

/// Colours of the basis policies (colour-blind-safe palette).
pub const PALETTE: [&str; 8] = [
    "#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000",
];

/// A plotting area mapping data coordinates to SVG pixels.
struct Frame {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    x: (f64, f64),
    y: (f64, f64),
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x.0) / (self.x.1 - self.x.0) * self.width
    }

    fn py(&self, y: f64) -> f64 {
        self.top + self.height - (y - self.y.0) / (self.y.1 - self.y.0) * self.height
    }

    /// Axes with ticks and labels.
    fn axes(&self, svg: &mut String, x_label: &str, y_label: &str) {
        let (l, t, w, h) = (self.left, self.top, self.width, self.height);
        let _ = write!(
            svg,
            r##"<rect x="{l}" y="{t}" width="{w}" height="{h}" fill="none" stroke="#444"/>"##
        );
        for v in ticks(self.x.0, self.x.1) {
            let x = self.px(v);
            let _ = write!(
                svg,
                r##"<line x1="{x}" y1="{}" x2="{x}" y2="{}" stroke="#444"/><text x="{x}" y="{}" text-anchor="middle" font-size="12">{}</text>"##,
                t + h,
                t + h + 5.0,
                t + h + 19.0,
                fmt(v)
            );
        }
        for v in ticks(self.y.0, self.y.1) {
            let y = self.py(v);
            let _ = write!(
                svg,
                r##"<line x1="{}" y1="{y}" x2="{l}" y2="{y}" stroke="#444"/><line x1="{l}" y1="{y}" x2="{}" y2="{y}" stroke="#eee"/><text x="{}" y="{}" text-anchor="end" font-size="12">{}</text>"##,
                l - 5.0,
                l + w,
                l - 8.0,
                y + 4.0,
                fmt(v)
            );
        }
        let _ = write!(
            svg,
            r#"<text x="{}" y="{}" text-anchor="middle" font-size="14">{}</text>"#,
            l + w / 2.0,
            t + h + 40.0,
            escape(x_label)
        );
        let _ = write!(
            svg,
            r#"<text transform="translate({},{}) rotate(-90)" text-anchor="middle" font-size="14">{}</text>"#,
            l - 52.0,
            t + h / 2.0,
            escape(y_label)
        );
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn fmt(v: f64) -> String {
    if v.abs() >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

/// About five round tick values covering [lo, hi].
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let mut v = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while v <= hi + 1e-9 * span {
        out.push(if v.abs() < 1e-12 * span { 0.0 } else { v });
        v += step;
    }
    out
}

fn document(width: f64, height: f64, title: &str, body: &str) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/><text x="{}" y="24" text-anchor="middle" font-size="16">{}</text>{body}</svg>"#,
        width / 2.0,
        escape(title)
    )
}

/// One row of progress.csv, as the learning curve needs it.
pub struct CurvePoint {
    pub iteration: f64,
    pub average_return: f64,
    pub std_return: f64,
    pub success_rate: f64,
}

/// Average return (line), +-1 std over the batch's episodes (band) and success rate.
pub fn learning_curve(title: &str, points: &[CurvePoint]) -> String {
    let mut svg = String::new();
    if points.is_empty() {
        return document(720.0, 460.0, title, "");
    }
    let lo = points
        .iter()
        .map(|p| p.average_return - p.std_return)
        .fold(f64::INFINITY, f64::min);
    let hi = points
        .iter()
        .map(|p| p.average_return + p.std_return)
        .fold(f64::NEG_INFINITY, f64::max);
    let pad = 0.05 * (hi - lo).max(1.0);
    let x_max = points.last().unwrap().iteration.max(1.0);
    let f = Frame {
        left: 80.0,
        top: 40.0,
        width: 560.0,
        height: 340.0,
        x: (0.0, x_max),
        y: (lo - pad, hi + pad),
    };
    f.axes(
        &mut svg,
        "iteration",
        "average return per episode (undiscounted)",
    );
    // The +-1 std band.
    let mut band: Vec<String> = points
        .iter()
        .map(|p| {
            format!(
                "{:.2},{:.2}",
                f.px(p.iteration),
                f.py(p.average_return + p.std_return)
            )
        })
        .collect();
    band.extend(points.iter().rev().map(|p| {
        format!(
            "{:.2},{:.2}",
            f.px(p.iteration),
            f.py(p.average_return - p.std_return)
        )
    }));
    let _ = write!(
        svg,
        r##"<polygon points="{}" fill="#0072B2" fill-opacity="0.18" stroke="none"/>"##,
        band.join(" ")
    );
    let line: Vec<String> = points
        .iter()
        .map(|p| format!("{:.2},{:.2}", f.px(p.iteration), f.py(p.average_return)))
        .collect();
    let _ = write!(
        svg,
        r##"<polyline points="{}" fill="none" stroke="#0072B2" stroke-width="2"/>"##,
        line.join(" ")
    );
    // Success rate on its own right-hand scale [0, 1].
    let s = Frame { y: (0.0, 1.0), ..f };
    let success: Vec<String> = points
        .iter()
        .map(|p| format!("{:.2},{:.2}", s.px(p.iteration), s.py(p.success_rate)))
        .collect();
    let _ = write!(
        svg,
        r##"<polyline points="{}" fill="none" stroke="#D55E00" stroke-width="1.5" stroke-dasharray="5,3"/>"##,
        success.join(" ")
    );
    let right = f.left + f.width;
    for v in [0.0, 0.25, 0.5, 0.75, 1.0] {
        let y = s.py(v);
        let _ = write!(
            svg,
            r##"<line x1="{right}" y1="{y}" x2="{}" y2="{y}" stroke="#D55E00"/><text x="{}" y="{}" font-size="12" fill="#D55E00">{}%</text>"##,
            right + 5.0,
            right + 8.0,
            y + 4.0,
            v * 100.0
        );
    }
    let _ = write!(
        svg,
        r##"<text transform="translate({},{}) rotate(90)" text-anchor="middle" font-size="14" fill="#D55E00">episodes reaching the goal (%)</text>"##,
        right + 52.0,
        f.top + f.height / 2.0
    );
    // Legend.
    let _ = write!(
        svg,
        r##"<g font-size="12"><rect x="92" y="46" width="230" height="54" fill="white" fill-opacity="0.85" stroke="#ccc"/><line x1="100" y1="56" x2="130" y2="56" stroke="#0072B2" stroke-width="2"/><text x="136" y="60">average return</text><rect x="100" y="66" width="30" height="10" fill="#0072B2" fill-opacity="0.18"/><text x="136" y="76">+-1 std over the batch's episodes</text><line x1="100" y1="88" x2="130" y2="88" stroke="#D55E00" stroke-dasharray="5,3"/><text x="136" y="92">success rate (right axis)</text></g>"##
    );
    document(720.0, 460.0, title, &svg)
}

/// One rollout for the switching map: positions before each step and who acted.
pub struct MapRollout {
    pub positions: Vec<[f64; 2]>,
    pub choices: Vec<usize>,
}

/// Rollouts on the room, each step coloured by the basis policy that acted.
pub fn switching_map(
    title: &str,
    room: &Layout,
    rollouts: &[MapRollout],
    names: &[String],
) -> String {
    let [xmin, xmax, ymin, ymax] = room.room;
    let scale = 640.0 / (xmax - xmin);
    let (w, h) = (640.0, (ymax - ymin) * scale);
    let f = Frame {
        left: 70.0,
        top: 40.0,
        width: w,
        height: h,
        x: (xmin, xmax),
        y: (ymin, ymax),
    };
    let mut svg = String::new();
    f.axes(&mut svg, "x (m)", "y (m)");
    if let Some(r) = room.region_radius {
        let _ = write!(
            svg,
            r##"<circle cx="{}" cy="{}" r="{}" fill="#999" fill-opacity="0.15" stroke="#999" stroke-dasharray="4,3"/>"##,
            f.px(room.goal[0]),
            f.py(room.goal[1]),
            r * scale
        );
    }
    if let Some([bx0, bx1, by0, by1]) = room.barrier {
        let _ = write!(
            svg,
            r##"<rect x="{}" y="{}" width="{}" height="{}" fill="#555"/>"##,
            f.px(bx0),
            f.py(by1),
            (bx1 - bx0) * scale,
            (by1 - by0) * scale
        );
    }
    for r in rollouts {
        for (k, pair) in r.positions.windows(2).enumerate() {
            let colour = PALETTE[r.choices[k] % PALETTE.len()];
            let _ = write!(
                svg,
                r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="1.4" stroke-opacity="0.7"/>"#,
                f.px(pair[0][0]),
                f.py(pair[0][1]),
                f.px(pair[1][0]),
                f.py(pair[1][1])
            );
        }
    }
    let _ = write!(
        svg,
        r##"<circle cx="{}" cy="{}" r="{}" fill="none" stroke="#000" stroke-width="2"/>"##,
        f.px(room.goal[0]),
        f.py(room.goal[1]),
        (room.goal_radius * scale).max(3.0)
    );
    let legend_y = f.top + h + 60.0;
    for (i, name) in names.iter().enumerate() {
        let x = 80.0 + 180.0 * i as f64;
        let _ = write!(
            svg,
            r#"<line x1="{x}" y1="{legend_y}" x2="{}" y2="{legend_y}" stroke="{}" stroke-width="3"/><text x="{}" y="{}" font-size="12">{}</text>"#,
            x + 24.0,
            PALETTE[i % PALETTE.len()],
            x + 30.0,
            legend_y + 4.0,
            escape(name)
        );
    }
    let note = if room.region_radius.is_some() {
        "shaded: slip region (D1); circle: goal"
    } else {
        "circle: goal"
    };
    let _ = write!(
        svg,
        r##"<text x="80" y="{}" font-size="12" fill="#555">{note}; each step coloured by the basis policy that acted</text>"##,
        legend_y + 24.0
    );
    document(w + 110.0, h + 130.0, title, &svg)
}

/// One method's curve across seeds: the mean per iteration and the seeds' range.
pub struct SeedCurve {
    pub label: String,
    /// x (iteration), mean, lowest seed, highest seed.
    pub points: Vec<[f64; 4]>,
}

/// A method that does not learn: a horizontal line at its mean.
pub struct Level {
    pub label: String,
    pub value: f64,
}

/// Several methods' learning curves on shared axes: mean over seeds (line) and the
/// range over seeds (band), with fixed baselines as dashed horizontal lines.
pub fn comparison_curves(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[SeedCurve],
    levels: &[Level],
) -> String {
    let mut svg = String::new();
    let ys = curves
        .iter()
        .flat_map(|c| c.points.iter().flat_map(|p| [p[2], p[3]]))
        .chain(levels.iter().map(|l| l.value))
        .filter(|v| v.is_finite());
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return document(760.0, 480.0, title, "");
    }
    let pad = 0.05 * (hi - lo).max(1.0);
    let x_max = curves
        .iter()
        .filter_map(|c| c.points.last().map(|p| p[0]))
        .fold(1.0, f64::max);
    let f = Frame {
        left: 80.0,
        top: 40.0,
        width: 600.0,
        height: 340.0,
        x: (0.0, x_max),
        y: (lo - pad, hi + pad),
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
        r##"<g font-size="12"><rect x="{lx}" y="{}" width="330" height="{}" fill="white" fill-opacity="0.9" stroke="#ccc"/>"##,
        ly - 4.0,
        18.0 * entries as f64 + 8.0
    );
    for (i, c) in curves.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let y = ly + 18.0 * i as f64 + 8.0;
        let _ = write!(
            svg,
            r##"<rect x="{}" y="{}" width="26" height="10" fill="{colour}" fill-opacity="0.15"/><line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{colour}" stroke-width="2"/><text x="{}" y="{}">{} (mean, seeds' range)</text>"##,
            lx + 6.0,
            y - 5.0,
            lx + 6.0,
            lx + 32.0,
            lx + 38.0,
            y + 4.0,
            escape(&c.label)
        );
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 100.0), vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]);
        let t = ticks(-15.0, 100.0);
        assert!(t.first().unwrap() >= &-15.0 && t.last().unwrap() <= &100.0 && t.len() >= 4);
    }

    #[test]
    fn plots_are_well_formed_svg() {
        let points: Vec<CurvePoint> = (0..10)
            .map(|i| CurvePoint {
                iteration: i as f64,
                average_return: i as f64,
                std_return: 1.0,
                success_rate: 0.1 * i as f64,
            })
            .collect();
        let svg = learning_curve("t <1>", &points);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>") && svg.contains("t &lt;1&gt;"));
        let room = Layout {
            room: [-3.5, 3.5, -2.0, 2.0],
            goal: [1.5, 0.0],
            goal_radius: 0.2,
            region_radius: Some(1.0),
            barrier: None,
        };
        let r = MapRollout {
            positions: vec![[0.0, 0.0], [0.1, 0.0], [0.2, 0.1]],
            choices: vec![0, 1],
        };
        let svg = switching_map("map", &room, &[r], &["a".into(), "b".into()]);
        assert!(svg.matches("<line").count() >= 2);
        assert!(svg.contains("#E69F00"));
    }
}
