//! Figures as self-contained SVG (no fonts or plotting libraries needed to make
//! them; any browser shows them), each also rendered to PNG ([`png`]) for documents
//! and viewers that take no SVG:
//! - [`learning_curve`]: a run's average return per iteration with the batch's +-1
//!   std band, and the share of episodes that reached the goal;
//! - [`switching_map`]: rollouts of a meta-policy drawn on the room, each step
//!   coloured by the basis policy that acted (the paper's stitched figure);
//! - [`comparison`]: several methods' curves over seeds (the report's figures,
//!   sweeps included).
//!
//! This file holds what they share: the frame, ticks, escaping, the document.

mod comparison;
mod learning_curve;
pub mod png;
mod switching_map;

use std::fmt::Write;

use metapolicy_common::math;

pub use comparison::{Level, SeedCurve, comparison_curves, sweep_curves};
pub use learning_curve::{CurvePoint, learning_curve};
pub use switching_map::{MapRollout, switching_map};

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
    /// Ticks on x at these values instead of round ones (a sweep's counts).
    x_ticks: Option<Vec<f64>>,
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
        let x_ticks = self
            .x_ticks
            .clone()
            .unwrap_or_else(|| ticks(self.x.0, self.x.1));
        for v in x_ticks {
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
    let mag = math::pow(10.0, math::log10(raw).floor());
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

#[cfg(test)]
mod tests {
    use super::*;
    use metapolicy_common::domains::Layout;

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
        // One stretch per basis policy: a polyline each.
        assert_eq!(svg.matches("<polyline").count(), 2);
        // A stretch that does not move draws nothing (no zero-length stroke).
        let still = MapRollout {
            positions: vec![[0.0, 0.0], [0.5, 0.0], [0.5, 0.0], [0.5, 0.0]],
            choices: vec![0, 1, 1],
        };
        let svg = switching_map("map", &room, &[still], &["a".into(), "b".into()]);
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert!(svg.contains("#E69F00"));
    }

    /// 100 rollouts of 20,000 steps that switch at every step (a valid horizon of
    /// 10^7 makes such) still render, in a few seconds: a map of 2,000,000 polylines
    /// once failed with "nodes limit reached".
    #[test]
    fn a_map_of_very_long_rollouts_still_renders() {
        let room = Layout {
            room: [-3.5, 3.5, -2.0, 2.0],
            goal: [1.5, 0.0],
            goal_radius: 0.2,
            region_radius: None,
            barrier: None,
        };
        let steps = 20_000;
        let started = std::time::Instant::now();
        let rollouts: Vec<MapRollout> = (0..100)
            .map(|r| MapRollout {
                positions: (0..=steps)
                    .map(|i| {
                        let a = (i + r) as f64 * 0.37;
                        [3.0 * math::sin(a), 1.8 * math::cos(a)]
                    })
                    .collect(),
                choices: (0..steps).map(|i| i % 2).collect(),
            })
            .collect();
        let svg = switching_map("long", &room, &rollouts, &["a".into(), "b".into()]);
        assert!(svg.matches("<polyline").count() <= super::switching_map::MAX_STEPS_DRAWN);
        super::png::render(&svg).expect("the map renders");
        eprintln!("drawn and rendered in {:?}", started.elapsed());
    }
}
