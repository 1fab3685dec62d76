//! Property tests for every domain (SPEC 3): states stay in bounds, rewards equal
//! their definitions, episodes terminate exactly at success or crash and truncate
//! exactly at the horizon, and the same seed gives the same trajectory bit for bit.

use metapolicy_common::domains::car_barrier::CarBarrierConfig;
use metapolicy_common::domains::car_sd::{CarSdConfig, SplitDynamics};
use metapolicy_common::domains::hybrid::HybridConfig;
use metapolicy_common::domains::rccar::RcCarConfig;
use metapolicy_common::domains::sensing_noise::{NoiseConfig, NoiseKind, NoiseStd};
use metapolicy_common::domains::{Action, Domain, DomainConfig, StepOutcome};
use proptest::prelude::*;

/// One recorded episode: every state, observation and outcome, as bits.
#[derive(Debug, PartialEq)]
struct Trace {
    states: Vec<Vec<u64>>,
    observations: Vec<Vec<u64>>,
    outcomes: Vec<(u64, bool, bool)>,
}

fn bits(xs: &[f64]) -> Vec<u64> {
    xs.iter().map(|x| x.to_bits()).collect()
}

/// A check run after every step: (domain after the step, state before it, outcome).
type StepCheck<'a> = dyn FnMut(&dyn Domain, &[f64], StepOutcome) + 'a;

/// Runs `actions` (stopping at the episode's end), checking `check` after each step.
fn run(cfg: &DomainConfig, seed: u64, actions: &[Action], check: &mut StepCheck) -> Trace {
    let mut d = cfg.build().unwrap();
    d.reset(seed);
    let mut trace = Trace {
        states: vec![bits(d.state())],
        observations: vec![bits(d.observation())],
        outcomes: vec![],
    };
    for a in actions {
        let before = d.state().to_vec();
        let out = d.step(a).unwrap();
        check(d.as_ref(), &before, out);
        trace.states.push(bits(d.state()));
        trace.observations.push(bits(d.observation()));
        trace
            .outcomes
            .push((out.reward.to_bits(), out.terminated, out.truncated));
        if out.done() {
            break;
        }
    }
    trace
}

fn discrete_actions(max_len: usize) -> impl Strategy<Value = Vec<Action>> {
    prop::collection::vec((0usize..9).prop_map(Action::Discrete), 1..max_len)
}

fn continuous_actions(max_len: usize) -> impl Strategy<Value = Vec<Action>> {
    prop::collection::vec(
        (-1.0f64..1.0, -1.0f64..1.0).prop_map(|(a, b)| Action::Continuous(vec![a, b])),
        1..max_len,
    )
}

fn noise(kind: NoiseKind) -> Option<NoiseConfig> {
    Some(NoiseConfig {
        kind,
        probability: 0.5,
        std: NoiseStd::Scalar(0.1),
    })
}

/// Checks the car bounds and the horizon rule shared by every car room.
fn car_common(d: &dyn Domain, out: StepOutcome, room: [f64; 4], horizon: usize) {
    let s = d.state();
    assert!(
        s[0] >= room[0] && s[0] <= room[1] && s[1] >= room[2] && s[1] <= room[3],
        "position {s:?} outside the room"
    );
    assert!((-0.3..=0.3).contains(&s[2]), "speed {}", s[2]);
    assert!(
        (-std::f64::consts::PI..=std::f64::consts::PI).contains(&s[3]),
        "heading {}",
        s[3]
    );
    assert_eq!(
        out.truncated,
        !out.terminated && d.elapsed() == horizon,
        "truncation at step {}",
        d.elapsed()
    );
    assert!(d.elapsed() <= horizon);
}

fn on_wall(s: &[f64], room: [f64; 4]) -> bool {
    s[0] == room[0] || s[0] == room[1] || s[1] == room[2] || s[1] == room[3]
}

