//! The suite file (`configs/paper/all.toml`): which experiments to run over how many
//! seeds, and what the report makes of them: each section names its experiments and
//! carries the paper's numbers it is compared with. The section code knows no
//! experiment by name; an experiment no section names gets a plain learning curve.

use std::path::{Path, PathBuf};

use serde::Deserialize;

pub use super::sections::{BanditSection, GapSection};
use crate::error::{Error, Result};

/// A suite of experiments and the report's sections over them.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// The report's heading.
    #[serde(default = "default_title")]
    pub title: String,
    /// Seeds per experiment (0, 1, ...).
    #[serde(default = "default_seeds")]
    pub seeds: u64,
    #[serde(default)]
    pub quick: QuickMode,
    pub experiment: Vec<SuiteExperiment>,
    /// Car-SD: the meta-policy against the composition baselines and the new policy.
    pub car_sd: Option<CarSdSection>,
    /// Sweeps over the number of basis policies (distractors, controllers).
    #[serde(default)]
    pub sweep: Vec<SweepSection>,
    pub noise: Option<NoiseSection>,
    /// The new policy alone at growing noise: where the paper's regime begins.
    pub noise_regime: Option<NoiseRegimeSection>,
    pub shaping: Option<ShapingSection>,
    pub ucb: Option<UcbSection>,
    pub stitched: Option<StitchedSection>,
    /// Car-SD settings set against the paper's numbers (`[car_sd.paper]`).
    pub calibration: Option<CalibrationSection>,
    /// A meta-policy against every alternative, on any domain (the highway example).
    #[serde(default)]
    pub comparison: Vec<ComparisonSection>,
    /// Future work: bandit-initialised meta-policies against plain ones.
    pub bandit: Option<BanditSection>,
    /// Future work: the optimality gap, per domain.
    #[serde(default)]
    pub gap: Vec<GapSection>,
}

fn default_title() -> String {
    "metapolicy: the paper's experiments, re-run".into()
}

fn default_seeds() -> u64 {
    5
}

/// What `--quick` changes: fewer seeds and iterations (for CI).
#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QuickMode {
    pub seeds: u64,
    /// Each experiment's iterations are scaled by this (at least 5 remain).
    pub iterations_scale: f64,
}

impl Default for QuickMode {
    fn default() -> Self {
        QuickMode {
            seeds: 2,
            iterations_scale: 0.3,
        }
    }
}

/// One experiment of the suite: a config file, relative to the suite file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteExperiment {
    pub name: String,
    pub config: PathBuf,
    /// Seeds of this experiment in full mode, where the suite's `seeds` leave an
    /// interval too wide to decide and the runs are cheap (`--quick` uses its own).
    pub seeds: Option<u64>,
    /// Whether `--quick` runs it too (default true).
    #[serde(default = "yes")]
    pub quick: bool,
}

fn yes() -> bool {
    true
}

/// `[car_sd]`: paper Fig. 4.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarSdSection {
    /// The meta-policy experiment (with `[compare] baselines = true`).
    pub meta: String,
    /// The new policy trained from scratch.
    pub new: Option<String>,
    /// The setting's dynamics and rewards, as the report states them.
    pub setting: String,
    /// The claims' thresholds.
    pub claims: CarSdClaims,
    pub paper: CarSdPaper,
}

/// The paper's Car-SD returns (Fig. 4).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarSdPaper {
    pub best_basis: f64,
    pub voting: f64,
    pub transition_estimator: f64,
    pub new: f64,
    pub new_iterations: usize,
    pub meta: f64,
    pub meta_iterations: usize,
}

/// How the Car-SD claims are decided.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarSdClaims {
    /// The meta-policy's return over the next best composition's must be at least this.
    pub min_ratio: f64,
    /// The meta-policy must reach `exploration_level` with at least this share
    /// less exploration (env steps) than the new policy.
    pub exploration_saving: f64,
    /// The batch-return level (mean over a window of 10 iterations) the exploration
    /// claim is about, fixed before the runs.
    pub exploration_level: f64,
}

/// `[[comparison]]`: a meta-policy experiment (with `[compare] baselines = true`)
/// against each basis policy alone, voting, the transition estimator, UCB1's choice
/// and a new policy, in return, success and the domain's per-episode measures.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComparisonSection {
    pub title: String,
    /// What the claims call the setting ("highway-env").
    pub name: String,
    /// The learning curves' figure file.
    pub file: String,
    /// The setting, as the report states it.
    pub setting: String,
    pub meta: String,
    pub new: Option<String>,
    /// The domain's measures to show, in this order.
    #[serde(default)]
    pub measures: Vec<MeasureColumn>,
}

