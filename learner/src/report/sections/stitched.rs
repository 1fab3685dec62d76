//! The paper's stitched figure (Fig. 1): the first seed's switching maps after the
//! suite's iterations (those the run reached).

use std::fmt::Write as _;

use super::Results;
use crate::report::render::Report;
use crate::report::suite::StitchedSection;

pub fn write(report: &mut Report, spec: &StitchedSection, results: &Results) {
    let Some(first) = results.get(&spec.experiment).and_then(|r| r.first()) else {
        return;
    };
    let dir = format!("runs/{}/seed-{}", spec.experiment, first.seed);
    let list = match spec.iterations.as_slice() {
        [] => String::new(),
        [one] => one.to_string(),
        [init @ .., last] => format!(
            "{} and {last}",
            init.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let _ = writeln!(
        report.md,
        "## The stitched figure (paper Fig. 1)\n\nThe active basis policy along 100 rollouts of the Car-SD meta-policy (seed {}) after {list} iterations; the shaded disc around the goal is the slip (D1) region.\n",
        first.seed
    );
    for it in &spec.iterations {
        // The run's PNG (its SVG draws every step of 100 rollouts: megabytes); the
        // SVG of a run made before the PNGs were.
        let png = format!("{dir}/switching_map_it{it}.png");
        let svg = format!("{dir}/switching_map_it{it}.svg");
        let file = if report.has_file(&png) { png } else { svg };
        if report.has_file(&file) {
            let _ = writeln!(report.md, "![after {it} iterations]({file})\n");
        } else {
            let _ = writeln!(
                report.md,
                "(not drawn: the run stopped before iteration {it})\n"
            );
        }
    }
}
