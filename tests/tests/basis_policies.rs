//! The conditions of SPEC 3.2-3.4 hold for the trained basis policies, measured by
//! `learner train-basis` over 200 seeded episodes each: every basis policy reaches its
//! own goal in >= 90% of episodes; on the mixed task each alone stays under the
//! SPEC's bound; the region-matched composition reaches the goal in >= 90%.
//! These run the example configs with their full training budgets.

use metapolicy_tests::train_basis;
use serde_json::Value;

fn train(config: &str) -> Value {
    let out = tempfile::tempdir().unwrap();
    train_basis(config, out.path());
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.path().join("summary.json")).unwrap()).unwrap();
    // Every policy named in the summary was written and loads.
    for p in summary["policies"].as_array().unwrap() {
        let path = out.path().join(p["file"].as_str().unwrap());
        metapolicy_common::policies::file::PolicyFile::load(&path).unwrap();
    }
    summary
}

fn rate(v: &Value) -> f64 {
    v["success_rate"].as_f64().unwrap()
}

fn assert_criteria(summary: &Value) {
    let criteria = summary["criteria"].as_array().unwrap();
    assert!(!criteria.is_empty());
    for c in criteria {
        assert!(c["holds"].as_bool().unwrap(), "criterion failed: {c}");
    }
}

#[test]
fn car_sd_basis_policies_are_competent_alone_on_their_maps_and_not_on_the_split_task() {
    let s = train("car_sd.toml");
    let policies = s["policies"].as_array().unwrap();
    assert_eq!(policies.len(), 2);
    for p in policies {
        assert_eq!(p["own_map"]["episodes"], 200);
        assert!(rate(&p["own_map"]) >= 0.9, "{}", p["name"]);
        assert!(rate(&p["mixed_task"]) < 0.4, "{}", p["name"]);
    }
    assert!(rate(&s["region_matched_composition"]) >= 0.9);
    assert_criteria(&s);
}

#[test]
fn car_barrier_viable_policy_is_competent() {
    let s = train("car_barrier.toml");
    assert!(rate(&s["policies"][0]["own_map"]) >= 0.9);
    assert_criteria(&s);
}

#[test]
fn hybrid_lqr_controllers_solve_their_own_model_and_only_together_the_map() {
    let s = train("hybrid.toml");
    let policies = s["policies"].as_array().unwrap();
    assert_eq!(policies.len(), 4);
    for p in policies {
        assert!(rate(&p["own_map"]) >= 0.9, "{}", p["name"]);
        assert!(rate(&p["mixed_task"]) <= 0.2, "{}", p["name"]);
    }
    assert!(rate(&s["region_matched_composition"]) >= 0.9);
    assert_criteria(&s);
}

/// The noise experiment's basis policies: GRUs trained by TRPO on the noisy D1 and D2
/// maps (`basis.kind = "trpo"`), as configs/paper/car_sd_noise_10_meta_gru.toml asks.
#[test]
fn car_sd_gru_basis_policies_trained_by_trpo_under_noise_meet_the_same_conditions() {
    let out = tempfile::tempdir().unwrap();
    train_basis("paper/car_sd_noise_10_meta_gru.toml", out.path());
    let s: Value =
        serde_json::from_slice(&std::fs::read(out.path().join("summary.json")).unwrap()).unwrap();
    let policies = s["policies"].as_array().unwrap();
    assert_eq!(policies.len(), 2);
    for p in policies {
        assert_eq!(p["kind"], "trpo");
        assert!(rate(&p["own_map"]) >= 0.9, "{p}");
        assert!(rate(&p["mixed_task"]) < 0.4, "{p}");
        // A recurrent network, which keeps its state whether or not it is chosen.
        let file = metapolicy_common::policies::file::PolicyFile::load(
            &out.path().join(p["file"].as_str().unwrap()),
        )
        .unwrap();
        assert!(file.build().unwrap().is_recurrent(), "{}", file.name);
        // Its training run is kept beside it, as an ordinary run directory.
        let run = out.path().join(format!("training-{}", file.name));
        assert!(run.join("progress.csv").exists(), "{}", run.display());
    }
    assert!(rate(&s["region_matched_composition"]) >= 0.9);
    assert_criteria(&s);
}
