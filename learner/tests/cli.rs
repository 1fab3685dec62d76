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
        let loaded = common::policies::file::PolicyFile::load(&file).unwrap();
        assert_eq!(loaded.policy.kind(), "lqr");
    }
}
