//! A stop is honoured in every phase (issue 19, case 4): SIGTERM makes the learner
//! exit 75 within 5 s (the target is 2 s; each test prints its latency) while an
//! environment server starts, in a training episode of ten million steps, in the
//! final evaluation's, in the update of a network near the file limit and while its
//! checkpoint is read back; and a SIGKILLed learner leaves no server behind (case 5).
//! Before, a 10^7-step evaluation took 40-68 s to stop, a starting server was waited
//! for up to its `timeout_seconds` (86,400 allowed) and the large network 16.5 s.

use std::path::Path;
use std::time::{Duration, Instant};

use metapolicy_tests::{Reaped, metapolicy_env_python, workspace};

/// Sends SIGTERM and waits: the learner must exit 75 (stopped before its work was
/// done) within 5 s. Returns how long it took.
fn stop_within_5_s(learner: &mut Reaped, phase: &str) -> Duration {
    let signalled = Instant::now();
    learner.signal("TERM");
    let status = learner.wait(Duration::from_secs(30));
    let took = signalled.elapsed();
    eprintln!("{phase}: stopped {took:?} after SIGTERM");
    assert_eq!(status.code(), Some(75), "{phase}:\n{}", learner.log_text());
    assert!(
        took < Duration::from_secs(5),
        "{phase}: {took:?} to stop:\n{}",
        learner.log_text()
    );
    took
}

/// A learner on `config` (its text written to `dir/<name>.toml`), with `env` and the
/// marker its processes carry in their environment.
fn learner(dir: &Path, name: &str, config: &str, env: &[(&str, &str)]) -> Reaped {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, config).unwrap();
    let marker = dir.to_string_lossy().into_owned();
    let mut env = env.to_vec();
    env.push(("STOPS_TEST_MARKER", marker.as_str()));
    Reaped::spawn(
        "learner",
        &["--config", path.to_str().unwrap()],
        &env,
        &dir.join(format!("{name}.log")),
    )
}

/// Waits until `n` processes carry `dir`'s marker (the learner and its servers).
fn wait_for_processes(dir: &Path, n: usize, learner: &mut Reaped) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while processes_marked(dir).len() < n {
        assert!(
            Instant::now() < deadline && learner.running(),
            "{n} processes never ran:\n{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pids whose environment holds this test's marker for `dir`, but for the test.
fn processes_marked(dir: &Path) -> Vec<u32> {
    let needle = format!("STOPS_TEST_MARKER={}", dir.display());
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| *pid != std::process::id())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/environ"))
                .is_ok_and(|env| env.split(|b| *b == 0).any(|kv| kv == needle.as_bytes()))
        })
        .collect()
}

/// A server that never says it listens (`sleep`), with a 300 s start-up timeout.
fn starting_server(dir: &Path) -> String {
    format!(
        "seed = 3\n[domain]\nkind = \"external\"\ncommand = [\"sleep\", \"600\"]\n\
         timeout_seconds = 300\n[train]\npolicy = \"new\"\nlocal_workers = 2\n\
         [run]\ndir = {:?}\n",
        dir.join("run")
    )
}

#[test]
fn a_stop_is_honoured_while_an_environment_server_starts() {
    let dir = tempfile::tempdir().unwrap();
    let mut learner = learner(dir.path(), "starting", &starting_server(dir.path()), &[]);
    wait_for_processes(dir.path(), 2, &mut learner);
    std::thread::sleep(Duration::from_millis(500));
    stop_within_5_s(&mut learner, "a server starting");
    assert!(processes_marked(dir.path()).is_empty(), "a server was left");
}

