//! `learner report --listen`: remote workers join the report's runs on one port
//! shared by the runs going at once (reconnecting by themselves between runs), and
//! the report's runs give the same bits as a report made without them.

use std::path::Path;
use std::time::Duration;

use metapolicy_tests::{Reaped, assert_same_run, car_sd_meta_config, free_port, spawn_report};

/// A suite of two small Car-SD meta-policy experiments, two seeds each.
fn suite(dir: &Path) -> std::path::PathBuf {
    let scratch = dir.join("unused-run");
    for (name, train) in [
        ("short", "iterations = 25\nlocal_workers = 1"),
        (
            "wide",
            // Long enough that the worker, back after the first run, finds a
            // run in progress (runs are ~0.1 s on a fast machine).
            "iterations = 30\nbatch_size = 3000\nlocal_workers = 1",
        ),
    ] {
        car_sd_meta_config(dir, name, 0, train, &scratch);
    }
    let path = dir.join("suite.toml");
    std::fs::write(
        &path,
        "seeds = 2\n[[experiment]]\nname = \"short\"\nconfig = \"short.toml\"\n\n[[experiment]]\nname = \"wide\"\nconfig = \"wide.toml\"\n",
    )
    .unwrap();
    path
}

#[test]
fn a_report_with_remote_workers_gives_the_report_without_them() {
    let dir = tempfile::tempdir().unwrap();
    let suite = suite(dir.path());
    let alone = dir.path().join("alone");
    // One run at a time here, two at once below: that must not matter either.
    let status =
        spawn_report(dir.path(), &suite, &alone, &["--jobs", "1"]).wait(Duration::from_secs(300));
    assert!(status.success());

    let port = free_port();
    let address = format!("127.0.0.1:{port}");
    let served = dir.path().join("served");
    // Two runs at once on one port: remote workers help both job slots.
    let mut learner = spawn_report(
        dir.path(),
        &suite,
        &served,
        &["--jobs", "2", "--listen", &address],
    );
    let url = format!("http://{address}");
    let mut workers: Vec<Reaped> = ["helper-a", "helper-b"]
        .iter()
        .map(|name| {
            Reaped::spawn(
                "worker",
                &["--connect", &url, "--threads", "1", "--name", name],
                &[],
                &dir.path().join(format!("{name}.log")),
            )
        })
        .collect();
    let status = learner.wait(Duration::from_secs(300));
    assert!(status.success(), "{}", learner.log_text());
    // The workers served more than one run, each session logged in its run's span.
    let log = learner.log_text();
    let served_runs: std::collections::BTreeSet<&str> = log
        .lines()
        .filter(|l| l.contains("worker connected") && l.contains("helper-"))
        .filter_map(|l| l.split("run{").nth(1)?.split('}').next())
        .collect();
    assert!(
        served_runs.len() >= 2,
        "the workers joined {served_runs:?}:\n{log}\n{}",
        workers[0].log_text()
    );
    for worker in &mut workers {
        worker.signal("TERM");
        worker.wait(Duration::from_secs(30));
    }

    for experiment in ["short", "wide"] {
        for seed in 0..2 {
            let run = |out: &Path| {
                out.join("runs")
                    .join(experiment)
                    .join(format!("seed-{seed}"))
            };
            assert_same_run(&run(&served), &run(&alone));
        }
    }
    assert!(served.join("report.md").exists());
}

/// A suite experiment's `[service] token` guards the report's `--listen` too (it was
/// dropped when the report re-serialised each config): a worker without it is
/// refused, and the token never reaches the run directory.
#[test]
fn a_report_serves_only_workers_with_the_experiments_token() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = car_sd_meta_config(
        dir.path(),
        "guarded",
        0,
        // Long enough (~10 s of serving) that a worker backing off up to 5 s between
        // attempts reaches it.
        "iterations = 300\nlocal_workers = 1",
        &dir.path().join("unused-run"),
    );
    metapolicy_tests::append(&cfg, "[service]\ntoken = \"s3cret\"");
    let suite = metapolicy_tests::one_experiment_suite(dir.path(), "guarded", 1);
    let address = format!("127.0.0.1:{}", free_port());
    let out = dir.path().join("out");
    let mut learner = spawn_report(
        dir.path(),
        &suite,
        &out,
        &["--jobs", "1", "--listen", &address],
    );
    let url = format!("http://{address}");
    let mut intruder = Reaped::spawn(
        "worker",
        &["--connect", &url, "--name", "NO-TOKEN-WORKER"],
        &[],
        &dir.path().join("intruder.log"),
    );
    let status = intruder.wait(Duration::from_secs(60));
    assert_eq!(status.code(), Some(1), "{}", intruder.log_text());
    assert!(
        intruder.log_text().contains("refused this worker"),
        "{}",
        intruder.log_text()
    );
    let status = learner.wait(Duration::from_secs(300));
    assert!(status.success(), "{}", learner.log_text());
    assert!(
        !learner
            .log_text()
            .lines()
            .any(|l| l.contains("worker connected") && l.contains("NO-TOKEN-WORKER")),
        "{}",
        learner.log_text()
    );
    let config = std::fs::read_to_string(out.join("runs/guarded/seed-0/config.toml")).unwrap();
    assert!(!config.contains("s3cret"), "{config}");
}

/// Serving beyond loopback without a token is refused unless asked for
/// (`service.insecure = true`), naming the way out.
#[test]
fn a_learner_will_not_serve_the_network_without_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("0.0.0.0:{}", free_port());
    let open = car_sd_meta_config(
        dir.path(),
        "open",
        0,
        "iterations = 2\nlocal_workers = 1",
        &dir.path().join("open-run"),
    );
    metapolicy_tests::append(&open, &format!("[service]\nlisten = {listen:?}"));
    let out = std::process::Command::new(metapolicy_tests::binary("learner"))
        .args(["--config", open.to_str().unwrap()])
        .env("RUST_LOG", "warn")
        .env_remove("METAPOLICY_TOKEN")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("without a token") && err.contains("service.insecure"),
        "{err}"
    );
    let insecure = car_sd_meta_config(
        dir.path(),
        "insecure",
        0,
        "iterations = 2\nlocal_workers = 1",
        &dir.path().join("insecure-run"),
    );
    metapolicy_tests::append(
        &insecure,
        &format!("[service]\nlisten = {listen:?}\ninsecure = true"),
    );
    metapolicy_tests::run_ok("learner", &["--config", insecure.to_str().unwrap()]);
}

/// Runs that serve remote workers on their config's own address cannot run at once:
/// the report says so before making anything, instead of failing on "address in use".
#[test]
fn runs_on_their_configs_own_address_are_refused_at_once_with_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = car_sd_meta_config(
        dir.path(),
        "served",
        0,
        "iterations = 5\nlocal_workers = 0",
        &dir.path().join("unused-run"),
    );
    metapolicy_tests::append(
        &cfg,
        &format!("[service]\nlisten = \"127.0.0.1:{}\"", free_port()),
    );
    let suite = metapolicy_tests::one_experiment_suite(dir.path(), "served", 2);
    let out = dir.path().join("report");
    let result = metapolicy_tests::run(
        "learner",
        &[
            "report",
            "--config",
            suite.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            "2",
        ],
    );
    assert!(!result.status.success());
    let err = String::from_utf8_lossy(&result.stderr);
    assert!(
        err.contains("experiment served serves remote workers") && err.contains("--jobs 1"),
        "{err}"
    );
    assert!(!out.join("runs").exists(), "it made runs before refusing");
}
