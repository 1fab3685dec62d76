//! `learner --config` end to end on Car-SD: the meta-policy learns the composition,
//! the results do not depend on the number of local workers, and a run killed
//! (SIGKILL) or stopped (SIGTERM) and resumed gives the results of an uninterrupted
//! run.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use metapolicy_tests::{
    binary, car_sd_meta_config, final_parameters, progress_without_time, run, run_ok,
};

fn summary(run_dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run_dir.join("summary.json")).unwrap()).unwrap()
}

/// The two runs' progress.csv (less the time columns) and final parameters are equal.
fn assert_same_results(run: &std::path::Path, reference: &std::path::Path) {
    assert_eq!(progress_without_time(run), progress_without_time(reference));
    assert_eq!(final_parameters(run), final_parameters(reference));
}

/// summary.json without its timings.
fn summary_without_time(run_dir: &std::path::Path) -> serde_json::Value {
    let mut s = summary(run_dir);
    for timing in ["seconds", "rollout_seconds", "update_seconds"] {
        s.as_object_mut().unwrap().remove(timing);
    }
    s
}

#[test]
fn meta_policy_reaches_the_goal_in_90_percent_of_episodes_by_iteration_100_on_three_seeds() {
    let dir = tempfile::tempdir().unwrap();
    for seed in 0..3 {
        let run_dir = dir.path().join(format!("seed{seed}"));
        let cfg = car_sd_meta_config(
            dir.path(),
            &format!("s{seed}"),
            seed,
            "iterations = 100\nlocal_workers = 2",
            &run_dir,
        );
        run_ok("learner", &["--config", cfg.to_str().unwrap()]);
        let s = summary(&run_dir);
        let rate = s["evaluation"]["success_rate"].as_f64().unwrap();
        assert_eq!(s["evaluation"]["episodes"], 200);
        assert!(rate >= 0.9, "seed {seed}: final success rate {rate}");
        assert!(
            s["first_iteration_at_90_percent_success"]
                .as_u64()
                .is_some_and(|i| i < 100),
            "seed {seed}: {s}"
        );
        assert_eq!(progress_without_time(&run_dir).len(), 101);
    }
}

/// Rollout workers 1 / 2 / 4 crossed with update threads 1 / 2 / 3 (issue 13): the
/// batch's fixed shards make the bits independent of both.
#[test]
fn results_are_identical_with_one_two_and_four_local_workers_and_any_update_threads() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for (workers, threads) in [(1, 2), (2, 1), (4, 3), (2, 2)] {
        let run_dir = dir.path().join(format!("w{workers}t{threads}"));
        let cfg = car_sd_meta_config(
            dir.path(),
            &format!("w{workers}t{threads}"),
            5,
            &format!("iterations = 20\nlocal_workers = {workers}\nupdate_threads = {threads}"),
            &run_dir,
        );
        run_ok("learner", &["--config", cfg.to_str().unwrap()]);
        runs.push((progress_without_time(&run_dir), final_parameters(&run_dir)));
    }
    assert_eq!(runs[0].0.len(), 21);
    for r in &runs[1..] {
        assert_eq!(r.0, runs[0].0, "progress.csv differs");
        assert_eq!(r.1, runs[0].1, "final parameters differ");
    }
}

