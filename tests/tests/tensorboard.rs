//! A run's TensorBoard event file, read back by TensorBoard's own reader
//! (`EventAccumulator`, from the `tensorboard` package in a venv this test makes):
//! every progress.csv column is a scalar with the CSV's values, step by step; and
//! viskit's params.json holds the run's hyper-parameters.

use std::process::Command;

use metapolicy_tests::{car_sd_meta_config, run_ok};

const READER: &str = r#"
import json, sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
acc = EventAccumulator(sys.argv[1], size_guidance={"scalars": 0})
acc.Reload()
print(json.dumps({t: [[e.step, e.value] for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}))
"#;

#[test]
fn tensorboard_reads_every_progress_column_with_its_values() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let cfg = car_sd_meta_config(dir.path(), "c", 2, "iterations = 4", &run_dir);
    run_ok("learner", &["--config", cfg.to_str().unwrap()]);

    let venv = dir.path().join("venv");
    let made = Command::new("python3")
        .args(["-m", "venv", venv.to_str().unwrap()])
        .status()
        .is_ok_and(|s| s.success());
    let pip = venv.join("bin/pip");
    let installed = made
        && Command::new(&pip)
            .args([
                "install",
                "-q",
                "--disable-pip-version-check",
                "tensorboard",
            ])
            .status()
            .is_ok_and(|s| s.success());
    if !installed {
        eprintln!("SKIPPED: no python3 venv with the tensorboard package (PyPI unreachable?)");
        return;
    }
    let out = Command::new(venv.join("bin/python"))
        .args(["-c", READER, run_dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let csv = std::fs::read_to_string(run_dir.join("progress.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 4);
    // Every column but the iteration (the step) is a scalar.
    assert_eq!(read.as_object().unwrap().len(), header.len() - 1, "{read}");
    for (c, tag) in header.iter().enumerate().skip(1) {
        let scalars = read[*tag]
            .as_array()
            .unwrap_or_else(|| panic!("no scalar {tag}"));
        assert_eq!(scalars.len(), rows.len(), "{tag}");
        for (row, point) in rows.iter().zip(scalars) {
            assert_eq!(point[0].as_f64().unwrap(), row[0], "{tag}: step");
            // Scalars are 32-bit floats.
            let value = point[1].as_f64().unwrap();
            assert_eq!(value as f32, row[c] as f32, "{tag} at step {}", row[0]);
        }
    }

    // viskit's params.json: the resolved config and the experiment's name.
    let params: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run_dir.join("params.json")).unwrap()).unwrap();
    assert_eq!(params["seed"], 2);
    assert_eq!(params["train"]["iterations"], 4);
    assert_eq!(params["exp_name"], "c");
}
