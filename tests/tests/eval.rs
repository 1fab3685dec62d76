//! `learner eval --run DIR`: a finished run's policy, replayed on seeded episodes.

use metapolicy_tests::{car_sd_meta_config, run, run_ok};

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

#[test]
fn eval_of_a_finished_run_reproduces_its_final_evaluation_and_draws_a_map() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = car_sd_meta_config(dir.path(), "c", 4, "iterations = 6", &run_dir);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);
    let summary = json(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap());
    let run_arg = run_dir.to_str().unwrap();

    // The run's seed and 200 episodes: its own final evaluation, to the bit.
    let result = json(&run_ok("learner", &["eval", "--run", run_arg, "--json"]));
    assert_eq!(result["evaluation"], summary["evaluation"]);
    assert_eq!(result["seed"], 4);
    let (lo, hi) = (
        result["success_interval"][0].as_f64().unwrap(),
        result["success_interval"][1].as_f64().unwrap(),
    );
    let rate = summary["evaluation"]["success_rate"].as_f64().unwrap();
    assert!(
        (0.0..=rate).contains(&lo) && (rate..=1.0).contains(&hi),
        "{result}"
    );

    // Another seed and count: other episodes; a switching map on request.
    let map = dir.path().join("map.svg");
    let with_map = |map: &std::path::Path, json: bool| {
        let mut args = vec!["eval", "--run", run_arg, "--seed", "9", "--episodes", "30"];
        args.extend(["--map", map.to_str().unwrap()]);
        if json {
            args.push("--json");
        }
        run_ok("learner", &args)
    };
    let other = json(&with_map(&map, true));
    assert_eq!(other["evaluation"]["episodes"], 30);
    assert_ne!(other["evaluation"], summary["evaluation"]);
    let svg = std::fs::read_to_string(&map).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("seed 9"),
        "{}",
        &svg[..200.min(svg.len())]
    );

    // The same map as PNG when asked for one; and the run itself wrote its figures
    // in both formats.
    let png = dir.path().join("map.png");
    with_map(&png, false);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    for figure in ["learning_curve", "switching_map"] {
        let bytes = std::fs::read(std::path::Path::new(run_arg).join(format!("{figure}.png")))
            .unwrap_or_else(|e| panic!("{figure}.png: {e}"));
        assert_eq!(&bytes[1..4], b"PNG", "{figure}.png");
    }

    // The checkpoint of the finished run is its final policy.
    let checkpoint = json(&run_ok(
        "learner",
        &["eval", "--run", run_arg, "--checkpoint", "--json"],
    ));
    assert_eq!(checkpoint["evaluation"], summary["evaluation"]);
    // The plain text says it with intervals.
    let text = run_ok("learner", &["eval", "--run", run_arg, "--episodes", "20"]);
    assert!(
        text.contains("20 episodes of seed 4: success") && text.contains("±"),
        "{text}"
    );

    // Not a run directory: said plainly.
    let out = run("learner", &["eval", "--run", dir.path().to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is not a run directory"), "{err}");
}
