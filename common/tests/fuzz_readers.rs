//! Fuzzing the readers of untrusted input (issue 12): the config loader and the
//! policy-file reader get arbitrary bytes and mutations of valid files, and must
//! return a value or an error, never panic. In CI each target runs its default
//! number of cases (a few seconds); for a longer campaign:
//!
//! ```sh
//! PROPTEST_CASES=200000 cargo test --release -p metapolicy-common --test fuzz_readers
//! ```

use std::path::Path;

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::policies::file::PolicyFile;
use proptest::prelude::*;

const CONFIG: &str = include_str!("../../configs/paper/car_sd_noise_10_meta_gru.toml");
const HYBRID: &str = include_str!("../../configs/paper/hybrid_4.toml");

/// A valid policy file's bytes (an LQR controller: small, every field present).
fn policy_bytes() -> Vec<u8> {
    use metapolicy_common::domains::ActionSpace;
    use metapolicy_common::policies::file::PolicyParameters;
    use metapolicy_common::policies::lqr::LqrParameters;
    PolicyFile::new(
        "fuzzed",
        2,
        ActionSpace::Continuous {
            dim: 2,
            max_norm: 1.0,
        },
        PolicyParameters::Lqr(LqrParameters {
            gain: vec![vec![0.5, 0.1], vec![-0.2, 0.4]],
            u_max: 1.0,
        }),
    )
    .to_bytes()
}

/// `base` with `edits` applied: each (position, byte, kind) deletes, inserts or
/// overwrites one byte.
fn mutate(base: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut bytes = base.to_vec();
    for &(at, byte, kind) in edits {
        if bytes.is_empty() {
            bytes.push(byte);
            continue;
        }
        let at = at % bytes.len();
        match kind % 3 {
            0 => {
                bytes.remove(at);
            }
            1 => bytes.insert(at, byte),
            _ => bytes[at] = byte,
        }
    }
    bytes
}

/// Digits, signs and TOML/JSON punctuation: mutations that keep a file parseable
/// often enough to reach the range checks.
fn interesting_byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        3 => prop::sample::select(b"0123456789.-+eE".to_vec()),
        1 => prop::sample::select(b"[]{}=,:\"\n#tfn".to_vec()),
        1 => any::<u8>(),
    ]
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    prop::collection::vec((any::<usize>(), interesting_byte(), any::<u8>()), 1..8)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: ProptestConfig::default().cases.max(512),
        ..ProptestConfig::default()
    })]

    #[test]
    fn the_config_loader_never_panics_on_arbitrary_text(text in ".{0,400}") {
        let _ = ExperimentConfig::from_toml(&text, Path::new("fuzz.toml"));
    }

    #[test]
    fn the_config_loader_never_panics_on_mutated_configs(edits in edits(), hybrid in any::<bool>()) {
        let base = if hybrid { HYBRID } else { CONFIG };
        let bytes = mutate(base.as_bytes(), &edits);
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(cfg) = ExperimentConfig::from_toml(&text, Path::new("fuzz.toml")) {
            // What loads builds: every value it accepted is in range.
            prop_assert!(cfg.domain.build().is_ok());
        }
    }

    #[test]
    fn the_policy_reader_never_panics_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        if let Ok(f) = PolicyFile::from_bytes(&bytes, Path::new("fuzz.policy.json")) {
            let _ = f.build();
        }
    }

    #[test]
    fn the_policy_reader_never_panics_on_mutated_files(edits in edits()) {
        let bytes = mutate(&policy_bytes(), &edits);
        if let Ok(f) = PolicyFile::from_bytes(&bytes, Path::new("fuzz.policy.json")) {
            let _ = f.build();
        }
    }
}

#[test]
fn the_fuzzing_bases_are_valid() {
    ExperimentConfig::from_toml(CONFIG, Path::new("base.toml")).unwrap();
    ExperimentConfig::from_toml(HYBRID, Path::new("base.toml")).unwrap();
    PolicyFile::from_bytes(&policy_bytes(), Path::new("base.policy.json"))
        .unwrap()
        .build()
        .unwrap();
}
