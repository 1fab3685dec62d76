//! The paper's future work, end to end on Car-SD: a meta-policy that UCB1 best-in-set
//! initialises (`train.init = "bandit"`) begins no worse than the best basis policy
//! and gives the same bits whatever the workers and across a resume; fine-tuning
//! (`[train.fine_tune]`) learns a network of its own and changes nothing else.

use std::path::Path;
use std::time::{Duration, Instant};

use metapolicy_tests::{
    Reaped, append, car_sd_basis, car_sd_meta_config, final_parameters, free_port,
    progress_without_time, run_ok,
};

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn progress_rows(run_dir: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(run_dir.join("progress.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

/// A bandit-initialised Car-SD meta-policy config (`train` lines added), each basis
/// policy alone evaluated at the end.
fn bandit_config(dir: &Path, name: &str, train: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let run_dir = dir.join(name);
    let cfg = car_sd_meta_config(
        dir,
        name,
        2,
        &format!("init = \"bandit\"\n{train}"),
        &run_dir,
    );
    append(&cfg, "[compare]\nbaselines = true\nucb_episodes = 20\n");
    (cfg, run_dir)
}

#[test]
fn a_bandit_initialised_meta_policy_begins_no_worse_than_the_best_basis_policy() {
    let dir = tempfile::tempdir().unwrap();
    for network in ["mlp", "gru"] {
        let (cfg, run_dir) = bandit_config(
            dir.path(),
            network,
            &format!("iterations = 2\nnetwork = \"{network}\""),
        );
        run_ok("learner", &["--config", cfg.to_str().unwrap()]);
        let summary = json(&run_dir.join("summary.json"));
        // The best basis policy alone, and the 95% half-width of its mean return.
        let alone = summary["baselines"]["basis_alone"].as_array().unwrap();
        let (best, best_return, half_width) = alone
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let e = &b["evaluation"];
                let n = e["episodes"].as_f64().unwrap();
                let r = e["average_return"].as_f64().unwrap();
                (i, r, 1.96 * e["std_return"].as_f64().unwrap() / n.sqrt())
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let bandit = &summary["bandit"];
        assert_eq!(
            bandit["choice"].as_u64(),
            Some(best as u64),
            "{network}: {bandit}"
        );
        assert_eq!(bandit["probability"].as_f64(), Some(0.9));
        let rows = progress_rows(&run_dir);
        let first: f64 = rows[0][1].parse().unwrap();
        assert!(
            first >= best_return - half_width,
            "{network}: first batch {first} < best basis alone {best_return} - {half_width}"
        );
        // The bandit's steps count in the run's env steps, before the first batch's.
        let bandit_steps = bandit["env_steps"].as_u64().unwrap();
        assert!(bandit_steps >= 5000, "{bandit}");
        let first_steps: u64 = rows[0][12].parse().unwrap();
        assert!(first_steps >= bandit_steps + 1000, "{first_steps}");
        assert_eq!(summary["env_steps"].as_u64(), rows[1][12].parse().ok());
        assert_eq!(json(&run_dir.join("bandit.json")), *bandit);
    }
}

#[test]
fn a_bandit_initialised_run_is_identical_with_one_and_two_workers_remote_ones_and_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let train = "iterations = 12\ncheckpoint_every = 1\nbatch_size = 4000";
    let mut runs = Vec::new();
    for workers in [1, 2] {
        let (cfg, run_dir) = bandit_config(
            dir.path(),
            &format!("w{workers}"),
            &format!("{train}\nlocal_workers = {workers}"),
        );
        run_ok("learner", &["--config", cfg.to_str().unwrap()]);
        runs.push(run_dir);
    }
    let reference = (progress_without_time(&runs[0]), final_parameters(&runs[0]));
    assert_eq!(reference.0.len(), 13);
    assert_eq!(progress_without_time(&runs[1]), reference.0);
    assert_eq!(final_parameters(&runs[1]), reference.1);

    // Two remote workers and no local ones.
    let (cfg, remote) = bandit_config(dir.path(), "remote", &format!("{train}\nlocal_workers = 0"));
    let port = free_port();
    append(&cfg, &format!("[service]\nlisten = \"127.0.0.1:{port}\"\n"));
    let mut learner = Reaped::spawn(
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &[],
        &dir.path().join("learner.log"),
    );
    let url = format!("http://127.0.0.1:{port}");
    let _workers: Vec<Reaped> = (0..2)
        .map(|i| {
            let name = format!("w{i}");
            Reaped::spawn(
                "worker",
                &["--connect", &url, "--name", &name, "--once"],
                &[],
                &dir.path().join(format!("{name}.log")),
            )
        })
        .collect();
    let status = learner.wait(Duration::from_secs(180));
    assert!(status.success(), "{}", learner.log_text());
    assert_eq!(progress_without_time(&remote), reference.0);
    assert_eq!(final_parameters(&remote), reference.1);

    // Killed after a few iterations and resumed: the bandit is not played again and
    // the run ends where the uninterrupted one did.
    let (cfg, broken) = bandit_config(dir.path(), "broken", &format!("{train}\nlocal_workers = 2"));
    let mut learner = Reaped::spawn(
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &[],
        &dir.path().join("broken.log"),
    );
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(broken.join("progress.csv")).map_or(0, |t| t.lines().count()) < 4
    {
        assert!(
            Instant::now() < deadline,
            "the run never reached 3 iterations"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    learner.signal("KILL");
    learner.wait(Duration::from_secs(30));
    let rows = progress_rows(&broken).len();
    assert!(
        rows < 12,
        "the run finished before it was killed ({rows} rows)"
    );
    let bandit_before = std::fs::read(broken.join("bandit.json")).unwrap();
    run_ok("learner", &["--config", cfg.to_str().unwrap(), "--resume"]);
    assert_eq!(
        std::fs::read(broken.join("bandit.json")).unwrap(),
        bandit_before
    );
    assert_eq!(progress_without_time(&broken), reference.0);
    assert_eq!(final_parameters(&broken), reference.1);
}

#[test]
fn fine_tuning_learns_a_network_of_its_own_and_changes_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let basis_files = ["car-sd-d1.policy.json", "car-sd-d2.policy.json"];
    let basis_before: Vec<Vec<u8>> = basis_files
        .iter()
        .map(|f| std::fs::read(car_sd_basis().join(f)).unwrap())
        .collect();
    let train = "iterations = 15";
    let plain_dir = dir.path().join("plain");
    let plain = car_sd_meta_config(dir.path(), "plain", 1, train, &plain_dir);
    run_ok("learner", &["--config", plain.to_str().unwrap()]);
    let fine_tune =
        "[train.fine_tune]\niterations = 3\ndistill_steps = 3000\ndistill_epochs = 100\n";
    let mut tuned = Vec::new();
    for workers in [1, 2] {
        let run_dir = dir.path().join(format!("tuned{workers}"));
        let cfg = car_sd_meta_config(
            dir.path(),
            &format!("tuned{workers}"),
            1,
            &format!("{train}\nlocal_workers = {workers}"),
            &run_dir,
        );
        append(&cfg, fine_tune);
        run_ok("learner", &["--config", cfg.to_str().unwrap()]);
        tuned.push(run_dir);
    }
    let run_dir = &tuned[0];
    // The meta-policy phase is the plain run's, bit for bit; the basis policies are
    // read, never written.
    assert_eq!(
        progress_without_time(run_dir),
        progress_without_time(&plain_dir)
    );
    assert_eq!(final_parameters(run_dir), final_parameters(&plain_dir));
    for (f, before) in basis_files.iter().zip(&basis_before) {
        assert_eq!(
            &std::fs::read(car_sd_basis().join(f)).unwrap(),
            before,
            "{f}"
        );
    }
    // The student: a network over the car's 9 actions, distilled (close to the
    // composite on its demonstrations), then changed by its own TRPO iterations.
    let student = run_dir.join("fine-tune");
    let policy = json(&student.join("policy.json"));
    assert_eq!(
        policy["policy"]["architecture"]["choices"].as_u64(),
        Some(9),
        "{}",
        policy["policy"]["architecture"]
    );
    let config = std::fs::read_to_string(student.join("config.toml")).unwrap();
    assert!(
        config.contains("policy = \"new\"") && config.contains("init = \"distilled\""),
        "{config}"
    );
    let distill = json(&student.join("distill.json"));
    // Far from chance (1/9) on this short run's composite (0.47 when written; the
    // report's shows the paper-length runs').
    let agreement = distill["agreement"].as_f64().unwrap();
    assert!(agreement >= 0.4, "{distill}");
    assert!(
        distill["entropy_after"].as_f64().unwrap() < metapolicy_common::math::ln(9.0),
        "{distill}"
    );
    assert!(
        distill["log_likelihood_after"].as_f64() > distill["log_likelihood_before"].as_f64(),
        "{distill}"
    );
    let rows = progress_rows(&student);
    assert_eq!(rows.len(), 3);
    assert!(
        rows.iter().any(|r| r[6].parse::<f64>().unwrap() > 0.0),
        "no TRPO step of the student was accepted: {rows:?}"
    );
    let demo_steps = distill["env_steps"].as_u64().unwrap();
    assert!(demo_steps >= 3000);
    assert!(rows[0][12].parse::<u64>().unwrap() >= demo_steps + 1000);
    let summary = json(&run_dir.join("summary.json"));
    assert_eq!(summary["fine_tune"]["distill"], distill);
    assert!(summary["fine_tune"]["run"]["evaluation"]["episodes"].as_u64() == Some(200));
    // The same bits with one worker or two.
    assert_eq!(
        progress_without_time(&student),
        progress_without_time(&tuned[1].join("fine-tune"))
    );
    assert_eq!(
        final_parameters(&student),
        final_parameters(&tuned[1].join("fine-tune"))
    );
}

#[test]
fn bad_initialisations_are_refused_naming_the_key_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    // (the [train] section's lines, tables after it, the key the error must name)
    let cases = [
        // A bandit picks among basis policies: a new policy has none.
        ("policy = \"new\"\ninit = \"bandit\"", "", "train.init"),
        (
            "init = \"bandit\"",
            "[train.bandit]\nprobability = 1.0",
            "train.bandit.probability",
        ),
        (
            "init = \"bandit\"",
            "[train.bandit]\nsteps = 0",
            "train.bandit.steps",
        ),
        (
            "policy = \"new\"",
            "[train.fine_tune]\niterations = 3",
            "train.fine_tune",
        ),
        (
            "",
            "[train.fine_tune]\nlearning_rate = -1.0",
            "train.fine_tune.learning_rate",
        ),
        // Only fine-tuning hands a run its distilled network.
        ("policy = \"new\"\ninit = \"distilled\"", "", "train.init"),
    ];
    let basis = car_sd_basis();
    for (i, (train, tables, key)) in cases.iter().enumerate() {
        let run_dir = dir.path().join(format!("run{i}"));
        let text = format!(
            "[domain]\nkind = \"car-sd\"\n[basis]\nfiles = [{:?}, {:?}]\n[run]\ndir = {run_dir:?}\n[train]\niterations = 2\n{train}\n{tables}\n",
            basis.join("car-sd-d1.policy.json"),
            basis.join("car-sd-d2.policy.json"),
        );
        let cfg = dir.path().join(format!("c{i}.toml"));
        std::fs::write(&cfg, &text).unwrap();
        let out = metapolicy_tests::run("learner", &["--config", cfg.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{text}\naccepted");
        assert!(stderr.contains(key), "{text}\n{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            !run_dir.join("progress.csv").exists(),
            "{text}: progress.csv written"
        );
    }
}
