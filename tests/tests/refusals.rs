//! What a run refuses before it can do harm (issue 19, cases 7-9): a network too
//! large for the machine or for the files a run reads back, an angle no steering can
//! mean, a link planted in its directory, a second learner on its directory, a file
//! where its `checkpoints` directory goes.

use std::time::{Duration, Instant};

use metapolicy_tests::{car_sd_meta_config, run, run_ok};

/// A network valid key by key but too large for the machine or for the files a run
/// reads back (issue 19, case 8: a GRU of 4,096 took > 3 GB before anything said
/// so) is refused at once, naming the key; so is an angle no steering can mean.
#[test]
fn networks_too_large_and_unphysical_angles_are_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("big");
    let cfg = car_sd_meta_config(dir.path(), "big", 0, "network = \"gru\"", &run_dir);
    for (set, expected) in [
        ("train.gru_hidden=4096", "train.gru_hidden"),
        (
            "train.memory_limit_gib=0.5",
            "more than the limit of 0.50 GiB",
        ),
        ("domain.steer_bias_deg=400", "domain.steer_bias_deg"),
    ] {
        let started = Instant::now();
        let cfg = cfg.to_str().unwrap();
        let out = run(
            "learner",
            &[
                "--config",
                cfg,
                "--set",
                "train.gru_hidden=1000",
                "--set",
                set,
            ],
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{set}: {err}");
        assert!(err.contains(expected), "{set}: {err}");
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{set}: {:?}",
            started.elapsed()
        );
        assert!(
            !run_dir.join("checkpoints").exists(),
            "{set}: the run started"
        );
    }
}

/// A run directory cannot be used against its owner (issue 19, cases 7 and 9): a
/// symbolic link planted where the run writes its event file is replaced, never
/// written through (it truncated its target); a second learner on a directory in use
/// is refused; a `checkpoints` that is a file is named as such (it said "File
/// exists").
#[test]
fn a_run_directory_is_written_never_through_a_link_and_by_one_learner() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let victim = dir.path().join("victim.txt");
    std::fs::write(&victim, "keep me").unwrap();
    for name in [
        "events.out.tfevents.metapolicy",
        "progress.csv",
        "policy.json",
    ] {
        std::os::unix::fs::symlink(&victim, run_dir.join(name)).unwrap();
    }
    let cfg = car_sd_meta_config(dir.path(), "linked", 0, "iterations = 3", &run_dir);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep me");
    assert!(!run_dir.join("events.out.tfevents.metapolicy").is_symlink());

    // Two learners on one directory: the second is refused while the first runs.
    let busy = dir.path().join("busy");
    let cfg = car_sd_meta_config(dir.path(), "busy", 0, "iterations = 100000", &busy);
    let mut first = std::process::Command::new(metapolicy_tests::binary("learner"))
        .args(["--config", cfg.to_str().unwrap()])
        .env("RUST_LOG", "warn")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(busy.join("progress.csv")).map_or(0, |t| t.lines().count()) < 3 {
        assert!(Instant::now() < deadline, "the first learner never ran");
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = run("learner", &["--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    let _ = first.kill();
    let _ = first.wait();
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("in use by another learner"), "{err}");

    let file_dir = dir.path().join("file-checkpoints");
    std::fs::create_dir_all(&file_dir).unwrap();
    std::fs::write(dir.path().join("a-file"), "").unwrap();
    std::os::unix::fs::symlink(dir.path().join("a-file"), file_dir.join("checkpoints")).unwrap();
    let cfg = car_sd_meta_config(dir.path(), "file", 0, "iterations = 3", &file_dir);
    let out = run("learner", &["--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("checkpoints") && err.contains("is not a directory"),
        "{err}"
    );
}
