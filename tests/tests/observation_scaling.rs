//! `train.normalize_observations` end to end on Hybrid Control: the scaling is stored
//! in the final policy file, it changes what the network sees, and a run with it is
//! the same bits with one or two local workers and with a remote worker (which builds
//! the scaled network from the run's config, as the learner does).

use std::path::{Path, PathBuf};
use std::time::Duration;

use metapolicy_tests::{Reaped, final_parameters, free_port, progress_without_time, run_ok};

/// A 12-iteration Hybrid Control run (4 LQR controllers) in `run_dir`.
fn hybrid_config(dir: &Path, name: &str, train: &str, run_dir: &Path) -> PathBuf {
    let text = format!(
        "seed = 3\n[domain]\nkind = \"hybrid\"\nmodels = 4\nmap_seed = 0\n\n[basis]\nkind = \"lqr\"\n\n\
         [train]\npolicy = \"meta\"\niterations = 12\nbatch_size = 1000\n{train}\n\n[run]\ndir = {run_dir:?}\nbasis_cache = {:?}\n",
        dir.join("basis-cache")
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn policy_file(run_dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run_dir.join("policy.json")).unwrap()).unwrap()
}

#[test]
fn scaled_observations_are_stored_in_the_policy_and_give_the_same_bits_on_any_worker() {
    let dir = tempfile::tempdir().unwrap();
    let local = |name: &str, train: &str| {
        let run_dir = dir.path().join(name);
        let cfg = hybrid_config(dir.path(), name, train, &run_dir);
        run_ok("learner", &["--config", cfg.to_str().unwrap()]);
        run_dir
    };
    let one = local("one", "normalize_observations = true\nlocal_workers = 1");
    let two = local("two", "normalize_observations = true\nlocal_workers = 2");
    let raw = local("raw", "local_workers = 2");
    assert_eq!(progress_without_time(&one), progress_without_time(&two));
    assert_eq!(final_parameters(&one), final_parameters(&two));
    // The scaling changes what the network sees, so the runs differ.
    assert_ne!(final_parameters(&one), final_parameters(&raw));

    // The policy file carries the scaling: the map of the domain's bounds onto
    // [-1, 1], one offset and scale per observation dimension.
    let policy = policy_file(&two);
    let scaling = &policy["policy"]["input_scaling"];
    let scales = scaling["scale"].as_array().expect("input_scaling.scale");
    assert_eq!(scales.len(), 2);
    assert_eq!(scaling["offset"].as_array().unwrap().len(), 2);
    assert!(
        scales
            .iter()
            .all(|s| s.as_f64().unwrap() > 0.0 && s.as_f64().unwrap() < 1.0)
    );
    assert!(policy_file(&raw)["policy"].get("input_scaling").is_none());

    // A remote worker builds the same scaled network from the run's config.
    let run_dir = dir.path().join("remote");
    let port = free_port();
    let cfg = hybrid_config(
        dir.path(),
        "remote",
        &format!(
            "normalize_observations = true\nlocal_workers = 0\n\n[service]\nlisten = \"127.0.0.1:{port}\"\nmin_workers = 1"
        ),
        &run_dir,
    );
    let mut learner = Reaped::spawn(
        "learner",
        &["--config", cfg.to_str().unwrap()],
        &[],
        &dir.path().join("learner.log"),
    );
    let url = format!("http://127.0.0.1:{port}");
    let _worker = Reaped::spawn(
        "worker",
        &["--connect", &url, "--name", "w0"],
        &[],
        &dir.path().join("worker.log"),
    );
    let status = learner.wait(Duration::from_secs(180));
    assert!(status.success(), "{}", learner.log_text());
    assert_eq!(progress_without_time(&run_dir), progress_without_time(&two));
    assert_eq!(final_parameters(&run_dir), final_parameters(&two));
}
