//! A domain's [`ValueRanges`] are what a learner holds a remote worker's trajectories
//! to, so an honest episode must never leave them: every shipped config's domain is
//! run from its starts and from anywhere with random actions, and every observation
//! and reward checked. Configs whose values could overflow the learner's statistics
//! are refused when the domain is built.

use std::path::{Path, PathBuf};

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::{Action, ActionSpace, Domain, ValueRanges};
use metapolicy_common::seed;

fn shipped_configs() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut out = Vec::new();
    for dir in [root.clone(), root.join("paper")] {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let is_suite = path.file_name().is_some_and(|n| n == "all.toml");
            if path.extension().is_some_and(|e| e == "toml") && !is_suite {
                out.push(path);
            }
        }
    }
    out.sort();
    assert!(out.len() > 30, "found only {} configs", out.len());
    out
}

fn random_action(space: &ActionSpace, rng: &mut seed::SimRng) -> Action {
    match *space {
        ActionSpace::Discrete { n } => {
            Action::Discrete((seed::uniform(rng, 0.0, n as f64) as usize).min(n - 1))
        }
        ActionSpace::Continuous { dim, max_norm } => {
            // Beyond the norm limit too: the domain clips.
            let scale = if max_norm.is_finite() {
                2.0 * max_norm
            } else {
                10.0
            };
            Action::Continuous(
                (0..dim)
                    .map(|_| seed::uniform(rng, -scale, scale))
                    .collect(),
            )
        }
    }
}

fn check(values: &[f64], ranges: &ValueRanges, what: &str) {
    if let Some((step, dim, x)) = ranges.observation_outside(values) {
        panic!("{what}: step {step} observation {dim} = {x} outside {ranges:?}");
    }
}

fn run_episodes(domain: &mut dyn Domain, name: &str) -> usize {
    let ranges = domain.value_ranges();
    let space = domain.action_space().clone();
    let mut steps = 0;
    for episode in 0..40u64 {
        let mut rng = seed::rng(1_000 + episode);
        let first = if episode % 4 == 3 {
            domain.reset_anywhere(episode).to_vec()
        } else {
            domain.reset(episode).to_vec()
        };
        check(&first, &ranges, name);
        loop {
            let outcome = domain.step(&random_action(&space, &mut rng)).unwrap();
            steps += 1;
            check(domain.observation(), &ranges, name);
            assert!(
                outcome.reward.abs() <= ranges.reward,
                "{name}: reward {} beyond {}",
                outcome.reward,
                ranges.reward
            );
            if outcome.done() {
                break;
            }
        }
    }
    steps
}

#[test]
fn honest_episodes_of_every_shipped_config_stay_inside_their_domains_ranges() {
    let mut steps = 0;
    for path in shipped_configs() {
        let cfg = ExperimentConfig::load(&path).unwrap();
        if cfg.domain.kind() == "external" {
            // Its server checks every step against its spec (tests/tests/external_environment.rs).
            continue;
        }
        let name = path.display().to_string();
        steps += run_episodes(&mut *cfg.domain.build().unwrap(), &name);
        // The domains basis policies are trained on (no noise, exploring starts).
        let training = cfg.domain.without_noise().with_exploring_starts(0.5);
        steps += run_episodes(&mut *training.build().unwrap(), &name);
    }
    assert!(steps > 100_000, "only {steps} steps checked");
}

fn car_sd(extra: &str) -> ExperimentConfig {
    let text = format!("seed = 1\n[domain]\nkind = \"car-sd\"\n{extra}\n");
    ExperimentConfig::from_toml(&text, Path::new("/tmp/x.toml")).unwrap()
}

#[test]
fn a_start_jittered_outside_the_room_and_gaussian_noise_widen_the_ranges() {
    let cfg = car_sd(
        "start = [0.2, 0.2, 0.0, 0.0]\njitter = [0.5, 0.5, 3.0]\n\
         [domain.noise]\nkind = \"gaussian\"\nprobability = 1.0\nstd = 0.3",
    );
    let mut domain = cfg.domain.build().unwrap();
    let ranges = domain.value_ranges();
    assert!(ranges.observation_low[0] < -0.3 - 8.0 * 0.3, "{ranges:?}");
    run_episodes(&mut *domain, "jittered, noisy car-sd");
}

/// The error a car-sd config with `extra` gets when it is loaded.
fn car_sd_refusal(extra: &str) -> String {
    let text = format!("seed = 1\n[domain]\nkind = \"car-sd\"\n{extra}\n");
    match ExperimentConfig::from_toml(&text, Path::new("/tmp/x.toml")) {
        Ok(_) => panic!("loaded: {extra}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn values_too_large_for_the_learners_statistics_are_refused_when_loaded() {
    let err = car_sd_refusal("[domain.shaping]\nkind = \"quadratic\"\nscale = 1e12");
    assert!(
        err.contains("domain") && err.contains("reward") && err.contains("at most 1e12"),
        "{err}"
    );
    car_sd_refusal("goal_reward = 1e300");
    let err = car_sd_refusal("start = [-2e9, 0.0, 0.0, 0.0]");
    assert!(err.contains("lies outside the room"), "{err}");
    let err = car_sd_refusal("jitter = [2e9, 0.0, 0.0]");
    assert!(err.contains("observation could reach"), "{err}");
    // Found by the config fuzzer: a finite noise that no observation can carry.
    let err = car_sd_refusal(
        "[domain.noise]\nkind = \"gaussian\"\nprobability = 0.5\nstd = [0.2, 0.2, 0.03, 0.3e142]",
    );
    assert!(err.contains("observation could reach"), "{err}");
    // Within the limits, a large but finite scale is fine.
    assert!(car_sd("goal_reward = 1e6").domain.build().is_ok());
}

#[test]
fn a_wall_that_stops_the_car_is_inside_the_ranges_even_when_0_is_not_a_speed() {
    // RLPy's room: a wall contact does not end the episode, it sets the speed to 0.
    let text = "seed = 1\n[domain]\nkind = \"rccar\"\nstart = [0.0, 0.0, 0.2, 0.0]\nhorizon = 500\n[domain.car]\nvmin = 0.1\nvmax = 0.3\n";
    let cfg = ExperimentConfig::from_toml(text, Path::new("/tmp/x.toml")).unwrap();
    let mut domain = cfg.domain.build().unwrap();
    assert!(domain.value_ranges().observation_low[2] <= 0.0);
    run_episodes(&mut *domain, "rccar with vmin > 0");
}
