//! `rccar` follows RLPy's RCCar rules (SPEC 3.1) on hand-computed cases.

use metapolicy_common::domains::car_dynamics::decode_action;
use metapolicy_common::domains::rccar::RcCarConfig;
use metapolicy_common::domains::{Action, Domain};

fn step(d: &mut dyn Domain, a: usize) -> metapolicy_common::domains::StepOutcome {
    d.step(&Action::Discrete(a)).unwrap()
}

#[test]
fn actions_decode_as_id2vec_acc_is_a_mod_3_turn_is_a_div_3() {
    for a in 0..9 {
        let (acc, turn) = decode_action(a);
        assert_eq!(acc, (a % 3) as f64 - 1.0, "acc of {a}");
        assert_eq!(turn, (a / 3) as f64 - 1.0, "turn of {a}");
    }
}

#[test]
fn accelerating_straight_moves_by_the_old_speed() {
    let mut d = RcCarConfig::default().build();
    d.reset(0);
    // a = 5: acc +1, turn 0. Speed 0 -> 0.01; position moves by the *old* speed.
    step(&mut d, 5);
    assert_eq!(d.state(), &[0.0, 0.0, 0.1 * 0.1, 0.0]);
    step(&mut d, 5);
    let s = d.state();
    assert!((s[0] - 0.01 * 0.1).abs() < 1e-15);
    assert!((s[2] - 0.02).abs() < 1e-15);
}

#[test]
fn turning_changes_heading_by_v_over_l_tan_turn_dt() {
    let mut d = RcCarConfig::default().build();
    d.reset(0);
    for _ in 0..3 {
        step(&mut d, 5); // speed 0.03
    }
    let before = d.state().to_vec();
    step(&mut d, 7); // acc 0, turn +1
    let expected = before[3]
        + before[2] / 0.3 * metapolicy_common::math::tan(std::f64::consts::PI / 6.0) * 0.1;
    assert!(
        (d.state()[3] - expected).abs() < 1e-15,
        "{} vs {expected}",
        d.state()[3]
    );
    assert!(d.state()[3] > 0.0);
}

#[test]
fn speed_is_clamped_to_its_bounds() {
    let mut d = RcCarConfig {
        goal: [10.0, 10.0],
        ..Default::default()
    }
    .build();
    d.reset(0);
    for _ in 0..40 {
        step(&mut d, 3); // acc -1, turn 0: reverse
    }
    assert!(
        (d.state()[2] + 0.3).abs() < 1e-15 || d.state()[2] == 0.0,
        "speed {}",
        d.state()[2]
    );
}

#[test]
fn a_wall_contact_zeroes_the_speed() {
    let mut d = RcCarConfig {
        goal: [10.0, 10.0],
        ..Default::default()
    }
    .build();
    d.reset(0);
    // Accelerate straight at the right wall (x = 1.5); it is hit after ~60 steps.
    let mut hit = false;
    for _ in 0..200 {
        step(&mut d, 5);
        let s = d.state();
        if s[0] == 1.5 {
            assert_eq!(s[2], 0.0, "speed after the wall contact");
            hit = true;
            break;
        }
        assert!(s[0] < 1.5);
    }
    assert!(hit, "the car never reached the wall");
}

#[test]
fn heading_wraps_into_minus_pi_pi() {
    // A room large enough for the turning circle (radius L / tan 30 deg = 0.52).
    let room = metapolicy_common::domains::car_dynamics::Rect {
        xmin: -5.0,
        xmax: 5.0,
        ymin: -5.0,
        ymax: 5.0,
    };
    let mut d = RcCarConfig {
        goal: [10.0, 10.0],
        room,
        ..Default::default()
    }
    .build();
    d.reset(0);
    let mut wrapped = false;
    let mut last = 0.0;
    // Full speed, full left turn: the heading grows by 0.0577 a step and must wrap.
    for _ in 0..400 {
        step(&mut d, 8);
        let h = d.state()[3];
        assert!(
            (-std::f64::consts::PI..=std::f64::consts::PI).contains(&h),
            "heading {h}"
        );
        if h < last - 6.0 {
            wrapped = true;
        }
        last = h;
    }
    assert!(wrapped, "the heading never wrapped");
}

#[test]
fn reaching_the_goal_terminates_with_reward_zero() {
    // Put the goal straight ahead so a straight drive reaches it.
    let mut d = RcCarConfig {
        goal: [0.5, 0.0],
        ..Default::default()
    }
    .build();
    d.reset(0);
    let mut rewards = Vec::new();
    loop {
        let out = step(&mut d, 5);
        rewards.push(out.reward);
        if out.terminated {
            break;
        }
        assert!(rewards.len() < 500, "never reached the goal");
    }
    assert_eq!(*rewards.last().unwrap(), 0.0);
    assert!(rewards[..rewards.len() - 1].iter().all(|&r| r == -1.0));
    assert!((d.state()[0] - 0.5).abs() < 0.1);
    assert!(d.succeeded());
    // The episode is over: a further step is an error, not a panic.
    let err = d.step(&Action::Discrete(4)).unwrap_err().to_string();
    assert!(err.contains("after the episode ended"), "{err}");
}

#[test]
fn out_of_range_actions_are_errors_that_leave_the_state_alone() {
    let mut d = RcCarConfig::default().build();
    d.reset(0);
    step(&mut d, 5);
    let before = d.state().to_vec();
    let err = d.step(&Action::Discrete(9)).unwrap_err().to_string();
    assert!(err.contains("action 9 is out of range 0..9"), "{err}");
    let err = d
        .step(&Action::Continuous(vec![0.1]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("continuous action"), "{err}");
    assert_eq!(d.state(), &before[..]);
}
