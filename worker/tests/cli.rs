//! `worker simulate`: one JSON object per step, and clear errors for bad input.

use std::io::Write;
use std::process::{Command, Stdio};

fn configs() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn simulate(args: &[&str], stdin: Option<&str>) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_worker"))
        .arg("simulate")
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.unwrap_or("").as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

fn lines(stdout: &str) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn prints_the_reset_and_one_line_per_action() {
    let rccar = configs().join("rccar.toml");
    let (code, out, err) = simulate(
        &["--domain", rccar.to_str().unwrap(), "--actions", "5,5,8"],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let l = lines(&out);
    assert_eq!(l.len(), 4);
    assert_eq!(l[0]["t"], 0);
    assert_eq!(l[0]["state"], serde_json::json!([0.0, 0.0, 0.0, 0.0]));
    assert_eq!(l[1]["action"], 5);
    assert_eq!(l[1]["reward"], -1.0);
    assert!((l[1]["state"][2].as_f64().unwrap() - 0.01).abs() < 1e-15);
    assert_eq!(l[3]["terminated"], false);
}

#[test]
fn reads_actions_from_stdin_and_the_same_seed_gives_the_same_lines() {
    let sd = configs().join("car_sd.toml");
    let actions = "5\n5\n8\n2\n";
    let (code, a, err) = simulate(
        &["--domain", sd.to_str().unwrap(), "--seed", "9"],
        Some(actions),
    );
    assert_eq!(code, 0, "{err}");
    let (_, b, _) = simulate(
        &["--domain", sd.to_str().unwrap(), "--seed", "9"],
        Some(actions),
    );
    let (_, c, _) = simulate(
        &["--domain", sd.to_str().unwrap(), "--seed", "10"],
        Some(actions),
    );
    assert_eq!(lines(&a).len(), 5);
    assert_eq!(a, b);
    assert_ne!(a, c, "the start jitter depends on the seed");
}

#[test]
fn continuous_actions_drive_hybrid_control() {
    let h = configs().join("hybrid.toml");
    let (code, out, err) = simulate(
        &[
            "--domain",
            h.to_str().unwrap(),
            "--actions",
            "0.5,0.5;0.1,0",
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let l = lines(&out);
    assert_eq!(l.len(), 3);
    assert_eq!(l[0]["state"], serde_json::json!([-9.0, -9.0]));
}

#[test]
fn bad_actions_are_errors_naming_where_they_came_from() {
    let rccar = configs().join("rccar.toml");
    let r = rccar.to_str().unwrap();
    let (code, out, err) = simulate(&["--domain", r], Some("4\n9\n4\n"));
    assert_eq!(code, 1);
    assert!(
        err.contains("stdin line 2") && err.contains("action 9 is out of range 0..9"),
        "{err}"
    );
    assert_eq!(
        lines(&out).len(),
        2,
        "the steps before the bad action are printed"
    );
    let (code, _, err) = simulate(&["--domain", r, "--actions", "1,x"], None);
    assert_eq!(code, 1);
    assert!(
        err.contains("--actions item 2") && err.contains("whole number"),
        "{err}"
    );
    let (code, _, err) = simulate(&["--domain", r, "--actions", "-1"], None);
    assert_eq!(code, 1);
    assert!(err.contains("negative"), "{err}");
    let h = configs().join("hybrid.toml");
    let (code, _, err) = simulate(
        &["--domain", h.to_str().unwrap(), "--actions", "0.1,nan"],
        None,
    );
    assert_eq!(code, 1);
    assert!(err.contains("non-finite"), "{err}");
    assert!(!err.contains("panicked"));
}

#[test]
fn actions_after_the_end_of_the_episode_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("short.toml");
    std::fs::write(&cfg, "[domain]\nkind = \"rccar\"\nhorizon = 2\n").unwrap();
    let (code, out, err) = simulate(
        &["--domain", cfg.to_str().unwrap(), "--actions", "4,4,4"],
        None,
    );
    assert_eq!(code, 1);
    assert!(err.contains("already ended at step 2"), "{err}");
    let l = lines(&out);
    assert_eq!(l[2]["truncated"], true);
}

#[test]
fn a_bad_domain_file_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[domain]\nkind = \"car-sd\"\nslip_radus = 1.0\n").unwrap();
    let (code, _, err) = simulate(&["--domain", cfg.to_str().unwrap(), "--actions", "4"], None);
    assert_eq!(code, 1);
    assert!(
        err.contains("slip_radus") && err.contains("bad.toml"),
        "{err}"
    );
}

/// A program drives `worker simulate` over a pipe: each step's line arrives before
/// the next action is sent (line-flushed output), and `reset [SEED]` starts another
/// episode, the same as a fresh process with that seed.
#[test]
fn simulate_can_be_driven_step_by_step_over_a_pipe_with_resets() {
    use std::io::BufRead;
    let rccar = configs().join("rccar.toml");
    let r = rccar.to_str().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(["simulate", "--domain", r, "--seed", "1"])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut next = || {
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        serde_json::from_str::<serde_json::Value>(&line).unwrap()
    };
    assert_eq!(next()["t"], 0);
    // The pipe stays open: the line must come without the program exiting.
    writeln!(stdin, "4").unwrap();
    stdin.flush().unwrap();
    assert_eq!(next()["t"], 1);
    writeln!(stdin, "reset 3").unwrap();
    stdin.flush().unwrap();
    let reset = next();
    let (_, fresh, _) = simulate(&["--domain", r, "--seed", "3", "--actions", ""], None);
    assert_eq!(reset, lines(&fresh)[0]);
    writeln!(stdin, "reset").unwrap();
    stdin.flush().unwrap();
    let (_, seed_4, _) = simulate(&["--domain", r, "--seed", "4", "--actions", ""], None);
    assert_eq!(
        next(),
        lines(&seed_4)[0],
        "reset without a seed takes the next one"
    );
    writeln!(stdin, "reset x").unwrap();
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("stdin line 4") && err.contains("whole number"),
        "{err}"
    );
}
