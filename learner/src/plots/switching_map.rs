//! The switching map: rollouts on the room, each step coloured by the basis policy
//! that acted.

use std::fmt::Write;

use metapolicy_common::domains::Layout;

use super::{Frame, PALETTE, document, escape};

/// One rollout for the switching map: positions before each step and who acted.
pub struct MapRollout {
    pub positions: Vec<[f64; 2]>,
    pub choices: Vec<usize>,
}

/// The steps drawn of all rollouts together, at most: a horizon of up to 10^7
/// steps is valid, and a drawing of a million elements is one the renderer refuses
/// (usvg's limit); 100,000 render in ~3 s here. The built-in domains' maps (100
/// rollouts of at most 500 steps, but RC car's) are whole.
pub const MAX_STEPS_DRAWN: usize = 100_000;

/// Rollouts on the room, each step coloured by the basis policy that acted (the
/// first steps of each, within [`MAX_STEPS_DRAWN`] shared equally).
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
        x_ticks: None,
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
    // One polyline per stretch of steps by the same basis policy, not one line per
    // step: the same picture in 50-65% of the bytes (measured on Car-SD and Hybrid
    // maps; a policy that switches every step saves least), quicker to render. The
    // PNG beside it is the one to commit or share.
    let share = MAX_STEPS_DRAWN / rollouts.len().max(1);
    for r in rollouts {
        let steps = r
            .choices
            .len()
            .min(r.positions.len().saturating_sub(1))
            .min(share);
        let mut k = 0;
        while k < steps {
            let choice = r.choices[k];
            let mut end = k + 1;
            while end < steps && r.choices[end] == choice {
                end += 1;
            }
            let mut points: Vec<String> = r.positions[k..=end]
                .iter()
                .map(|p| format!("{:.1},{:.1}", f.px(p[0]), f.py(p[1])))
                .collect();
            points.dedup();
            k = end;
            // A stretch that does not move on the drawing has no line to draw (and
            // a renderer cannot stroke it).
            if points.len() < 2 {
                continue;
            }
            let _ = write!(
                svg,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="1.4" stroke-opacity="0.7" stroke-linejoin="round"/>"#,
                points.join(" "),
                PALETTE[choice % PALETTE.len()]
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