/// A SIGKILLed learner leaves no environment server behind: a server that watches
/// nothing (one still starting) dies with it. Before, it lived on with PPID 1, and
/// every restart by a supervisor leaked one server per rollout thread.
#[test]
fn no_server_outlives_a_sigkilled_learner() {
    let dir = tempfile::tempdir().unwrap();
    let mut learner = learner(dir.path(), "killed", &starting_server(dir.path()), &[]);
    wait_for_processes(dir.path(), 2, &mut learner);
    learner.signal("KILL");
    learner.wait(Duration::from_secs(10));
    let killed = Instant::now();
    while !processes_marked(dir.path()).is_empty() {
        assert!(
            killed.elapsed() < Duration::from_secs(5),
            "servers outlived the learner: {:?}",
            processes_marked(dir.path())
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    eprintln!("no server left {:?} after the SIGKILL", killed.elapsed());
}

/// The walk of `tests/envs/walk.py` with a horizon of 10^7 steps, its episodes
/// endless once `endless` exists.
fn long_walk(dir: &Path, python: &Path, train: &str) -> String {
    let walk = workspace().join("tests/envs/walk.py");
    format!(
        "seed = 3\n[domain]\nkind = \"external\"\ncommand = [{python:?}, {walk:?}]\n\
         horizon = 10000000\n[train]\npolicy = \"meta\"\nlocal_workers = 2\n{train}\n\
         [run]\ndir = {:?}\n",
        dir.join("run")
    )
}

#[test]
fn a_stop_is_honoured_in_a_ten_million_step_training_episode() {
    let Some(python) = metapolicy_env_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let endless = dir.path().join("endless");
    std::fs::write(&endless, "").unwrap();
    let endless = endless.to_string_lossy().into_owned();
    let config = long_walk(dir.path(), &python, "iterations = 5\nbatch_size = 300");
    let env = [
        ("WALK_HORIZON", "10000000"),
        ("WALK_ENDLESS_MARKER", endless.as_str()),
    ];
    let mut learner = learner(dir.path(), "training", &config, &env);
    // The learner and its two rollout threads' servers, stepping.
    wait_for_processes(dir.path(), 3, &mut learner);
    std::thread::sleep(Duration::from_millis(1500));
    stop_within_5_s(&mut learner, "a 10^7-step training episode");
}

#[test]
fn a_stop_is_honoured_in_a_ten_million_step_final_evaluation() {
    let Some(python) = metapolicy_env_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let endless = dir.path().join("endless");
    let marker = endless.to_string_lossy().into_owned();
    let config = long_walk(
        dir.path(),
        &python,
        "iterations = 1\nbatch_size = 100\nevaluation_episodes = 100000",
    );
    let env = [
        ("WALK_HORIZON", "10000000"),
        ("WALK_ENDLESS_MARKER", marker.as_str()),
    ];
    let mut learner = learner(dir.path(), "evaluation", &config, &env);
    // The one iteration is done: the final evaluation has begun, and from now on
    // its episodes never end.
    let progress = dir.path().join("run/progress.csv");
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(&progress).map_or(0, |t| t.lines().count()) < 2 {
        assert!(
            Instant::now() < deadline && learner.running(),
            "{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::fs::write(&endless, "").unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    stop_within_5_s(&mut learner, "a 10^7-step final evaluation");
    assert!(
        !dir.path().join("run/summary.json").exists(),
        "a stopped evaluation wrote a summary"
    );
}

/// A new-policy Car-SD run of a GRU of 1,600 units: 7.8 M parameters, a 164 MB
/// checkpoint (the file limit is 256 MiB).
fn large_network(dir: &Path) -> String {
    format!(
        "seed = 0\n[domain]\nkind = \"car-sd\"\n[train]\npolicy = \"new\"\n\
         network = \"gru\"\ngru_hidden = 1600\niterations = 50\nbatch_size = 300\n\
         local_workers = 2\n[run]\ndir = {:?}\n",
        dir.join("run")
    )
}

/// Waits for `line` in the learner's log.
fn wait_for_log(learner: &mut Reaped, line: &str) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !learner.log_text().contains(line) {
        assert!(
            Instant::now() < deadline && learner.running(),
            "never logged {line:?}:\n{}",
            learner.log_text()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A large network's TRPO update (a pass over the batch takes seconds) ends at its
/// next step and its checkpoint is written at once; read back on the rerun, it is
/// not written again when a stop comes while it loads.
#[test]
fn a_stop_is_honoured_in_a_large_networks_update_and_while_its_checkpoint_loads() {
    let dir = tempfile::tempdir().unwrap();
    let config = large_network(dir.path());
    let env = [("RUST_LOG", "info,metapolicy_learner::run=debug")];
    let mut learner = learner(dir.path(), "large", &config, &env);
    wait_for_log(&mut learner, "updating");
    std::thread::sleep(Duration::from_millis(1000));
    stop_within_5_s(&mut learner, "a 7.8 M-parameter GRU's update");
    let checkpoint = dir.path().join("run/checkpoints/latest.json");
    let written = std::fs::metadata(&checkpoint).unwrap();
    assert!(written.len() > 150_000_000, "{} bytes", written.len());
    assert!(
        !dir.path().join("run/policy.json").exists(),
        "a stopped run wrote its policy.json"
    );

    let mut rerun = self::learner(dir.path(), "large-again", &config, &env);
    wait_for_log(&mut rerun, "reading the checkpoint");
    stop_within_5_s(&mut rerun, "reading a 164 MB checkpoint");
    assert!(
        rerun
            .log_text()
            .contains("resuming the run from its checkpoint"),
        "{}",
        rerun.log_text()
    );
    let again = std::fs::metadata(&checkpoint).unwrap();
    assert_eq!(
        again.modified().unwrap(),
        written.modified().unwrap(),
        "the checkpoint read back was written again"
    );
}
