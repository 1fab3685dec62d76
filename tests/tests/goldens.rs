//! Golden runs: the learning results of four experiments, pinned to the bit.
//!
//! Each run's progress.csv (minus the time columns Time, ItrTime, SamplesPerSecond)
//! and its final policy parameters (their IEEE-754 bit patterns) are hashed and
//! compared with recorded hashes. A refactoring that changes any bit of any run fails
//! here; a change that is meant to alter results updates the hashes and says why in
//! its commit. Recorded before the learner's redesign (issue 11); re-recorded once
//! when the TRPO update began summing over fixed shards of the batch (issue 13: the
//! order of the sums changed, nothing else — the unsharded update still gives the
//! old hashes). Issue 14 scaled Hybrid Control's observations in the paper's configs:
//! its golden runs with the scaling off and keeps its hash, and the scaled run is a
//! fifth golden.
//!
//! The runs are the repository's configs with fewer iterations (to keep CI short),
//! their own run directory and a basis cache of the test's own.

use std::path::Path;

use metapolicy_tests::{final_parameters, fnv1a, progress_without_time, run_ok, workspace};

/// `configs/<config>` with `train.iterations = iterations`, its run in `dir/run` and
/// its basis policies cached in `cache`; returns the run directory.
fn run_golden(
    config: &str,
    iterations: i64,
    normalize_observations: Option<bool>,
    dir: &Path,
    cache: &Path,
) -> std::path::PathBuf {
    let source = workspace().join("configs").join(config);
    let text = std::fs::read_to_string(&source).unwrap();
    let mut value: toml::Table = toml::from_str(&text).unwrap();
    let table = |v: &mut toml::Table, key: &str| -> toml::Table {
        v.remove(key)
            .and_then(|t| t.as_table().cloned())
            .unwrap_or_default()
    };
    let mut train = table(&mut value, "train");
    train.insert("iterations".into(), iterations.into());
    if let Some(on) = normalize_observations {
        train.insert("normalize_observations".into(), on.into());
    }
    value.insert("train".into(), train.into());
    let run_dir = dir.join("run");
    let mut run = table(&mut value, "run");
    run.insert("dir".into(), run_dir.to_str().unwrap().into());
    run.insert("basis_cache".into(), cache.to_str().unwrap().into());
    value.insert("run".into(), run.into());
    let path = dir.join("golden.toml");
    std::fs::write(&path, toml::to_string(&value).unwrap()).unwrap();
    run_ok("learner", &["--config", path.to_str().unwrap()]);
    run_dir
}

/// (hash of progress.csv minus time columns, hash of the final parameters' bits).
fn hashes(run_dir: &Path) -> (u64, u64) {
    let progress = progress_without_time(run_dir).join("\n");
    let bits: Vec<u8> = final_parameters(run_dir)
        .iter()
        .flat_map(|p| p.to_bits().to_le_bytes())
        .collect();
    (fnv1a(progress.as_bytes()), fnv1a(&bits))
}

#[test]
fn five_experiments_give_the_recorded_bits() {
    // (config, iterations, train.normalize_observations if set, progress hash,
    // parameters hash)
    let goldens: [(&str, i64, Option<bool>, u64, u64); 5] = [
        (
            "car_sd_meta.toml",
            100,
            None,
            0x537912dc1f856de8,
            0xb492bff8f6dedc84,
        ),
        (
            "paper/hybrid_4.toml",
            100,
            Some(false),
            0x5e11f5bae5417699,
            0x0c232b5b15a90f8f,
        ),
        (
            "paper/hybrid_4.toml",
            100,
            None,
            0x5497240b03d22f83,
            0x1fb570544bc34c71,
        ),
        (
            "paper/car_barrier_distractors_1.toml",
            40,
            None,
            0x646a9a24e5a70e23,
            0x17bd264b1b7668d8,
        ),
        (
            "car_sd_noise_meta_gru.toml",
            10,
            None,
            0x4be581e7acd11e6f,
            0x626078247aa2aff7,
        ),
    ];
    let cache = tempfile::tempdir().unwrap();
    let mut wrong = Vec::new();
    for (config, iterations, normalize, progress, parameters) in goldens {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = run_golden(config, iterations, normalize, dir.path(), cache.path());
        let got = hashes(&run_dir);
        println!(
            "{config}: progress {:#018x}, parameters {:#018x}",
            got.0, got.1
        );
        if got != (progress, parameters) {
            wrong.push(format!(
                "{config} ({iterations} iterations): progress {:#018x} (recorded {progress:#018x}), parameters {:#018x} (recorded {parameters:#018x})",
                got.0, got.1
            ));
        }
    }
    assert!(wrong.is_empty(), "results changed:\n{}", wrong.join("\n"));
}