/// One per-episode measure as a column of the comparison table.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasureColumn {
    /// The domain's name for it (an external domain's spec names its measures).
    pub name: String,
    /// The column's heading.
    pub label: String,
    /// Shown in percent (a 0/1 measure's mean is a rate).
    #[serde(default)]
    pub percent: bool,
}

/// `[calibration]`: the Car-SD comparison under several settings.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSection {
    pub points: Vec<CalibrationPoint>,
}

/// One setting: its meta-policy experiment (with baselines) and its new policy.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationPoint {
    /// What the setting is, as the table shows it.
    pub setting: String,
    pub meta: String,
    pub new: String,
}

/// `[[sweep]]`: iterations to reach reward levels against the number of policies.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSection {
    pub title: String,
    /// The figure's file name.
    pub file: String,
    /// What the sweep's x counts.
    pub what: String,
    /// Batch-return levels whose iterations-to-reach are compared, as returns ...
    #[serde(default)]
    pub levels: Vec<f64>,
    /// ... or as fractions of the way from the sweep's initial return (the mean
    /// first-iteration batch return of all its runs) to its achievable one (the best
    /// point's mean final level): the same levels at every point, set by what the
    /// experiments reach rather than by hand.
    #[serde(default)]
    pub fractions: Vec<f64>,
    pub converge_claim: String,
    pub linear_claim: String,
    pub points: Vec<SweepPoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepPoint {
    pub x: u32,
    pub experiment: String,
}

/// `[noise]`: sensing noise on Car-SD, four methods at each magnitude.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSection {
    /// The paper: the meta-policy converges in about this many iterations ...
    pub paper_meta_converged_at: usize,
    /// ... and the new policy has not after this many.
    pub paper_new_iterations: usize,
    /// "Converges in ~N iterations" holds when converged at or before this.
    pub converged_by: usize,
    /// Converged: the mean batch return over 10 consecutive iterations at or above
    /// this level, fixed before the runs.
    pub level: f64,
    pub levels: Vec<NoiseLevel>,
}

/// `[noise_regime]`: one method at growing noise magnitudes.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseRegimeSection {
    /// The method the experiments train, as the report names it.
    pub what: String,
    /// A seed learns the task when its final success rate is at least this.
    pub solved_success: f64,
    /// Smallest noise of each kind first.
    pub points: Vec<NoiseRegimePoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseRegimePoint {
    /// The kind of noise ("Gaussian", "dropout"): the report says for each kind at
    /// which level the regime begins, its levels taken in the suite's order.
    pub kind: String,
    /// The level, as the table shows it ("40%").
    pub level: String,
    pub experiment: String,
}

/// One noise magnitude's experiments.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseLevel {
    /// Noise std as a percentage of each dimension's half-range.
    pub percent: u32,
    pub meta_gru: String,
    pub meta_mlp: String,
    pub new_gru: String,
    pub new_mlp: String,
}

impl NoiseLevel {
    /// The four methods, in the report's order, with their labels.
    pub fn methods(&self) -> [(&'static str, &'static str, &str); 4] {
        [
            ("meta-gru", "meta-policy, GRU", &self.meta_gru),
            ("meta-mlp", "meta-policy, MLP", &self.meta_mlp),
            ("new-gru", "new policy, GRU", &self.new_gru),
            ("new-mlp", "new policy, MLP", &self.new_mlp),
        ]
    }
}

/// `[shaping]`: meta vs new policy under each per-step cost.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapingSection {
    pub costs: Vec<ShapingCost>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapingCost {
    pub cost: String,
    pub meta: String,
    pub new: String,
}

/// `[ucb]`: UCB1 best-in-set, from a meta-policy experiment's baselines.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UcbSection {
    pub experiment: String,
    /// The paper: UCB1 applies the correct policy within about this many steps.
    pub paper_steps: u64,
    /// The claim holds when it settles within this many.
    pub steps_bound: u64,
}

/// `[stitched]`: the switching maps of one run after several iterations.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StitchedSection {
    pub experiment: String,
    pub iterations: Vec<usize>,
}