fn rows(run_dir: &std::path::Path) -> usize {
    std::fs::read_to_string(run_dir.join("progress.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

/// Starts a run and waits until it has written at least `min_rows` iterations.
fn start_and_wait(
    cfg: &std::path::Path,
    run_dir: &std::path::Path,
    min_rows: usize,
) -> std::process::Child {
    let child = Command::new(binary("learner"))
        .args(["--config", cfg.to_str().unwrap()])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while rows(run_dir) < min_rows {
        assert!(
            Instant::now() < deadline,
            "the run never reached {min_rows} iterations"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child
}

#[test]
fn a_run_killed_and_resumed_matches_the_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let train = "iterations = 40\nlocal_workers = 2\ncheckpoint_every = 3";
    let whole = dir.path().join("whole");
    let cfg = car_sd_meta_config(dir.path(), "whole", 3, train, &whole);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);

    let broken = dir.path().join("broken");
    let cfg = car_sd_meta_config(dir.path(), "broken", 3, train, &broken);
    let mut child = start_and_wait(&cfg, &broken, 8);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let written = rows(&broken);
    assert!(
        written < 40,
        "the run finished before it was killed ({written} rows)"
    );
    run_ok("learner", &["--config", cfg.to_str().unwrap(), "--resume"]);
    assert_same_results(&broken, &whole);
    // The summary counts every iteration, not only the resumed process's.
    assert_eq!(summary_without_time(&broken), summary_without_time(&whole));
}

/// SIGINT writes a checkpoint and exits 75 (stopped before the work was done), and
/// running the same command again, with no flag, continues at the checkpoint's
/// iteration (issue 19, case 3: it started again at iteration 0 without a word)
/// with the results of an uninterrupted run; `--overwrite` starts again.
#[test]
fn sigint_checkpoints_exits_75_and_the_same_command_continues_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let train = "iterations = 40\nlocal_workers = 2\ncheckpoint_every = 50";
    let whole = dir.path().join("whole");
    let cfg = car_sd_meta_config(dir.path(), "whole", 4, train, &whole);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);

    let stopped = dir.path().join("stopped");
    let cfg = car_sd_meta_config(dir.path(), "stopped", 4, train, &stopped);
    let mut child = start_and_wait(&cfg, &stopped, 5);
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = child.wait().unwrap();
    assert_eq!(exit.code(), Some(75), "a stop before the end must exit 75");
    let checkpoint: serde_json::Value = serde_json::from_slice(
        &std::fs::read(stopped.join("checkpoints/latest.json")).expect("a checkpoint"),
    )
    .unwrap();
    let at = checkpoint["iteration"].as_u64().unwrap();
    assert!((5..40).contains(&at), "checkpoint at {at}");
    let out = metapolicy_tests::run("learner", &["--config", cfg.to_str().unwrap()]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("resuming the run from its checkpoint")
            && log.contains(&format!("iteration={at}")),
        "the rerun did not say it resumed at {at}:\n{log}"
    );
    assert_same_results(&stopped, &whole);
    assert_eq!(summary_without_time(&stopped), summary_without_time(&whole));

    // Asked to, it starts again from iteration 0 (to the same results).
    let out = metapolicy_tests::run(
        "learner",
        &["--config", cfg.to_str().unwrap(), "--overwrite"],
    );
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !log.contains("resuming"), "{log}");
    assert_same_results(&stopped, &whole);
}

#[test]
fn the_new_policy_baseline_improves_over_its_start() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("new");
    let cfg = dir.path().join("new.toml");
    std::fs::write(
        &cfg,
        format!("seed = 0\n[domain]\nkind = \"car-sd\"\nslip = [0.0, 0.05]\nsteer_bias_deg = 30.0\n[train]\npolicy = \"new\"\niterations = 100\n[run]\ndir = {run_dir:?}\n"),
    )
    .unwrap();
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);
    let text = std::fs::read_to_string(run_dir.join("progress.csv")).unwrap();
    let returns: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let first: f64 = returns[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = returns[90..].iter().sum::<f64>() / 10.0;
    assert!(
        last > first + 1.0,
        "average return of the first 10 iterations {first}, of the last 10 {last}"
    );
}

