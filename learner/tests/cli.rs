//! The `learner` command line: its errors name the problem and it never panics.

use std::process::Command;

fn learner(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn train_basis_reports_bad_configs_by_key_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    for (text, expected) in [
        ("[domain]\nkind = \"car-sd\"\nhorizn = 5\n", "horizn"),
        (
            "[domain]\nkind = \"car-sd\"\nhorizon = -5\n",
            "domain.horizon",
        ),
        (
            "[domain]\nkind = \"hybrid\"\nu_max = \"big\"\n",
            "invalid type",
        ),
        (
            "[domain]\nkind = \"rccar\"\n",
            "no basis-policy recipe for `rccar`",
        ),
        ("[domain\n", "line 1"),
    ] {
        let cfg = write(dir.path(), "bad.toml", text);
        let o = learner(&["train-basis", "--config", &cfg, "--out", out]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{text}: {stderr}");
        assert!(
            stderr.contains(expected) && stderr.contains("bad.toml"),
            "{text}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let o = learner(&[
        "train-basis",
        "--config",
        "/no/such/file.toml",
        "--out",
        out,
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("/no/such/file.toml") && stderr.contains("No such file"),
        "{stderr}"
    );
}

#[test]
fn train_basis_writes_loadable_policies_and_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(
        dir.path(),
        "h.toml",
        "seed = 3\n[domain]\nkind = \"hybrid\"\nmodels = 6\n[basis]\nkind = \"lqr\"\nevaluation_episodes = 20\n",
    );
    let out = dir.path().join("out");
    let o = learner(&[
        "train-basis",
        "--config",
        &cfg,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["policies"].as_array().unwrap().len(), 6);
    for i in 0..6 {
        let file = out.join(format!("hybrid-lqr-{i}.policy.json"));
        let loaded = metapolicy_common::policies::file::PolicyFile::load(&file).unwrap();
        assert_eq!(loaded.policy.kind(), "lqr");
    }
}

#[test]
fn sigterm_while_waiting_for_workers_is_a_clean_stop() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = write(
        dir.path(),
        "remote.toml",
        &format!(
            "[domain]\nkind = \"car-sd\"\n[train]\npolicy = \"new\"\nlocal_workers = 0\n[service]\nlisten = \"127.0.0.1:0\"\n[run]\ndir = {run_dir:?}\n"
        ),
    );
    let child = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["--config", &cfg])
        .env("RUST_LOG", "info")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it says it is waiting, then stop it.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        let log = std::fs::read_to_string(run_dir.join("config.toml")).is_ok();
        if log || std::time::Instant::now() > deadline {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{err}");
    assert!(err.contains("waiting for remote workers"), "{err}");
    assert!(
        err.contains("stopped by a signal while waiting for workers"),
        "{err}"
    );
}