impl Suite {
    /// Reads and checks a suite: every experiment a section names is in the suite.
    pub fn load(path: &Path) -> Result<Suite> {
        let text = metapolicy_common::files::read_bounded_text(path, "suite")?;
        let suite: Suite = toml::from_str(&text).map_err(|e| {
            // An experiment config given where a suite belongs: say that, not which
            // of its keys a suite lacks.
            let experiment = text
                .parse::<toml::Table>()
                .is_ok_and(|t| t.contains_key("domain") && !t.contains_key("experiment"));
            if experiment {
                Error::invalid(
                    path.display().to_string(),
                    "this is an experiment config, not a suite: run it with `learner --config FILE`; a suite for `learner report` lists [[experiment]]s (see configs/paper/all.toml)",
                )
            } else {
                Error::parse(format!("{} is not a suite", path.display()), e)
            }
        })?;
        if suite.experiment.is_empty() {
            return Err(Error::invalid(
                path.display().to_string(),
                "no [[experiment]]",
            ));
        }
        if let Some(e) = suite.experiment.iter().find(|e| e.seeds == Some(0)) {
            return Err(Error::invalid(
                format!("{}: experiment `{}`", path.display(), e.name),
                "`seeds` must be at least 1",
            ));
        }
        for s in &suite.sweep {
            let bad = |m: &str| {
                Error::invalid(
                    format!("{}: sweep `{}`", path.display(), s.title),
                    m.to_string(),
                )
            };
            if s.levels.is_empty() == s.fractions.is_empty() {
                return Err(bad(
                    "give `levels` (returns) or `fractions` (of the way to the achievable return), one of them",
                ));
            }
            if s.levels.iter().any(|l| !l.is_finite()) {
                return Err(bad("`levels` must be finite returns"));
            }
            if s.fractions.iter().any(|f| !(*f > 0.0 && *f <= 1.0)) {
                return Err(bad("`fractions` must lie in (0, 1]"));
            }
        }
        if suite.calibration.is_some() && suite.car_sd.is_none() {
            return Err(Error::invalid(
                path.display().to_string(),
                "[calibration] compares with the paper's numbers in [car_sd.paper]; add a [car_sd] section",
            ));
        }
        for name in suite.section_experiments() {
            if !suite.experiment.iter().any(|e| e.name == name) {
                return Err(Error::invalid(
                    path.display().to_string(),
                    format!("a section names experiment `{name}`, which no [[experiment]] defines"),
                ));
            }
        }
        Ok(suite)
    }

    /// Every experiment some section names.
    pub fn section_experiments(&self) -> Vec<&str> {
        let mut names: Vec<&str> = Vec::new();
        if let Some(c) = &self.car_sd {
            names.push(&c.meta);
            names.extend(c.new.as_deref());
        }
        for s in &self.sweep {
            names.extend(s.points.iter().map(|p| p.experiment.as_str()));
        }
        if let Some(n) = &self.noise {
            for l in &n.levels {
                names.extend(l.methods().map(|(_, _, e)| e));
            }
        }
        if let Some(r) = &self.noise_regime {
            names.extend(r.points.iter().map(|p| p.experiment.as_str()));
        }
        if let Some(s) = &self.shaping {
            for c in &s.costs {
                names.push(&c.meta);
                names.push(&c.new);
            }
        }
        for c in &self.comparison {
            names.push(&c.meta);
            names.extend(c.new.as_deref());
        }
        names.extend(self.ucb.as_ref().map(|u| u.experiment.as_str()));
        if let Some(b) = &self.bandit {
            names.extend(b.experiments());
        }
        for g in &self.gap {
            names.push(&g.fine_tune);
            names.push(&g.new);
        }
        names.extend(self.stitched.as_ref().map(|s| s.experiment.as_str()));
        if let Some(c) = &self.calibration {
            for p in &c.points {
                names.push(&p.meta);
                names.push(&p.new);
            }
        }
        names
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-experiment suite whose sweep has `levels` and `fractions` as given.
    fn sweep_suite(dir: &Path, levels: &str) -> Result<Suite> {
        let path = dir.join("suite.toml");
        std::fs::write(
            &path,
            format!(
                "[[experiment]]\nname = \"a\"\nconfig = \"a.toml\"\n\n[[sweep]]\ntitle = \"t\"\nfile = \"t.svg\"\nwhat = \"w\"\n{levels}\nconverge_claim = \"c\"\nlinear_claim = \"l\"\npoints = [{{ x = 1, experiment = \"a\" }}]\n"
            ),
        )
        .unwrap();
        Suite::load(&path)
    }

    #[test]
    fn a_sweep_takes_levels_or_fractions_of_the_way_never_both_nor_neither() {
        let dir = tempfile::tempdir().unwrap();
        assert!(sweep_suite(dir.path(), "levels = [1.0, 2.0]").is_ok());
        assert!(sweep_suite(dir.path(), "fractions = [0.5, 1.0]").is_ok());
        for (bad, says) in [
            ("", "one of them"),
            ("levels = [1.0]\nfractions = [0.5]", "one of them"),
            ("fractions = [0.0]", "(0, 1]"),
            ("fractions = [1.5]", "(0, 1]"),
        ] {
            let e = sweep_suite(dir.path(), bad).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("sweep `t`"), "{bad}: {e}");
        }
    }
}