#[test]
fn bad_configs_name_the_key_or_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("bad");
    for (train, expected) in [
        ("iteratons = 5", "iteratons"),
        ("discount = 1.5", "train.discount"),
        ("checkpoint_every = 0", "train.checkpoint_every"),
        ("network = \"lstm\"", "lstm"),
        ("iterations = \"many\"", "invalid type"),
    ] {
        let cfg = car_sd_meta_config(dir.path(), "bad", 0, train, &run_dir);
        let out = run("learner", &["--config", cfg.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{train}: {err}");
        assert!(
            err.contains(expected) && err.contains("bad.toml"),
            "{train}: {err}"
        );
    }
    // A basis policy file for another domain (a Hybrid LQR controller on Car-SD).
    let lqr = dir.path().join("lqr");
    let hybrid = metapolicy_tests::workspace().join("configs/hybrid.toml");
    run_ok(
        "learner",
        &[
            "train-basis",
            "--config",
            hybrid.to_str().unwrap(),
            "--out",
            lqr.to_str().unwrap(),
        ],
    );
    let cfg = dir.path().join("mismatch.toml");
    std::fs::write(
        &cfg,
        format!(
            "[domain]\nkind = \"car-sd\"\n[basis]\nfiles = [{:?}]\n[run]\ndir = {run_dir:?}\n",
            lqr.join("hybrid-lqr-0.policy.json")
        ),
    )
    .unwrap();
    let out = run("learner", &["--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("hybrid-lqr-0") && err.contains("does not fit domain `car-sd`"),
        "{err}"
    );
    let cfg = dir.path().join("missing.toml");
    std::fs::write(&cfg, format!("[domain]\nkind = \"car-sd\"\n[basis]\nfiles = [\"nowhere.policy.json\"]\n[run]\ndir = {run_dir:?}\n")).unwrap();
    let out = run("learner", &["--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nowhere.policy.json"), "{err}");
}

/// A checkpoint that disagrees with progress.csv or holds impossible values is an
/// error naming the checkpoint, never a silent divergence or a panic (issue 12,
/// case 4).
#[test]
fn a_checkpoint_that_disagrees_with_progress_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let train = "iterations = 10\nlocal_workers = 2\ncheckpoint_every = 5";
    let cfg = car_sd_meta_config(dir.path(), "tampered", 1, train, &run_dir);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);
    let checkpoint = run_dir.join("checkpoints/latest.json");
    let progress = run_dir.join("progress.csv");
    let (good_checkpoint, good_progress) = (
        std::fs::read_to_string(&checkpoint).unwrap(),
        std::fs::read_to_string(&progress).unwrap(),
    );
    // Edited without re-signing: each case must also fail its checksum, so the
    // checksum is removed to reach the check that names the inconsistency.
    let json = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(&good_checkpoint).unwrap();
        v.as_object_mut().unwrap().remove("checksum");
        f(&mut v);
        v.to_string()
    };
    let short: String = good_progress
        .lines()
        .take(4)
        .map(|l| format!("{l}\n"))
        .collect();
    let cases: [(String, String, &str); 5] = [
        (
            good_checkpoint.clone(),
            short,
            "progress.csv holds only 3 rows",
        ),
        (
            json(&|v| v["elapsed_seconds"] = (-5.0).into()),
            good_progress.clone(),
            "negative or non-finite seconds",
        ),
        (
            json(&|v| v["env_steps"] = u64::MAX.into()),
            good_progress.clone(),
            "env steps",
        ),
        (
            json(&|v| v["iteration"] = 11.into()),
            good_progress.clone(),
            "past the config's 10",
        ),
        (
            json(&|v| v["baseline"]["coefficients"] = serde_json::json!([0.5, 0.5])),
            good_progress.clone(),
            "a baseline of 2 coefficients",
        ),
    ];
    for (c, p, expected) in cases {
        std::fs::write(&checkpoint, c).unwrap();
        std::fs::write(&progress, p).unwrap();
        let out = run("learner", &["--config", cfg.to_str().unwrap(), "--resume"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{expected}: {err}");
        assert!(
            err.contains(expected) && err.contains("latest.json") && !err.contains("panicked"),
            "{expected}: {err}"
        );
    }
    // A changed digit in a weight (checksum), and in a row the checkpoint covers.
    let mut v: serde_json::Value = serde_json::from_str(&good_checkpoint).unwrap();
    let weight = v["params"][3].as_f64().unwrap();
    v["params"][3] = (weight * 1.000001).into();
    let mut row_changed: Vec<String> = good_progress.lines().map(String::from).collect();
    // One more digit on the row's last number (SamplesPerSecond): still a number.
    row_changed[2].push('1');
    let cases = [
        (
            v.to_string(),
            good_progress.clone(),
            "checksum",
            "latest.json",
        ),
        (
            good_checkpoint.clone(),
            row_changed.join("\n") + "\n",
            "are not those the checkpoint recorded",
            "progress.csv",
        ),
    ];
    for (c, p, expected, file) in cases {
        std::fs::write(&checkpoint, c).unwrap();
        std::fs::write(&progress, p).unwrap();
        let out = run("learner", &["--config", cfg.to_str().unwrap(), "--resume"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{expected}: {err}");
        assert!(
            err.contains(expected) && err.contains(file),
            "{expected}: {err}"
        );
    }
    // Untouched, it resumes (at the end: nothing left to do).
    std::fs::write(&checkpoint, &good_checkpoint).unwrap();
    std::fs::write(&progress, &good_progress).unwrap();
    run_ok("learner", &["--config", cfg.to_str().unwrap(), "--resume"]);
}

/// Sends SIGTERM, asserts the exit of a stop before the work was done (75), and
/// returns how long the learner took.
fn terminate(learner: &mut metapolicy_tests::Reaped) -> Duration {
    let signalled = Instant::now();
    learner.signal("TERM");
    let status = learner.wait(Duration::from_secs(60));
    assert_eq!(status.code(), Some(75), "{}", learner.log_text());
    signalled.elapsed()
}

/// A signal while the first run makes its basis policies (issue 12, case 6) ends
/// the learner within a few seconds, exit 75, with nothing half-made: no cached
/// policies, no summary or policy of an untrained run.
#[test]
fn a_signal_during_basis_training_stops_it_at_once_and_leaves_nothing_half_made() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cache = dir.path().join("cache");
    let cfg = dir.path().join("fresh.toml");
    std::fs::write(
        &cfg,
        format!(
            "seed = 0\n[domain]\nkind = \"car-sd\"\n[basis.q_lambda]\nseed = 1\n[train]\npolicy = \"meta\"\niterations = 5\n[run]\ndir = {run_dir:?}\nbasis_cache = {cache:?}\n"
        ),
    )
    .unwrap();
    let log = dir.path().join("learner.log");
    let mut learner =
        metapolicy_tests::Reaped::spawn("learner", &["--config", cfg.to_str().unwrap()], &[], &log);
    let deadline = Instant::now() + Duration::from_secs(30);
    while !learner.log_text().contains("training basis policies") {
        assert!(Instant::now() < deadline, "{}", learner.log_text());
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    let took = terminate(&mut learner);
    assert!(took < Duration::from_secs(5), "took {took:?} to stop");
    for file in ["summary.json", "policy.json", "checkpoints/latest.json"] {
        assert!(!run_dir.join(file).exists(), "{file} was written");
    }
    let cached_index = std::fs::read_dir(&cache)
        .unwrap()
        .filter_map(|e| e.ok())
        .any(|e| e.path().join("policies.txt").exists());
    assert!(!cached_index, "a half-made basis set was cached");
}

/// SIGTERM in the middle of a long iteration (issue 12, case 3) is honoured within
/// a second or two, not when the iteration ends: the iteration is dropped and the
/// state before it checkpointed (iteration 0, no rows).
#[test]
fn sigterm_mid_iteration_is_honoured_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("long");
    // 4M steps: several seconds of rollouts on 2 cores (20,000 steps take ~50 ms).
    let train = "iterations = 3\nbatch_size = 4000000\nlocal_workers = 2";
    let cfg = car_sd_meta_config(dir.path(), "long", 2, train, &run_dir);
    let log = dir.path().join("long.log");
    let mut learner =
        metapolicy_tests::Reaped::spawn("learner", &["--config", cfg.to_str().unwrap()], &[], &log);
    let deadline = Instant::now() + Duration::from_secs(60);
    while !run_dir.join("progress.csv").exists() {
        assert!(Instant::now() < deadline, "{}", learner.log_text());
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1000));
    let took = terminate(&mut learner);
    assert!(took < Duration::from_secs(3), "took {took:?} to stop");
    let checkpoint: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("checkpoints/latest.json")).unwrap())
            .unwrap();
    assert_eq!(checkpoint["iteration"], 0, "{checkpoint}");
    assert_eq!(rows(&run_dir), 0);
}

