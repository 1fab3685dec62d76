//! External domains: a Gymnasium environment in Python (`tests/envs/walk.py`, served
//! by `python/metapolicy_env`), stepped by the learner's local workers and by remote
//! workers that each start their own server processes. The Python package's own
//! tests run here too, in the venv this test makes.
//!
//! The walk is deterministic given its seed, so every run below must give the same
//! progress.csv and final parameters: with 1 or 2 local workers, with 2 remote
//! workers, and when a server process dies mid-episode.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use metapolicy_tests::{
    Reaped, final_parameters, free_port, metapolicy_env_python, progress_without_time,
    with_highway_env, workspace,
};

fn config(dir: &Path, name: &str, python: &Path, body: &str) -> PathBuf {
    let walk = workspace().join("tests/envs/walk.py");
    let path = dir.join(format!("{name}.toml"));
    let text = format!(
        "seed = 3\n[domain]\nkind = \"external\"\nenvironment = \"walk\"\ncommand = [{python:?}, {walk:?}]\n\
         [train]\npolicy = \"meta\"\niterations = 4\nbatch_size = 300\n{body}\n\
         [run]\ndir = {:?}\n",
        dir.join(name)
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// `learner ARGS` with `env` set (and the log at warn), its output.
fn learner(args: &[&dyn AsRef<OsStr>], env: &[(&str, &dyn AsRef<OsStr>)]) -> Output {
    let mut command = Command::new(metapolicy_tests::binary("learner"));
    command
        .args(args.iter().map(|a| a.as_ref()))
        .env("RUST_LOG", "warn");
    for (key, value) in env {
        command.env(key, value.as_ref());
    }
    command.output().unwrap()
}

/// [`learner`], asserted to succeed; its stdout.
fn learner_ok(args: &[&dyn AsRef<OsStr>], env: &[(&str, &dyn AsRef<OsStr>)]) -> Vec<u8> {
    let out = learner(args, env);
    assert!(
        out.status.success(),
        "learner {:?}: {}",
        args.iter().map(|a| a.as_ref()).collect::<Vec<_>>(),
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

fn learn(cfg: &Path, env: &[(&str, &str)]) {
    let env: Vec<(&str, &dyn AsRef<OsStr>)> = env
        .iter()
        .map(|(k, v)| (*k, v as &dyn AsRef<OsStr>))
        .collect();
    learner_ok(&[&"--config", &cfg], &env);
}

#[test]
fn the_python_package_passes_its_own_tests() {
    let Some(python) = metapolicy_env_python() else {
        return;
    };
    let out = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(workspace().join("python/tests"))
        .current_dir(workspace().join("python"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pytest:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_run_on_a_python_environment_is_the_same_for_any_workers_and_through_a_crash() {
    let Some(python) = metapolicy_env_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    let one = config(d, "one", &python, "local_workers = 1");
    learn(&one, &[]);
    let reference = (
        progress_without_time(&d.join("one")),
        final_parameters(&d.join("one")),
    );
    assert_eq!(reference.0.len(), 5, "a header and 4 iterations");
    let evaluation = |run: &str| -> serde_json::Value {
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join(run).join("summary.json")).unwrap())
                .unwrap();
        summary["evaluation"].clone()
    };
    let reference_evaluation = evaluation("one");
    assert_eq!(
        reference_evaluation["episodes"], 200,
        "{reference_evaluation}"
    );
    // The walk's measures, averaged over the episodes, the same for every run below.
    assert!(
        !reference_evaluation["measures"]
            .as_array()
            .unwrap()
            .is_empty(),
        "{reference_evaluation}"
    );

    let two = config(d, "two", &python, "local_workers = 2");
    learn(&two, &[]);
    assert_eq!(progress_without_time(&d.join("two")), reference.0);
    assert_eq!(final_parameters(&d.join("two")), reference.1);
    assert_eq!(evaluation("two"), reference_evaluation);

    // A server dies at its 50th step (mid-episode: episodes last 8-18 steps); the
    // episode is run again on a new server and the run does not change.
    let crash = config(d, "crash", &python, "local_workers = 2");
    let marker = d.join("crashed");
    learn(
        &crash,
        &[
            ("WALK_CRASH_MARKER", marker.to_str().unwrap()),
            ("WALK_CRASH_AT", "50"),
        ],
    );
    assert!(marker.exists(), "no server crashed");
    assert_eq!(progress_without_time(&d.join("crash")), reference.0);
    assert_eq!(final_parameters(&d.join("crash")), reference.1);
    assert_eq!(evaluation("crash"), reference_evaluation);

    // Two remote workers, each starting its servers (one per thread), one of which
    // dies mid-episode: the learner gives its episode to a worker again.
    let port = free_port();
    let remote = config(
        d,
        "remote",
        &python,
        &format!("local_workers = 0\n[service]\nlisten = \"127.0.0.1:{port}\"\nmin_workers = 2\n"),
    );
    let marker = d.join("crashed-remote");
    let mut learner = Reaped::spawn(
        "learner",
        &["--config", remote.to_str().unwrap()],
        &[],
        &d.join("learner.log"),
    );
    let url = format!("http://127.0.0.1:{port}");
    let crash_env = [
        ("WALK_CRASH_MARKER", marker.to_str().unwrap()),
        ("WALK_CRASH_AT", "50"),
    ];
    // The workers' operator names the server: a worker never runs the learner's.
    let walk = format!(
        "walk={}",
        serde_json::json!([python, workspace().join("tests/envs/walk.py")])
    );
    let _workers: Vec<Reaped> = (0..2)
        .map(|w| {
            Reaped::spawn(
                "worker",
                &[
                    "--connect",
                    &url,
                    "--threads",
                    "2",
                    "--name",
                    &format!("w{w}"),
                    "--environment",
                    &walk,
                ],
                &crash_env,
                &d.join(format!("worker{w}.log")),
            )
        })
        .collect();
    let status = learner.wait(Duration::from_secs(120));
    assert!(status.success(), "{}", learner.log_text());
    assert!(marker.exists(), "no remote server crashed");
    assert_eq!(progress_without_time(&d.join("remote")), reference.0);
    assert_eq!(final_parameters(&d.join("remote")), reference.1);
    assert_eq!(evaluation("remote"), reference_evaluation);
}

#[test]
fn a_server_that_breaks_the_protocol_is_an_error_naming_the_field() {
    let Some(python) = metapolicy_env_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // Observations beyond the spec's bounds (the walk says [0, 9]).
    let server = dir.path().join("bad.py");
    std::fs::write(
        &server,
        format!(
            "import runpy, sys\nsys.argv = ['walk']\nwalk = runpy.run_path({:?}, run_name='walk')\n\
             import numpy as np, gymnasium as gym\n\
             class Far(walk['Walk']):\n    def reset(self, *, seed=None, options=None):\n        \
             super().reset(seed=seed)\n        return np.array([0.0, 12.0]), {{}}\n\
             from metapolicy_env import serve\nserve(Far, {{'east': lambda env, obs: 0}}, horizon=40)\n",
            workspace().join("tests/envs/walk.py")
        ),
    )
    .unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(
        &cfg,
        format!(
            "[domain]\nkind = \"external\"\ncommand = [{python:?}, {server:?}]\n\
             [train]\npolicy = \"meta\"\niterations = 2\nbatch_size = 100\nlocal_workers = 1\n\
             [run]\ndir = {:?}\n",
            dir.path().join("run")
        ),
    )
    .unwrap();
    let out = metapolicy_tests::run("learner", &["--config", cfg.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("observation.values[1] = 12 is outside the spec's bounds [0, 9]"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    // A reset reply that already ends the episode (issue 19, case 9: it read "action
    // 18446744073709551615 is out of range").
    std::fs::write(
        &server,
        format!(
            "import runpy, sys\nsys.argv = ['walk']\nwalk = runpy.run_path({:?}, run_name='walk')\n\
             from metapolicy_env import server\nplain = server._Session.reset\n\
             def ended(self, seed):\n    plain(self, seed)\n    \
             return self._observation(self.env.unwrapped.p.copy(), {{}}, 0.0, True, False)\n\
             server._Session.reset = ended\n\
             server.serve(walk['Walk'], {{'east': lambda env, obs: 0}}, horizon=40)\n",
            workspace().join("tests/envs/walk.py")
        ),
    )
    .unwrap();
    let out = metapolicy_tests::run("learner", &["--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("answered the reset with an observation that ends the episode"),
        "{err}"
    );
    assert!(!err.contains("out of range"), "{err}");

    // Neither command nor address: the config says so before anything starts.
    std::fs::write(&cfg, "[domain]\nkind = \"external\"\n").unwrap();
    let out = metapolicy_tests::run("learner", &["--config", cfg.to_str().unwrap(), "--check"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("needs `command = [...]`"), "{err}");
}

/// The worked example as a user runs it: configs/highway_meta.toml, with the venv's
/// `python3` first on PATH (an activated venv), on highway-env itself; each of the two
/// local workers starts its own server, and the final evaluation's per-episode
/// measures (collisions, distance) reach summary.json.
#[test]
fn the_highway_example_learns_on_two_local_workers_and_measures_its_episodes() {
    let Some(python) = metapolicy_env_python().and_then(|p| with_highway_env(&p)) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let path = format!(
        "{}:{}",
        python.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    learner_ok(
        &[
            &"--config",
            &workspace().join("configs/highway_meta.toml"),
            &"--set",
            &"train.iterations=2",
            &"--set",
            &"train.batch_size=30",
            &"--set",
            &"train.evaluation_episodes=4",
            &"--set",
            &"compare.baselines=false",
            &"--run-dir",
            &run,
        ],
        &[("PATH", &path)],
    );
    let progress = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    assert_eq!(progress.lines().count(), 3, "{progress}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let evaluation = &summary["evaluation"];
    assert_eq!(evaluation["episodes"], 4);
    let measure = |name: &str| {
        evaluation["measures"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["name"] == name)
            .and_then(|m| m["mean"].as_f64())
            .unwrap_or_else(|| panic!("no measure {name}: {evaluation}"))
    };
    // The example's success is "did not crash": the two must agree, episode by
    // episode, so their means do (names matched to the right values, averaged).
    let crashed = measure("crashed");
    let success = evaluation["success_rate"].as_f64().unwrap();
    assert!(
        (crashed - (1.0 - success)).abs() < 1e-12,
        "collision rate {crashed}, success rate {success}"
    );
    // About 20 m/s for up to 20 s, unless it crashes at once.
    let distance = measure("distance");
    assert!(distance > 20.0 && distance < 1000.0, "distance {distance}");

    // `learner eval` with the run's own seed and episodes replays that evaluation,
    // measures and all, on servers of its own.
    let replay = learner_ok(&[&"eval", &"--json", &"--run", &run], &[("PATH", &path)]);
    let replayed: serde_json::Value = serde_json::from_slice(&replay).unwrap();
    assert_eq!(&replayed["evaluation"], evaluation);
}

/// Without the Python side (no `python3` on PATH at all here), the highway report
/// still writes its report, saying which experiments it skipped and why.
#[test]
fn a_report_whose_environment_cannot_start_skips_it_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("report");
    let empty_path = dir.path().join("bin");
    std::fs::create_dir_all(&empty_path).unwrap();
    learner_ok(
        &[
            &"report",
            &"--quick",
            &"--config",
            &workspace().join("configs/highway/all.toml"),
            &"--out",
            &out_dir,
        ],
        &[("PATH", &empty_path)],
    );
    let report = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    assert!(report.contains("**Skipped**"), "{report}");
    for experiment in ["highway-meta", "highway-new"] {
        assert!(
            report.contains(&format!("- {experiment} (2 run(s) not made): ")),
            "{experiment} not listed: {report}"
        );
    }
    assert!(
        report.contains("python3"),
        "the command is not named: {report}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("report.json")).unwrap())
            .unwrap();
    assert_eq!(json["skipped"].as_array().map(Vec::len), Some(2), "{json}");
}

/// A report whose experiment has a bad domain stops, naming it: only an environment
/// that does not start is skipped.
#[test]
fn a_report_with_a_bad_domain_stops_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("bad.toml"),
        "[domain]\nkind = \"registered\"\nname = \"nowhere\"\n[train]\niterations = 5\n",
    )
    .unwrap();
    let suite = metapolicy_tests::one_experiment_suite(dir.path(), "bad", 1);
    let out = learner(
        &[
            &"report",
            &"--config",
            &suite,
            &"--out",
            &dir.path().join("report"),
        ],
        &[],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no domain `nowhere` is registered"), "{err}");
}
