//! A rollout thread prepares the network's acting form once per weight version (the
//! `Arc` an iteration's episodes share) and must never act on a stale one: episodes
//! after a weight change are those of a fresh simulation with the new weights, and a
//! weight vector of the wrong size is refused.

use std::path::Path;
use std::sync::Arc;

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::simulation::Simulation;

const CONFIG: &str = r#"
seed = 3
[domain]
kind = "car-sd"
[train]
policy = "new"
iterations = 1
batch_size = 100
"#;

#[test]
fn a_weight_change_is_never_served_from_the_previous_preparation() {
    let cfg = ExperimentConfig::from_toml(CONFIG, Path::new("test.toml")).unwrap();
    let mut running = Simulation::new(&cfg, &[]).unwrap();
    let count = running.network().parameter_count();
    let first = Arc::new(running.network().initial_parameters(1));
    let second = Arc::new(running.network().initial_parameters(2));
    let a = running.training_episode(&first, 0, 0).unwrap();
    assert!(!running.training_episode(&first, 0, 1).unwrap().is_empty());
    let b = running.training_episode(&second, 1, 0).unwrap();
    // Equal contents in a new Arc (a learner that rebuilt the vector) also work.
    let again = running
        .training_episode(&Arc::new(first.to_vec()), 0, 0)
        .unwrap();
    let mut fresh = Simulation::new(&cfg, &[]).unwrap();
    assert_eq!(b, fresh.training_episode(&second, 1, 0).unwrap());
    assert_eq!(a, again);
    assert_ne!(a.choices, b.choices, "the two weight vectors act alike");
    let short = Arc::new(vec![0.0; count - 1]);
    let err = running.training_episode(&short, 2, 0).unwrap_err();
    assert!(err.to_string().contains("parameter"), "{err}");
}
