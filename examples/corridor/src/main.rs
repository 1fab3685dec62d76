//! A domain of your own in Rust: `Corridor` is defined here, in a crate of its own,
//! against metapolicy's public [`Domain`] trait, registered by name, and learned in
//! this process by the same run a `learner --config` does (TRPO, local rollout
//! workers, the final evaluation and the composition baselines).
//!
//! The task: a corridor of `length` cells; each episode's goal is at one end or the
//! other (drawn from its seed), and the observation says which. The domain offers
//! two basis policies of its own, `walk-left` and `walk-right`: each reaches the goal
//! when it is on its side and walks into the wall when it is not, so either alone
//! succeeds only in the episodes whose goal is on its side; a meta-policy that reads
//! the goal's side composes them into one that always does.
//!
//! Run: `cargo run --release -p metapolicy-example-corridor -- [RUN_DIR]`
//! (default `runs/corridor`).

use metapolicy_common::Result;
use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::registered;
use metapolicy_common::domains::{
    Action, ActionSpace, Domain, ObservationBounds, StepOutcome, ValueRanges,
};
use metapolicy_common::evaluation::EvaluationSummary;
use metapolicy_common::seed;
use metapolicy_learner::experiment::Experiment;
use metapolicy_learner::run::summary::RunSummary;
use metapolicy_learner::run::{self, Resume, RunOptions};
use metapolicy_learner::stop::Stop;

const LEFT: usize = 0;
const RIGHT: usize = 1;

/// The corridor: position `0..=length`, the goal at 0 or at `length`.
#[derive(Clone)]
struct Corridor {
    length: usize,
    position: usize,
    goal_right: bool,
    steps: usize,
    done: bool,
    /// [position / length, goal side (-1 left, +1 right)].
    observation: Vec<f64>,
    /// What `walk-left` and `walk-right` do now (both always the same here; a real
    /// domain's controllers would read its state).
    offered: Vec<Action>,
    policies: Vec<String>,
    actions: ActionSpace,
}

impl Corridor {
    /// From `[domain.settings]`: `length` (cells, 2 to 1000; default 8).
    fn from_settings(settings: &toml::Table) -> Result<Box<dyn Domain>> {
        if let Some(unknown) = settings.keys().find(|k| *k != "length") {
            return Err(metapolicy_common::Error::invalid(
                format!("domain.settings.{unknown}"),
                "unknown setting (the corridor has `length`)",
            ));
        }
        let length = match settings.get("length") {
            None => 8,
            Some(toml::Value::Integer(n)) if (2..=1000).contains(n) => *n as usize,
            Some(other) => {
                return Err(metapolicy_common::Error::invalid(
                    "domain.settings.length",
                    format!("must be a whole number of cells from 2 to 1000, got {other}"),
                ));
            }
        };
        Ok(Box::new(Corridor {
            length,
            position: length / 2,
            goal_right: true,
            steps: 0,
            done: true,
            observation: vec![0.5, 1.0],
            offered: vec![Action::Discrete(LEFT), Action::Discrete(RIGHT)],
            policies: vec!["walk-left".into(), "walk-right".into()],
            actions: ActionSpace::Discrete { n: 2 },
        }))
    }

    fn observe(&mut self) {
        self.observation = vec![
            self.position as f64 / self.length as f64,
            if self.goal_right { 1.0 } else { -1.0 },
        ];
    }
}