fn car_sd_check(cfg: &CarSdConfig) -> impl FnMut(&dyn Domain, &[f64], StepOutcome) + '_ {
    move |d, _, out| {
        let room: [f64; 4] = cfg.room.into();
        car_common(d, out, room, cfg.horizon as usize);
        let s = d.state();
        let dist = ((s[0] - cfg.goal[0]).powi(2) + (s[1] - cfg.goal[1]).powi(2)).sqrt();
        if on_wall(s, room) {
            assert!(
                out.terminated && out.reward == cfg.wall_reward,
                "wall contact at {s:?}: {out:?}"
            );
            assert_eq!(s[2], 0.0);
        } else if dist < cfg.goal_radius && s[2].abs() < cfg.goal_max_speed {
            assert!(
                out.terminated && out.reward == cfg.goal_reward && d.succeeded(),
                "success at {s:?}: {out:?}"
            );
        } else {
            assert!(
                !out.terminated,
                "terminated without success or crash at {s:?}"
            );
            assert_eq!(out.reward, -cfg.shaping.scale * dist);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn car_sd_rules_hold(seed: u64, actions in discrete_actions(90), dynamics in prop_oneof![
        Just(SplitDynamics::Split), Just(SplitDynamics::D1), Just(SplitDynamics::D2), Just(SplitDynamics::None)]) {
        // A short horizon so that truncation is reached; the goal near the start so
        // that random actions reach it now and then.
        let cfg = CarSdConfig { horizon: 60, goal: [-1.3, 0.0], dynamics, ..Default::default() };
        let dc = DomainConfig::CarSd(cfg.clone());
        let first = run(&dc, seed, &actions, &mut car_sd_check(&cfg));
        let second = run(&dc, seed, &actions, &mut |_, _, _| {});
        prop_assert_eq!(first, second);
    }

    #[test]
    fn car_sd_with_sensing_noise_keeps_the_true_state_rules(seed: u64, actions in discrete_actions(70), kind in prop_oneof![
        Just(NoiseKind::Gaussian), Just(NoiseKind::Uniform), Just(NoiseKind::Dropout)]) {
        let cfg = CarSdConfig { horizon: 50, noise: noise(kind), ..Default::default() };
        let dc = DomainConfig::CarSd(cfg.clone());
        let mut check = car_sd_check(&cfg);
        let mut previous = dc.build().unwrap().reset(seed).to_vec();
        let first = run(&dc, seed, &actions, &mut |d, before, out| {
            check(d, before, out);
            let (o, s) = (d.observation(), d.state());
            match kind {
                NoiseKind::Uniform => assert!(o.iter().zip(s).all(|(o, s)| (o - s).abs() <= 0.1), "{o:?} vs {s:?}"),
                // Either the truth or the previous observation repeated.
                NoiseKind::Dropout => assert!(o == s || o == &previous[..], "{o:?} vs {s:?} / {previous:?}"),
                NoiseKind::Gaussian => {}
            }
            previous = o.to_vec();
        });
        let second = run(&dc, seed, &actions, &mut |_, _, _| {});
        prop_assert_eq!(first, second);
    }

    #[test]
    fn car_barrier_rules_hold(seed: u64, actions in discrete_actions(110)) {
        let cfg = CarBarrierConfig { horizon: 100, ..Default::default() };
        let dc = DomainConfig::CarBarrier(cfg.clone());
        let b = cfg.barrier;
        let room: [f64; 4] = cfg.room.into();
        let first = run(&dc, seed, &actions, &mut |d, _, out| {
            car_common(d, out, room, cfg.horizon as usize);
            let s = d.state();
            let dist = ((s[0] - cfg.goal[0]).powi(2) + (s[1] - cfg.goal[1]).powi(2)).sqrt();
            let in_barrier = s[0] >= b.xmin && s[0] <= b.xmax && s[1] >= b.ymin && s[1] <= b.ymax;
            if on_wall(s, room) || in_barrier {
                assert!(out.terminated && out.reward == cfg.crash_reward, "crash at {s:?}: {out:?}");
            } else if dist < cfg.goal_radius {
                assert!(out.terminated && out.reward == cfg.goal_reward && d.succeeded());
            } else {
                assert!(!out.terminated);
                assert_eq!(out.reward, -1.0);
            }
        });
        let second = run(&dc, seed, &actions, &mut |_, _, _| {});
        prop_assert_eq!(first, second);
    }

    #[test]
    fn rccar_rules_hold(seed: u64, actions in discrete_actions(80)) {
        let cfg = RcCarConfig { horizon: 70, goal: [0.05, 0.0], ..Default::default() };
        let dc = DomainConfig::Rccar(cfg.clone());
        let room: [f64; 4] = cfg.room.into();
        let first = run(&dc, seed, &actions, &mut |d, _, out| {
            car_common(d, out, room, cfg.horizon as usize);
            let s = d.state();
            let dist = ((s[0] - cfg.goal[0]).powi(2) + (s[1] - cfg.goal[1]).powi(2)).sqrt();
            // Walls only stop the car in RLPy's room.
            if on_wall(s, room) {
                assert_eq!(s[2], 0.0);
            }
            assert_eq!(out.terminated, dist < cfg.goal_radius);
            assert_eq!(out.reward, if out.terminated { 0.0 } else { -1.0 });
        });
        let second = run(&dc, seed, &actions, &mut |_, _, _| {});
        prop_assert_eq!(first, second);
    }

    #[test]
    fn hybrid_rules_hold(seed: u64, map_seed in 0u64..4, actions in continuous_actions(70)) {
        // A goal near the start so that random controls reach it now and then.
        let cfg = HybridConfig { horizon: 60, map_seed, goal: [2.0, 2.0], ..Default::default() };
        let dc = DomainConfig::Hybrid(cfg.clone());
        let first = run(&dc, seed, &actions, &mut |d, _, out| {
            let e = d.state();
            let p = [e[0] + cfg.goal[0], e[1] + cfg.goal[1]];
            assert!(p.iter().all(|c| (0.0..=cfg.map_size).contains(c)), "position {p:?} outside the map");
            let sq = e[0] * e[0] + e[1] * e[1];
            assert_eq!(out.reward, -cfg.reward_scale * sq);
            assert_eq!(out.terminated, sq.sqrt() < cfg.success_radius);
            assert_eq!(out.truncated, !out.terminated && d.elapsed() == cfg.horizon as usize);
            assert!(d.region() < 4);
        });
        let second = run(&dc, seed, &actions, &mut |_, _, _| {});
        prop_assert_eq!(first, second);
    }
}

#[test]
fn different_seeds_give_different_starts_and_noise() {
    let cfg = DomainConfig::CarSd(CarSdConfig::default());
    let mut d = cfg.build().unwrap();
    let a = d.reset(1).to_vec();
    let b = d.reset(2).to_vec();
    assert_ne!(a, b, "the start jitter comes from the seed");
    let zero = DomainConfig::CarSd(CarSdConfig {
        jitter: [0.0; 3],
        ..Default::default()
    });
    let mut d = zero.build().unwrap();
    assert_eq!(d.reset(1), &[-1.5, 0.0, 0.0, 0.0]);
    assert_eq!(d.reset(7), &[-1.5, 0.0, 0.0, 0.0]);
}

#[test]
fn car_sd_regions_apply_their_dynamics() {
    // Standing still (v = 0): inside the slip region the car drifts by the slip,
    // outside it does not move at all.
    let cfg = CarSdConfig {
        jitter: [0.0; 3],
        start: [1.5, 0.5, 0.0, 0.0],
        ..Default::default()
    };
    let mut d = cfg.build();
    d.reset(0);
    assert_eq!(d.region(), 0);
    d.step(&Action::Discrete(4)).unwrap();
    assert_eq!(d.state(), &[1.5 + cfg.slip[0], 0.5 + cfg.slip[1], 0.0, 0.0]);
    let far = CarSdConfig {
        start: [-2.0, 0.0, 0.2, 0.0],
        ..cfg.clone()
    };
    let mut d = far.build();
    d.reset(0);
    assert_eq!(d.region(), 1);
    d.step(&Action::Discrete(4)).unwrap();
    // Outside: the steering bias turns a "straight" car left.
    assert!(d.state()[3] > 0.0, "heading {}", d.state()[3]);
}

#[test]
fn sensing_noise_corrupts_observations_not_the_state() {
    let cfg = DomainConfig::CarSd(CarSdConfig {
        noise: noise(NoiseKind::Gaussian),
        ..Default::default()
    });
    let mut d = cfg.build().unwrap();
    d.reset(3);
    let mut corrupted = 0;
    for _ in 0..200 {
        let out = d.step(&Action::Discrete(4)).unwrap();
        corrupted += usize::from(d.observation() != d.state());
        if out.done() {
            break;
        }
    }
    assert!(
        (60..140).contains(&corrupted),
        "{corrupted} of 200 observations corrupted at p = 0.5"
    );
}
