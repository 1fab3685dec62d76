//! `rccar` matches RLPy's RCCar to 1e-9 for any action sequence: checked on 24
//! sequences (random, runs into walls, goal-seeking, reversing) produced by a
//! transcription of RLPy's `RCCar.step` (fixtures/rlpy_rccar_reference.py).

use metapolicy_common::domains::rccar::RcCarConfig;
use metapolicy_common::domains::{Action, Domain};

#[test]
fn rccar_matches_rlpy_reference_trajectories() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/rlpy_rccar.json"
    ))
    .unwrap();
    let fixture: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cases = fixture["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 24);
    let (mut steps, mut terminations, mut walls) = (0, 0, 0);
    for (c, case) in cases.iter().enumerate() {
        let mut d = RcCarConfig::default().build();
        d.reset(0);
        let actions = case["actions"].as_array().unwrap();
        for (t, a) in actions.iter().enumerate() {
            let out = d
                .step(&Action::Discrete(a.as_u64().unwrap() as usize))
                .unwrap();
            let expected: Vec<f64> = case["states"][t]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            for (i, (got, want)) in d.state().iter().zip(&expected).enumerate() {
                assert!(
                    (got - want).abs() <= 1e-9,
                    "case {c} step {t} component {i}: {got} vs RLPy {want}"
                );
            }
            assert_eq!(
                out.reward,
                case["rewards"][t].as_f64().unwrap(),
                "case {c} step {t} reward"
            );
            assert_eq!(
                out.terminated,
                case["terminals"][t].as_bool().unwrap(),
                "case {c} step {t} terminal"
            );
            walls += usize::from(expected[0].abs() == 1.5 || expected[1].abs() == 1.0);
            terminations += usize::from(out.terminated);
            steps += 1;
        }
    }
    // The fixture exercises what it should.
    assert!(
        steps > 5000 && terminations >= 3 && walls > 100,
        "steps {steps}, goals {terminations}, walls {walls}"
    );
}
