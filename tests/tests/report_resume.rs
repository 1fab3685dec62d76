//! A report never loses work and never reads back edited results (issue 19, cases 3
//! and 6): stopped by a signal it exits 75, and run again it continues the run in
//! progress from its checkpoint (it started it again from iteration 0) to the bits
//! of an uninterrupted run; a finished run whose progress.csv was edited is an error
//! naming the file, not a report drawn from it (it exited 0 with changed figures).

use std::time::{Duration, Instant};

use metapolicy_tests::{
    assert_same_run, car_sd_meta_config, one_experiment_suite, run, run_ok, spawn_report,
};

#[test]
fn a_stopped_report_continues_its_run_and_refuses_edited_results() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let train = "iterations = 300\nlocal_workers = 2\ncheckpoint_every = 10";
    // The uninterrupted run the report's must match, bit for bit.
    let reference = d.join("reference");
    let cfg = car_sd_meta_config(d, "reference", 0, train, &reference);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);
    car_sd_meta_config(d, "long", 0, train, &d.join("unused"));
    let suite = one_experiment_suite(d, "long", 1);
    let out = d.join("report");
    let run_dir = out.join("runs/long/seed-0");

    let mut report = spawn_report(d, &suite, &out, &["--jobs", "1"]);
    let deadline = Instant::now() + Duration::from_secs(120);
    let rows =
        || std::fs::read_to_string(run_dir.join("progress.csv")).map_or(0, |t| t.lines().count());
    while rows() < 40 {
        assert!(
            Instant::now() < deadline && report.running(),
            "{}",
            report.log_text()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    report.signal("INT");
    let status = report.wait(Duration::from_secs(30));
    assert_eq!(status.code(), Some(75), "{}", report.log_text());
    assert!(rows() < 301, "the run finished before the signal");

    // The same command again, to its end.
    let report_again = || {
        let (suite, out) = (suite.to_str().unwrap(), out.to_str().unwrap());
        run("learner", &["report", "--config", suite, "--out", out])
    };
    let again = report_again();
    let log = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{log}");
    assert!(
        log.contains("resuming the run from its checkpoint"),
        "{log}"
    );
    assert_same_run(&run_dir, &reference);

    // One digit of a finished run's results changed.
    let progress = run_dir.join("progress.csv");
    let text = std::fs::read_to_string(&progress).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let row: Vec<&str> = lines[5].split(',').collect();
    let edited: f64 = row[1].parse::<f64>().unwrap() + 1.0;
    lines[5] = std::iter::once(row[0].to_string())
        .chain(std::iter::once(edited.to_string()))
        .chain(row[2..].iter().map(|s| s.to_string()))
        .collect::<Vec<_>>()
        .join(",");
    std::fs::write(&progress, lines.join("\n") + "\n").unwrap();
    let refused = report_again();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success(),
        "an edited run was reused:\n{err}"
    );
    assert!(
        err.contains("progress.csv") && err.contains("changed or damaged"),
        "{err}"
    );
}