/// SIGTERM during a TRPO update (issue 12, case 3) is honoured between two
/// products, not when the update ends: the iteration is dropped (its baseline refit
/// too), and the resumed run matches an uninterrupted one. The signal follows the
/// learner's debug line for the update; wide layers make the update last ~0.6 s
/// (measured 0.60-0.63 s per update against 0.03 s of rollouts).
#[test]
fn sigterm_mid_update_is_honoured_at_once_and_the_run_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let train = "iterations = 2\nbatch_size = 10000\nhidden_sizes = [128, 128]\nlocal_workers = 2";
    let whole = dir.path().join("whole");
    let cfg = car_sd_meta_config(dir.path(), "whole", 6, train, &whole);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);

    let stopped = dir.path().join("stopped");
    let cfg = car_sd_meta_config(dir.path(), "stopped", 6, train, &stopped);
    let log = dir.path().join("stopped.log");
    let debug = [("RUST_LOG", "info,metapolicy_learner::run::training=debug")];
    let mut learner = metapolicy_tests::Reaped::spawn(
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &debug,
        &log,
    );
    let deadline = Instant::now() + Duration::from_secs(120);
    // The second iteration's update has begun (its first product takes longer than
    // the 5 ms this polls at).
    while !learner.log_text().contains("updating iteration=1") {
        assert!(Instant::now() < deadline, "{}", learner.log_text());
        std::thread::sleep(Duration::from_millis(5));
    }
    let took = terminate(&mut learner);
    let text = learner.log_text();
    assert!(text.contains("stopping on a signal mid-update"), "{text}");
    assert!(took < Duration::from_secs(3), "took {took:?} to stop");
    assert_eq!(rows(&stopped), 1);
    eprintln!("stopped mid-update in {took:?}");
    run_ok("learner", &["--config", cfg.to_str().unwrap(), "--resume"]);
    assert_same_results(&stopped, &whole);
}
