//! The command line a researcher sweeps with: `--seed`, `--set KEY=VALUE`, `--run-dir`,
//! `--check`, and run directories that never lose work (`--overwrite`).

use std::path::Path;

use metapolicy_tests::{car_sd_meta_config, progress_without_time, run, run_ok};

fn stderr_of(args: &[&str]) -> String {
    let out = run("learner", args);
    assert!(!out.status.success(), "expected a failure of {args:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn resolved(run_dir: &Path) -> toml::Table {
    std::fs::read_to_string(run_dir.join("config.toml"))
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn set_seed_and_run_dir_override_the_file_typed_and_checked_like_it() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("from-file");
    let cfg = car_sd_meta_config(dir.path(), "c", 0, "iterations = 3", &run_dir);
    let cfg = cfg.to_str().unwrap();
    let elsewhere = dir.path().join("elsewhere");
    // --check prints the resolved config with the overrides, and writes nothing.
    let printed = run_ok(
        "learner",
        &[
            "--config",
            cfg,
            "--seed",
            "7",
            "--set",
            "train.iterations=2",
            "--set",
            "trpo.step_size = 0.002",
            "--set",
            "compare.baselines=true",
            "--run-dir",
            elsewhere.to_str().unwrap(),
            "--check",
        ],
    );
    let table: toml::Table = printed
        .lines()
        .filter(|l| !l.starts_with('#'))
        .collect::<Vec<_>>()
        .join("\n")
        .parse()
        .unwrap();
    assert_eq!(table["seed"].as_integer(), Some(7));
    assert_eq!(table["train"]["iterations"].as_integer(), Some(2));
    assert_eq!(table["trpo"]["step_size"].as_float(), Some(0.002));
    assert_eq!(table["compare"]["baselines"].as_bool(), Some(true));
    assert!(printed.contains(&format!("would write {}", elsewhere.display())));
    assert!(!elsewhere.exists() && !run_dir.exists(), "--check wrote");

    // The run takes them, and its resolved config.toml says so.
    run_ok(
        "learner",
        &[
            "--config",
            cfg,
            "--set",
            "train.iterations=2",
            "--run-dir",
            elsewhere.to_str().unwrap(),
        ],
    );
    assert_eq!(
        resolved(&elsewhere)["train"]["iterations"].as_integer(),
        Some(2)
    );
    let rows = std::fs::read_to_string(elsewhere.join("progress.csv")).unwrap();
    assert_eq!(rows.lines().count(), 3, "header and 2 iterations");

    // Errors name the override and say what was expected.
    for (set, says) in [
        ("train.iterations=abc", "--set train.iterations"),
        ("train.iteration=3", "unknown field `iteration`"),
        (
            "train.iterations.x=1",
            "`train.iterations` holds a value (integer)",
        ),
        ("trpo.step_size=-1", "trpo.step_size"),
        ("train.iterations", "expected KEY=VALUE"),
    ] {
        let err = stderr_of(&["--config", cfg, "--set", set, "--check"]);
        assert!(err.contains(says), "--set {set}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let err = stderr_of(&["--config", cfg, "--set", "train.iterations=abc", "--check"]);
    assert!(err.contains("expected a whole number, 0 or more"), "{err}");
}

#[test]
fn a_run_directory_holding_another_config_is_never_overwritten_without_asking() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = car_sd_meta_config(dir.path(), "c", 0, "iterations = 2", &run_dir);
    let cfg = cfg.to_str().unwrap();
    run_ok("learner", &["--config", cfg]);
    let first = progress_without_time(&run_dir);

    let untouched = std::fs::read(run_dir.join("progress.csv")).unwrap();
    // Another config into the same directory: refused, naming what differs.
    let err = stderr_of(&["--config", cfg, "--set", "trpo.step_size=0.002"]);
    assert!(
        err.contains("holds a run of another config")
            && err.contains("trpo.step_size")
            && err.contains("--overwrite"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(run_dir.join("progress.csv")).unwrap(),
        untouched
    );
    // --check says so too, without running.
    let err = stderr_of(&["--config", cfg, "--set", "trpo.step_size=0.002", "--check"]);
    assert!(err.contains("holds a run of another config"), "{err}");
    // Resuming it with another config is refused even with a checkpoint there.
    let err = stderr_of(&["--config", cfg, "--set", "trpo.step_size=0.002", "--resume"]);
    assert!(err.contains("cannot resume it with this config"), "{err}");

    // The same config again (or with other thread counts) is the same run: allowed.
    run_ok(
        "learner",
        &["--config", cfg, "--set", "train.local_workers=1"],
    );
    assert_eq!(progress_without_time(&run_dir), first);

    // --overwrite replaces it.
    run_ok(
        "learner",
        &[
            "--config",
            cfg,
            "--set",
            "trpo.step_size=0.002",
            "--overwrite",
        ],
    );
    assert_eq!(
        resolved(&run_dir)["trpo"]["step_size"].as_float(),
        Some(0.002)
    );
    assert_ne!(progress_without_time(&run_dir), first);
}

#[test]
fn two_configs_of_one_name_get_different_default_run_directories() {
    let dir = tempfile::tempdir().unwrap();
    let mut dirs = Vec::new();
    for (sub, iterations) in [("a", 2), ("b", 3)] {
        std::fs::create_dir_all(dir.path().join(sub)).unwrap();
        let path = dir.path().join(sub).join("same.toml");
        std::fs::write(
            &path,
            format!(
                "[domain]\nkind = \"hybrid\"\nmodels = 4\n[basis]\nkind = \"lqr\"\n[train]\niterations = {iterations}\n"
            ),
        )
        .unwrap();
        let out = std::process::Command::new(metapolicy_tests::binary("learner"))
            .args(["--config", path.to_str().unwrap(), "--check"])
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let line = text.lines().next().unwrap().to_string();
        let at = line.find("would write ").unwrap() + "would write ".len();
        dirs.push(line[at..].to_string());
    }
    assert_ne!(dirs[0], dirs[1]);
    for d in &dirs {
        let name = Path::new(d)
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        assert!(
            name.starts_with("same-") && name.ends_with("-seed0"),
            "{name}"
        );
    }
}

#[test]
fn errors_say_what_is_wrong_once_and_version_names_the_commit() {
    let version = run_ok("learner", &["--version"]);
    assert!(version.contains("(commit "), "{version}");
    let experiment = metapolicy_tests::workspace().join("configs/car_sd_meta.toml");
    let err = stderr_of(&[
        "report",
        "--config",
        experiment.to_str().unwrap(),
        "--check",
    ]);
    assert!(
        err.contains("this is an experiment config, not a suite"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.toml");
    let err = stderr_of(&["--config", missing.to_str().unwrap()]);
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
    assert!(err.contains("missing.toml"), "{err}");
}