impl Domain for Corridor {
    fn name(&self) -> &'static str {
        "corridor"
    }

    fn obs_dim(&self) -> usize {
        2
    }

    fn action_space(&self) -> &ActionSpace {
        &self.actions
    }

    /// Enough to walk from the middle to either end, not enough to turn back.
    fn horizon(&self) -> usize {
        self.length
    }

    fn observation_bounds(&self) -> ObservationBounds {
        ObservationBounds {
            low: vec![0.0, -1.0],
            high: vec![1.0, 1.0],
            angular: vec![false, false],
        }
    }

    fn value_ranges(&self) -> ValueRanges {
        ValueRanges {
            observation_low: vec![0.0, -1.0],
            observation_high: vec![1.0, 1.0],
            reward: 1.0,
        }
    }

    fn reset(&mut self, seed: u64) -> &[f64] {
        // All of an episode's randomness comes from its seed: the same seed, the
        // same episode, on any worker.
        let mut rng = seed::rng(seed);
        self.goal_right = seed::uniform(&mut rng, 0.0, 1.0) < 0.5;
        self.position = self.length / 2;
        self.steps = 0;
        self.done = false;
        self.observe();
        &self.observation
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        self.actions
            .check(action)
            .map_err(|e| metapolicy_common::Error::invalid("action", e.to_string()))?;
        if self.done {
            return Err(metapolicy_common::Error::invalid(
                "step",
                "the episode has ended; reset first",
            ));
        }
        self.position = match action {
            Action::Discrete(LEFT) => self.position.saturating_sub(1),
            _ => (self.position + 1).min(self.length),
        };
        self.steps += 1;
        self.observe();
        let at_goal = self.position == if self.goal_right { self.length } else { 0 };
        let outcome = StepOutcome {
            // A small cost per step, and 1 at the goal.
            reward: if at_goal { 1.0 } else { -0.01 },
            terminated: at_goal,
            truncated: !at_goal && self.steps >= self.horizon(),
        };
        self.done = outcome.done();
        Ok(outcome)
    }

    fn observation(&self) -> &[f64] {
        &self.observation
    }

    fn elapsed(&self) -> usize {
        self.steps
    }

    fn succeeded(&self) -> bool {
        self.done && self.position == if self.goal_right { self.length } else { 0 }
    }

    fn offered_policies(&self) -> &[String] {
        &self.policies
    }

    fn offered_actions(&self) -> &[Action] {
        if self.done { &[] } else { &self.offered }
    }

    fn box_clone(&self) -> Box<dyn Domain> {
        Box::new(self.clone())
    }
}

/// The experiment, as a config file would say it.
const CONFIG: &str = r#"
seed = 0

[domain]
kind = "registered"
name = "corridor"
settings = { length = 8 }

[train]
policy = "meta"
iterations = 30
batch_size = 400
local_workers = 2
evaluation_episodes = 100

[trpo]
step_size = 0.01

[compare]
baselines = true
estimator_rollouts = 10
ucb_episodes = 100
"#;

/// Learns the experiment into `dir` (registering the domain first).
fn learn(dir: &std::path::Path) -> std::result::Result<RunSummary, Box<dyn std::error::Error>> {
    registered::register("corridor", Corridor::from_settings);
    let mut config: ExperimentConfig = toml::from_str(CONFIG)?;
    config.run.dir = Some(dir.to_path_buf());
    let experiment = Experiment::derived("corridor", config)?;
    let stop = Stop::on_signals();
    // The domain's own basis policies (offered_policies), as `environment` policies.
    let basis = metapolicy_learner::basis::obtain(&experiment, &stop)?;
    let options = RunOptions {
        resume: Resume::No,
        overwrite: true,
        stop,
        label: None,
        shared_port: None,
    };
    Ok(run::run(&experiment, &basis, &options)?)
}

fn main() -> std::result::Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "runs/corridor".into());
    let summary = learn(std::path::Path::new(&dir))?;
    let rate = |e: Option<&EvaluationSummary>| {
        e.map_or("—".to_string(), |e| {
            format!("{:.0}%", 100.0 * e.success_rate)
        })
    };
    println!("success over the same evaluation episodes:");
    if let Some(b) = &summary.baselines {
        for alone in &b.basis_alone {
            println!(
                "  {:<12} alone  {}",
                alone.name,
                rate(Some(&alone.evaluation))
            );
        }
        println!("  voting              {}", rate(b.voting.as_ref()));
    }
    println!(
        "  meta-policy         {}",
        rate(summary.evaluation.as_ref())
    );
    println!("run directory: {dir}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_meta_policy_composes_the_two_walks_where_neither_alone_can() {
        let dir = std::env::temp_dir().join(format!("corridor-test-{}", std::process::id()));
        let summary = learn(&dir);
        let _ = std::fs::remove_dir_all(&dir);
        let summary = summary.unwrap();
        let meta = summary.evaluation.unwrap().success_rate;
        let baselines = summary.baselines.unwrap();
        assert!(meta >= 0.95, "meta-policy {meta}");
        for alone in &baselines.basis_alone {
            assert!(
                alone.evaluation.success_rate <= 0.8,
                "{} alone {}",
                alone.name,
                alone.evaluation.success_rate
            );
        }
    }

    #[test]
    fn a_bad_setting_is_named() {
        let mut settings = toml::Table::new();
        settings.insert("length".into(), toml::Value::Integer(1));
        let err = Corridor::from_settings(&settings)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("domain.settings.length"), "{err}");
        let mut typo = toml::Table::new();
        typo.insert("lenght".into(), toml::Value::Integer(8));
        let err = Corridor::from_settings(&typo).err().unwrap().to_string();
        assert!(err.contains("domain.settings.lenght"), "{err}");
    }
}
