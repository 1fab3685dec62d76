//! The report's aggregates are rliable's (issue 30): on the same per-seed scores,
//! the interquartile mean, the mean, the probability of improvement and the
//! performance profile equal those of the `rliable` package to 1e-9, and the
//! stratified bootstrap 95% intervals' ends lie within 5% of the interval's width
//! of rliable's (ours at 20,000 resamples; rliable's at 5,000 for the means and
//! 2,000 for the probability of improvement, whose resamples cost it 6 ms each;
//! each with its own random numbers).

use std::io::Write;
use std::process::{Command, Stdio};

use metapolicy_learner::report::inference::aggregates::{
    RESAMPLES, bootstrap_interval, improvement_interval, iqm, mean, performance_profile,
    probability_of_improvement,
};
use metapolicy_tests::metapolicy_env_python;

/// rliable on `scores` (method -> task -> runs), printed as JSON.
const RLIABLE: &str = r#"
import json, sys
import numpy as np
from rliable import library as rly, metrics
data = json.load(sys.stdin)
# rliable's layout: runs x tasks.
x = np.array(data["x"]).T
y = np.array(data["y"]).T
reps = data["reps"]
iqm_point, iqm_ci = rly.get_interval_estimates(
    {"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps,
    random_state=np.random.RandomState(0))
mean_point, mean_ci = rly.get_interval_estimates(
    {"x": x}, lambda s: np.array([metrics.aggregate_mean(s)]), reps=reps,
    random_state=np.random.RandomState(1))
poi_point, poi_ci = rly.get_interval_estimates(
    {"x,y": [x, y]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
    reps=data["improvement_reps"], random_state=np.random.RandomState(2))
profile, _ = rly.create_performance_profile({"x": x}, np.array(data["taus"]), reps=10)
print(json.dumps({
    "iqm": float(iqm_point["x"][0]), "iqm_ci": [float(v) for v in iqm_ci["x"][:, 0]],
    "mean": float(mean_point["x"][0]), "mean_ci": [float(v) for v in mean_ci["x"][:, 0]],
    "poi": float(poi_point["x,y"][0]), "poi_ci": [float(v) for v in poi_ci["x,y"][:, 0]],
    "profile": [float(v) for v in profile["x"]],
}))
"#;

/// Scores of a method on 3 tasks, 20 seeds each, spread like final returns (20, so
/// that the probability of improvement moves in steps of 1/1,200, not 1/300).
fn scores(offset: f64, seed: u64) -> Vec<Vec<f64>> {
    let mut state = seed;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..3)
        .map(|task| {
            (0..20)
                .map(|_| offset + task as f64 * 10.0 + 30.0 * next())
                .collect()
        })
        .collect()
}

fn close_to_interval(ours: (f64, f64), theirs: &serde_json::Value, what: &str) {
    let (lo, hi) = (theirs[0].as_f64().unwrap(), theirs[1].as_f64().unwrap());
    let width = hi - lo;
    eprintln!(
        "{what}: ours [{:.4}, {:.4}], rliable [{lo:.4}, {hi:.4}]",
        ours.0, ours.1
    );
    assert!(
        (ours.0 - lo).abs() <= 0.05 * width && (ours.1 - hi).abs() <= 0.05 * width,
        "{what}: ours {ours:?}, rliable [{lo}, {hi}]"
    );
}

#[test]
fn aggregates_and_their_intervals_are_rliables() {
    let Some(python) = metapolicy_env_python() else {
        return;
    };
    let (x, y) = (scores(5.0, 1), scores(0.0, 2));
    let taus = [10.0, 20.0, 30.0, 40.0, 50.0];
    let input = serde_json::json!({
        "x": x, "y": y, "reps": 5_000, "improvement_reps": 2_000, "taus": taus
    });
    let mut child = Command::new(python)
        .args(["-c", RLIABLE])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "rliable failed");
    let theirs: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let exact = |ours: f64, key: &str| {
        let r = theirs[key].as_f64().unwrap();
        assert!((ours - r).abs() <= 1e-9, "{key}: ours {ours}, rliable {r}");
    };
    exact(iqm(&x), "iqm");
    exact(mean(&x), "mean");
    exact(probability_of_improvement(&x, &y), "poi");
    for (ours, r) in performance_profile(&x, &taus)
        .iter()
        .zip(theirs["profile"].as_array().unwrap())
    {
        assert!(
            (ours - r.as_f64().unwrap()).abs() <= 1e-9,
            "profile: {ours} vs {r}"
        );
    }
    close_to_interval(
        bootstrap_interval(&x, iqm, RESAMPLES, 11),
        &theirs["iqm_ci"],
        "IQM",
    );
    close_to_interval(
        bootstrap_interval(&x, mean, RESAMPLES, 12),
        &theirs["mean_ci"],
        "mean",
    );
    close_to_interval(
        improvement_interval(&x, &y, RESAMPLES, 13),
        &theirs["poi_ci"],
        "P(X > Y)",
    );
}
