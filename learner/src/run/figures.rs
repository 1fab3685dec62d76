//! A run's figures: `learning_curve.svg` from progress.csv, and switching maps (the
//! active basis policy along rollouts of a meta-policy) at the end and at the
//! iterations `train.map_at` names; each also as PNG beside it.

use std::path::Path;

use metapolicy_common::config::{ExperimentConfig, PolicyKind};
use metapolicy_common::domains::Layout;
use metapolicy_common::rollout::Trajectory;

use super::progress::ProgressFile;
use crate::error::Result;
use crate::plots::png::write_svg_and_png;
use crate::plots::{CurvePoint, MapRollout, learning_curve, switching_map};

/// Writes learning_curve.svg and, for a meta-policy, switching_map.svg.
pub fn write_final(
    cfg: &ExperimentConfig,
    dir: &Path,
    title: &str,
    map: &[Trajectory],
    basis_names: &[String],
) -> Result<()> {
    let points: Vec<CurvePoint> = ProgressFile::in_dir(dir)
        .read()?
        .iter()
        .map(|r| CurvePoint {
            iteration: r.iteration as f64,
            average_return: r.average_return,
            std_return: r.std_return,
            success_rate: r.success_rate,
        })
        .collect();
    write_svg_and_png(
        &dir.join("learning_curve.svg"),
        &learning_curve(&format!("{title}: learning curve"), &points),
    )?;
    if cfg.train.policy == PolicyKind::Meta && !map.is_empty() {
        let svg = switching_map_svg(
            cfg,
            &format!(
                "{title}: active basis policy along {} rollouts of the final policy",
                map.len()
            ),
            map,
            basis_names,
        );
        write_svg_and_png(&dir.join("switching_map.svg"), &svg)?;
    }
    Ok(())
}

/// Writes `switching_map_it<iteration>.svg` (the paper's stitched figure).
pub fn write_snapshot(
    cfg: &ExperimentConfig,
    dir: &Path,
    title: &str,
    iteration: usize,
    map: &[Trajectory],
    basis_names: &[String],
) -> Result<()> {
    let svg = switching_map_svg(
        cfg,
        &format!(
            "{title}: active basis policy along {} rollouts after {iteration} iterations",
            map.len()
        ),
        map,
        basis_names,
    );
    write_svg_and_png(&dir.join(format!("switching_map_it{iteration}.svg")), &svg)?;
    Ok(())
}

pub fn switching_map_svg(
    cfg: &ExperimentConfig,
    title: &str,
    map: &[Trajectory],
    basis_names: &[String],
) -> String {
    let rollouts: Vec<MapRollout> = map
        .iter()
        .map(|t| MapRollout {
            positions: t.positions.clone(),
            choices: t.choices.clone(),
        })
        .collect();
    // A domain without a map of its own (an external one) is drawn in the box its
    // positions span.
    let layout = cfg
        .domain
        .layout()
        .unwrap_or_else(|| spanned_layout(&rollouts));
    switching_map(title, &layout, &rollouts, basis_names)
}

fn spanned_layout(rollouts: &[MapRollout]) -> Layout {
    let points = rollouts.iter().flat_map(|r| r.positions.iter());
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for d in 0..2 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
        (lo, hi) = ([0.0; 2], [1.0; 2]);
    }
    let margin = |d: usize| 0.05 * (hi[d] - lo[d]).max(1e-6);
    Layout {
        room: [
            lo[0] - margin(0),
            hi[0] + margin(0),
            lo[1] - margin(1),
            hi[1] + margin(1),
        ],
        goal: [hi[0], hi[1]],
        goal_radius: 0.0,
        region_radius: None,
        barrier: None,
    }
}
