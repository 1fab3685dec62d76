//! Fuzzing the checkpoint reader (issue 12): mutated checkpoints, checked against a
//! run's progress rows, load or fail with an error, never panic, and what loads is
//! consistent with those rows. For a longer campaign:
//!
//! ```sh
//! PROPTEST_CASES=100000 cargo test --release -p metapolicy-learner --test fuzz_checkpoint
//! ```

use metapolicy_learner::linear_baseline::LinearFeatureBaseline;
use metapolicy_learner::run::checkpoint::{Checkpoint, CheckpointFile, RunShape};
use metapolicy_learner::run::progress::ProgressRow;
use proptest::prelude::*;

const PARAMETERS: usize = 6;
const ITERATIONS: usize = 10;
const SHAPE: RunShape = RunShape {
    parameters: PARAMETERS,
    baseline_width: 12,
    iterations: ITERATIONS,
};

fn row(i: usize) -> ProgressRow {
    ProgressRow {
        iteration: i,
        average_return: i as f64,
        std_return: 1.0,
        max_return: 2.0,
        min_return: 0.0,
        num_trajs: 3,
        mean_kl: 0.001,
        entropy: 0.6,
        loss_before: 0.1,
        loss_after: 0.05,
        explained_variance: 0.5,
        success_rate: 0.5,
        env_steps: 1000 * (i as u64 + 1),
        time: i as f64,
        itr_time: 1.0,
        samples_per_second: 1000.0,
    }
}

fn valid() -> Checkpoint {
    Checkpoint {
        iteration: 4,
        params: vec![0.25; PARAMETERS],
        baseline: LinearFeatureBaseline {
            coefficients: Some(vec![0.5; 12]),
        },
        env_steps: 4000,
        elapsed_seconds: 3.5,
        rollout_seconds: 1.0,
        update_seconds: 2.0,
        progress_hash: None,
        checksum: None,
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: ProptestConfig::default().cases.max(256),
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_checkpoints_load_consistently_or_fail(
        edits in prop::collection::vec(
            (any::<usize>(), prop::sample::select(b"0123456789.-e,:[]{}\"n".to_vec()), 0u8..3),
            1..6,
        ),
        rows in 0usize..8,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let file = CheckpointFile::in_dir(dir.path());
        std::fs::create_dir_all(dir.path().join("checkpoints")).unwrap();
        file.save(&valid()).unwrap();
        let path = dir.path().join("checkpoints/latest.json");
        let mut bytes = std::fs::read(&path).unwrap();
        for (at, byte, kind) in edits {
            if bytes.is_empty() {
                break;
            }
            let at = at % bytes.len();
            match kind {
                0 => {
                    bytes.remove(at);
                }
                1 => bytes.insert(at, byte),
                _ => bytes[at] = byte,
            }
        }
        std::fs::write(&path, &bytes).unwrap();
        let progress: Vec<ProgressRow> = (0..rows).map(row).collect();
        if let Ok(c) = file.load(SHAPE, &progress) {
            prop_assert_eq!(c.params.len(), PARAMETERS);
            prop_assert!(c.iteration <= ITERATIONS && c.iteration <= progress.len());
            prop_assert!(c.params.iter().all(|p| p.is_finite()));
            prop_assert!(c.elapsed_seconds >= 0.0 && c.elapsed_seconds.is_finite());
            let steps = c.iteration.checked_sub(1).map_or(0, |i| progress[i].env_steps);
            prop_assert_eq!(c.env_steps, steps);
        }
    }
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -10.0..10.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1.0),
        1 => any::<f64>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: ProptestConfig::default().cases.max(256),
        ..ProptestConfig::default()
    })]

    /// Signed by `save`, so the checksum passes and the cross-checks against the
    /// config and progress.csv are what decide.
    #[test]
    fn signed_checkpoints_of_any_content_load_consistently_or_fail(
        iteration in 0usize..14,
        env_steps in prop_oneof![Just(None), (0u64..12_000).prop_map(Some), Just(Some(u64::MAX))],
        params in prop::collection::vec(value(), 4..8),
        baseline in prop::option::of(prop::collection::vec(value(), 10..14)),
        seconds in prop::collection::vec(value(), 3),
        rows in 0usize..12,
        renumber in prop::option::of(0usize..12),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let file = CheckpointFile::in_dir(dir.path());
        std::fs::create_dir_all(dir.path().join("checkpoints")).unwrap();
        let c = Checkpoint {
            iteration,
            params,
            baseline: LinearFeatureBaseline { coefficients: baseline },
            env_steps: env_steps.unwrap_or(1000 * iteration as u64),
            elapsed_seconds: seconds[0],
            rollout_seconds: seconds[1],
            update_seconds: seconds[2],
            progress_hash: None,
            checksum: None,
        };
        // Non-finite numbers are not JSON: save refuses them, which is fine.
        if file.save(&c).is_err() {
            return Ok(());
        }
        let mut progress: Vec<ProgressRow> = (0..rows).map(row).collect();
        if let Some(r) = renumber.filter(|&r| r < rows) {
            progress[r].iteration += 1;
        }
        if let Ok(c) = file.load(SHAPE, &progress) {
            prop_assert_eq!(c.params.len(), PARAMETERS);
            prop_assert!(c.iteration <= ITERATIONS && c.iteration <= progress.len());
            prop_assert!(c.params.iter().all(|p| p.is_finite()));
            let seconds = [c.elapsed_seconds, c.rollout_seconds, c.update_seconds];
            prop_assert!(seconds.iter().all(|s| *s >= 0.0 && s.is_finite()));
            if let Some(w) = &c.baseline.coefficients {
                prop_assert_eq!(w.len(), SHAPE.baseline_width);
                prop_assert!(w.iter().all(|x| x.is_finite()));
            }
            prop_assert!(progress.iter().take(c.iteration).enumerate().all(|(i, r)| r.iteration == i));
            let steps = c.iteration.checked_sub(1).map_or(0, |i| progress[i].env_steps);
            prop_assert_eq!(c.env_steps, steps);
        }
    }
}

#[test]
fn the_valid_checkpoint_loads_against_its_rows() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("checkpoints")).unwrap();
    let file = CheckpointFile::in_dir(dir.path());
    file.save(&valid()).unwrap();
    let rows: Vec<ProgressRow> = (0..6).map(row).collect();
    let loaded = file.load(SHAPE, &rows).unwrap();
    let path = dir.path().join("checkpoints/latest.json");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"checksum\":"), "save signs the checkpoint");
    // Checked on the way in, then dropped: the state is the one saved.
    assert_eq!(loaded, valid());
    // One changed digit in a weight is refused by the checksum.
    std::fs::write(&path, text.replacen("0.25", "0.26", 1)).unwrap();
    let e = file.load(SHAPE, &rows).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
}
