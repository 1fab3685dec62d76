//! Remote workers over gRPC on 127.0.0.1: a learner with no local workers and two
//! `worker --connect` processes gives the same progress.csv (minus time columns) and
//! final parameters as the local run of the same config and seed.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use metapolicy_tests::{
    binary, car_sd_meta_config, final_parameters, progress_without_time, run_ok,
};

/// A port that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Kills the child when dropped, so a failing test leaves nothing running.
struct Reaped(std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn two_remote_workers_give_the_local_runs_results() {
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("local");
    let cfg = car_sd_meta_config(
        dir.path(),
        "local",
        11,
        "iterations = 15\nlocal_workers = 2",
        &local,
    );
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);

    let port = free_port();
    let remote = dir.path().join("remote");
    let cfg = car_sd_meta_config(
        dir.path(),
        "remote",
        11,
        "iterations = 15\nlocal_workers = 0",
        &remote,
    );
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str(&format!(
        "\n[service]\nlisten = \"127.0.0.1:{port}\"\nmin_workers = 2\n"
    ));
    std::fs::write(&cfg, text).unwrap();

    let mut learner = Reaped(
        Command::new(binary("learner"))
            .args(["--config", cfg.to_str().unwrap()])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = format!("http://127.0.0.1:{port}");
    let workers: Vec<Reaped> = (0..2)
        .map(|i| {
            Reaped(
                Command::new(binary("worker"))
                    .args(["--connect", &url, "--name", &format!("w{i}")])
                    .env("RUST_LOG", "warn")
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        })
        .collect();
    let deadline = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(s) = learner.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the remote run did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "learner exited with {status}");
    drop(workers);
    assert_eq!(
        progress_without_time(&remote),
        progress_without_time(&local)
    );
    assert_eq!(final_parameters(&remote), final_parameters(&local));
}

#[test]
fn workers_without_the_right_token_are_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let run_dir = dir.path().join("auth");
    let cfg = car_sd_meta_config(
        dir.path(),
        "auth",
        1,
        "iterations = 3\nlocal_workers = 0",
        &run_dir,
    );
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    text.push_str(&format!(
        "\n[service]\nlisten = \"127.0.0.1:{port}\"\nmin_workers = 1\ntoken = \"s3cret\"\n"
    ));
    std::fs::write(&cfg, text).unwrap();
    let mut learner = Reaped(
        Command::new(binary("learner"))
            .args(["--config", cfg.to_str().unwrap()])
            .env("RUST_LOG", "warn")
            .env_remove("METAPOLICY_TOKEN")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = format!("http://127.0.0.1:{port}");
    for args in [
        vec!["--connect", &url],
        vec!["--connect", &url, "--token", "guess"],
    ] {
        // The learner may still be loading: the worker retries connections, and exits
        // (non-zero) once the learner answers and refuses it.
        let out = Command::new(binary("worker"))
            .args(&args)
            .env("RUST_LOG", "warn")
            .env_remove("METAPOLICY_TOKEN")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("refused this worker") && err.contains("token"),
            "{args:?}: {err}"
        );
        assert!(
            !err.contains("s3cret"),
            "the token must not be printed: {err}"
        );
    }
    assert!(
        learner.0.try_wait().unwrap().is_none(),
        "the learner keeps waiting for a worker with the token"
    );
    let _worker = Reaped(
        Command::new(binary("worker"))
            .args(["--connect", &url])
            .env("METAPOLICY_TOKEN", "s3cret")
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(s) = learner.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the run with the right token did not finish"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success());
    let resolved = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    assert!(
        !resolved.contains("s3cret"),
        "the token must not be written to the run directory"
    );
}
