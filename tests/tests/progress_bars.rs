//! Progress on a terminal (issue 15): under a pseudo-terminal (util-linux `script`)
//! a run shows a labelled bar of its iterations with the per-iteration log line at
//! debug level, basis training a bar per policy, and `report` an overall bar with
//! runs done and an ETA above a labelled bar per run; without a terminal the same
//! progress is in the log.

use std::path::Path;
use std::process::Command;

use metapolicy_tests::{binary, car_sd_meta_config};

/// What `learner args...` wrote to a pseudo-terminal (escape sequences and all),
/// or `None` without `script`.
fn on_a_terminal(args: &[&str], dir: &Path) -> Option<String> {
    if !Path::new("/usr/bin/script").exists() {
        eprintln!("SKIPPED: no util-linux `script` to give the learner a terminal");
        return None;
    }
    let quote = |s: &str| format!("'{}'", s.replace('\'', r"'\''"));
    let mut line = quote(binary("learner").to_str().unwrap());
    for a in args {
        line.push(' ');
        line.push_str(&quote(a));
    }
    // The terminal stays open a moment after the learner exits: script copies what
    // is left in it only while its child lives (seen without this: a typescript cut
    // mid-line although the learner exited 0).
    line = format!("{line}; rc=$?; sleep 0.5; exit $rc");
    let typescript = dir.join("typescript");
    // script's stdin stays open (and silent) until the learner is done.
    let mut child = Command::new("script")
        .args(["-q", "-f", "-e", "-c", &line, typescript.to_str().unwrap()])
        .env_remove("RUST_LOG")
        .env_remove("METAPOLICY_PROGRESS")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("running script");
    let stdin = child.stdin.take();
    let status = child.wait().expect("waiting for script");
    drop(stdin);
    let text = std::fs::read_to_string(&typescript).unwrap_or_default();
    assert!(status.success(), "{text}");
    Some(text)
}

#[test]
fn a_run_on_a_terminal_shows_a_labelled_bar_and_keeps_iteration_lines_at_debug() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let cfg = car_sd_meta_config(
        dir.path(),
        "barred",
        4,
        "iterations = 12\nlocal_workers = 1",
        &run,
    );
    let Some(text) = on_a_terminal(&["--config", cfg.to_str().unwrap()], dir.path()) else {
        return;
    };
    assert!(text.contains("barred seed 4 ["), "{text}");
    // The bar moved (indicatif redraws at most every few ms, so which counts are
    // drawn before the finished bar is cleared depends on the machine's speed).
    assert!(
        (1..=12).any(|k| text.contains(&format!("] {k}/12"))),
        "{text}"
    );
    assert!(text.contains("success"), "{text}");
    assert!(
        !text.contains("mean_kl"),
        "a per-iteration line at info level under the bar:\n{text}"
    );
    assert!(text.contains("run finished"), "{text}");

    // Without a terminal: no bar, the iterations in the log.
    let plain = Command::new(binary("learner"))
        .args(["--config", cfg.to_str().unwrap(), "--overwrite"])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(plain.status.success());
    let log = String::from_utf8_lossy(&plain.stderr);
    assert_eq!(log.matches("mean_kl").count(), 12, "{log}");
    assert!(!log.contains("barred seed 4 ["), "{log}");
}

#[test]
fn basis_training_shows_a_bar_per_policy() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("basis.toml");
    // Few episodes: the bars are the point, not the policies.
    std::fs::write(
        &cfg,
        "seed = 0\n[domain]\nkind = \"car-sd\"\n[basis]\nkind = \"rbf-q\"\nevaluation_episodes = 10\n[basis.q_lambda]\nepisodes = 40\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let Some(text) = on_a_terminal(
        &[
            "train-basis",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    ) else {
        return;
    };
    for name in ["car-sd-d1", "car-sd-d2"] {
        assert!(text.contains(&format!("basis {name} [")), "{text}");
    }
    assert!(text.contains("/40 episodes"), "{text}");
}

#[test]
fn a_report_on_a_terminal_shows_runs_done_with_an_eta_and_a_bar_per_run() {
    let dir = tempfile::tempdir().unwrap();
    let scratch = dir.path().join("unused-run");
    car_sd_meta_config(
        dir.path(),
        "short",
        0,
        "iterations = 8\nlocal_workers = 1",
        &scratch,
    );
    let suite = metapolicy_tests::one_experiment_suite(dir.path(), "short", 3);
    let out = dir.path().join("report");
    let args = [
        "report",
        "--config",
        suite.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
    ];
    let Some(text) = on_a_terminal(&args, dir.path()) else {
        return;
    };
    for seed in 0..3 {
        assert!(text.contains(&format!("short seed {seed} [")), "{text}");
    }
    // Drawn at most 20 times a second, so not every count need show; it starts at
    // 0 with no ETA yet, counts up, and the report says when it is done.
    assert!(text.contains("] 0/3 runs  ETA ?"), "{text}");
    assert!(
        text.contains("] 1/3 runs  ETA") || text.contains("] 2/3 runs  ETA"),
        "{text}"
    );
    assert!(text.contains("report written"), "{text}");
    assert!(!text.contains("mean_kl"), "{text}");
    // Nothing else in the log but what a user needs: no renderer warnings.
    assert!(!text.contains("WARN"), "{text}");

    // Again: every run is reused, and the bar starts at 3 of 3.
    let again = on_a_terminal(&args, dir.path()).unwrap();
    assert!(again.contains("] 3/3 runs  ETA 0s"), "{again}");
    assert!(!again.contains("short seed 0 ["), "{again}");
}
