//! A run's learning curve: average return per iteration (line), +-1 std over the
//! batch's episodes (band) and the success rate on its own right-hand axis.

use std::fmt::Write;

use super::{Frame, document};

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
        x_ticks: None,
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
    let s = Frame {
        y: (0.0, 1.0),
        x_ticks: None,
        ..f
    };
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
    // Legend: one row below the plot, clear of the band and the curves.
    let y = f.top + f.height + 62.0;
    let _ = write!(
        svg,
        r##"<g font-size="12"><line x1="80" y1="{y}" x2="110" y2="{y}" stroke="#0072B2" stroke-width="2"/><text x="116" y="{}">average return</text><rect x="225" y="{}" width="30" height="10" fill="#0072B2" fill-opacity="0.18"/><text x="261" y="{}">+-1 std over the batch's episodes</text><line x1="470" y1="{y}" x2="500" y2="{y}" stroke="#D55E00" stroke-dasharray="5,3"/><text x="506" y="{}">success rate (right axis)</text></g>"##,
        y + 4.0,
        y - 5.0,
        y + 4.0,
        y + 4.0
    );
    document(720.0, y + 20.0, title, &svg)
}
