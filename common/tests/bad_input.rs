//! Bad configs and policy files give errors that name the problem (key, file, line
//! where it applies), never a panic.

use std::path::Path;

use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::ActionSpace;
use metapolicy_common::domains::car_sd::CarSdConfig;
use metapolicy_common::domains::hybrid::HybridConfig;
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::policies::lqr::LqrParameters;
use metapolicy_common::policies::rbf_q::RbfQParameters;

fn config_error(text: &str) -> String {
    ExperimentConfig::from_toml(text, Path::new("exp.toml"))
        .unwrap_err()
        .to_string()
}

#[test]
fn every_example_config_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            ExperimentConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 4, "found only {n} example configs");
    // The paper's experiments (all.toml is the suite that lists them).
    let mut paper = 0;
    for entry in std::fs::read_dir(dir.join("paper")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") && !path.ends_with("all.toml") {
            ExperimentConfig::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            paper += 1;
        }
    }
    assert!(paper >= 2, "found only {paper} paper configs");
    // The docker-compose cluster's experiment.
    ExperimentConfig::load(&dir.join("../deploy/cluster.toml")).unwrap();
}

#[test]
fn an_unknown_key_is_named_with_the_file() {
    let e = config_error("[domain]\nkind = \"car-sd\"\nhorizn = 5\n");
    assert!(e.contains("exp.toml") && e.contains("horizn"), "{e}");
    let e = config_error("seed = 1\n[domain]\nkind = \"car-sd\"\n[basis]\nepisodes = 3\n");
    assert!(e.contains("episodes"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[domain.car]\nlenght = 0.3\n");
    assert!(e.contains("lenght"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[typo]\n");
    assert!(e.contains("typo"), "{e}");
}

#[test]
fn an_unknown_domain_kind_is_named() {
    let e = config_error("[domain]\nkind = \"car-xx\"\n");
    assert!(e.contains("car-xx") && e.contains("car-sd"), "{e}");
}

#[test]
fn a_wrong_type_names_the_line() {
    let e = config_error("seed = \"zero\"\n[domain]\nkind = \"car-sd\"\n");
    assert!(e.contains("seed") && e.contains("line 1"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\nhorizon = \"long\"\n");
    assert!(e.contains("invalid type") && e.contains("string"), "{e}");
}

#[test]
fn out_of_range_values_name_the_key() {
    let e = config_error("[domain]\nkind = \"car-sd\"\nhorizon = -5\n");
    assert!(e.contains("domain.horizon") && e.contains("-5"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\ndt = 0\n");
    assert!(e.contains("domain.dt"), "{e}");
    let e = config_error(
        "[domain]\nkind = \"car-sd\"\n[domain.noise]\nkind = \"gaussian\"\nprobability = 1.5\n",
    );
    assert!(e.contains("domain.noise.probability"), "{e}");
    let e = config_error(
        "[domain]\nkind = \"car-sd\"\n[domain.noise]\nkind = \"gaussian\"\nprobability = 0.5\nstd = [0.1, 0.1]\n",
    );
    assert!(
        e.contains("domain.noise.std") && e.contains("4 dimensions"),
        "{e}"
    );
    let e = config_error("[domain]\nkind = \"hybrid\"\nmodels = 2\n");
    assert!(e.contains("domain.models"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[basis.q_lambda]\nlambda = 2.0\n");
    assert!(e.contains("basis.q_lambda.lambda"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[basis.trpo]\nbatch_size = 0\n");
    assert!(e.contains("basis.trpo.batch_size"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[basis.trpo]\nstep_size = -0.1\n");
    assert!(
        e.contains("basis.trpo.step_size") && e.contains("-0.1"),
        "{e}"
    );
    for bad in ["0.0", "1.5", "-0.2", "nan"] {
        let e = config_error(&format!(
            "[domain]\nkind = \"car-sd\"\n[trpo]\nfvp_subsample = {bad}\n"
        ));
        assert!(
            e.contains("trpo.fvp_subsample") && e.contains("(0, 1]"),
            "{e}"
        );
    }
    let e = config_error("[domain]\nkind = \"hybrid\"\n[basis]\nkind = \"trpo\"\n");
    assert!(e.contains("basis.kind") && e.contains("LQR"), "{e}");
    let e = config_error("[domain]\nkind = \"car-barrier\"\nbarrier = [0.1, -0.1, -1.0, 1.0]\n");
    assert!(e.contains("domain.barrier"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[service]\nmax_workers = 0\n");
    assert!(e.contains("service.max_workers"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[service]\nheartbeat_seconds = -1.0\n");
    assert!(e.contains("service.heartbeat_seconds"), "{e}");
    let e = config_error("[domain]\nkind = \"car-sd\"\n[service.tls]\ncert = \"a.pem\"\n");
    assert!(e.contains("key"), "a TLS section without its key: {e}");
}

fn lqr_file() -> PolicyFile {
    let params = LqrParameters {
        gain: vec![vec![0.5, 0.0], vec![0.0, 0.5]],
        u_max: 0.5,
    };
    PolicyFile::new(
        "lqr-test",
        2,
        ActionSpace::Continuous {
            dim: 2,
            max_norm: 0.5,
        },
        PolicyParameters::Lqr(params),
    )
}

fn rbf_file() -> PolicyFile {
    let params = RbfQParameters {
        centres: vec![vec![0.0, 0.0, 0.0, 0.0], vec![1.0, 0.5, 0.1, 3.0]],
        widths: vec![0.5, 0.5, 0.1, 0.6],
        angular: vec![false, false, false, true],
        normalized: true,
        cutoff: 2.5,
        actions: 9,
        weights: (0..18).map(|i| i as f64 * 0.1 + 1.0 / 3.0).collect(),
    };
    PolicyFile::new(
        "rbf-test",
        4,
        ActionSpace::Discrete { n: 9 },
        PolicyParameters::RbfQ(params),
    )
}

#[test]
fn policy_files_round_trip_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    for file in [lqr_file(), rbf_file()] {
        let path = dir.path().join(format!("{}.policy.json", file.name));
        file.save(&path).unwrap();
        let loaded = PolicyFile::load(&path).unwrap();
        assert_eq!(loaded, file);
        assert_eq!(loaded.to_bytes(), file.to_bytes());
    }
}

#[test]
fn a_truncated_policy_file_is_an_error_naming_the_file() {
    let bytes = rbf_file().to_bytes();
    for cut in [0, 10, bytes.len() / 2, bytes.len() - 1] {
        let e = PolicyFile::from_bytes(&bytes[..cut], Path::new("p.policy.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("p.policy.json") && (e.contains("EOF") || e.contains("not a valid")),
            "cut {cut}: {e}"
        );
    }
}

#[test]
fn a_policy_file_of_another_format_or_version_says_so() {
    let mut v: serde_json::Value = serde_json::from_slice(&lqr_file().to_bytes()).unwrap();
    v["version"] = 7.into();
    let e = PolicyFile::from_bytes(v.to_string().as_bytes(), Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("version") && e.contains('7'), "{e}");
    let e = PolicyFile::from_bytes(br#"{"format": "onnx"}"#, Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("format") && e.contains("onnx"), "{e}");
}

#[test]
fn inconsistent_policy_parameters_are_named() {
    let mut f = rbf_file();
    if let PolicyParameters::RbfQ(p) = &mut f.policy {
        p.weights.pop();
    }
    let e = PolicyFile::from_bytes(&f.to_bytes(), Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("17 weights") && e.contains("2 kernels x 9 actions"),
        "{e}"
    );

    let mut f = rbf_file();
    f.obs_dim = 3;
    let e = PolicyFile::from_bytes(&f.to_bytes(), Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("obs_dim 3"), "{e}");

    let mut f = lqr_file();
    f.action_space = ActionSpace::Discrete { n: 9 };
    let e = PolicyFile::from_bytes(&f.to_bytes(), Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("action space"), "{e}");

    let mut v: serde_json::Value = serde_json::from_slice(&lqr_file().to_bytes()).unwrap();
    v["policy"]["gain"][0][0] = "x".into();
    let e = PolicyFile::from_bytes(v.to_string().as_bytes(), Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("p.json") && e.contains("invalid type"), "{e}");
}

#[test]
fn a_policy_that_does_not_fit_the_domain_says_why() {
    let car = CarSdConfig::default().build();
    let hybrid = HybridConfig::default().build();
    let rbf = rbf_file().build().unwrap();
    let lqr = lqr_file().build().unwrap();
    assert!(rbf.fits(&car).is_ok());
    assert!(lqr.fits(&hybrid).is_ok());
    let e = lqr.fits(&car).unwrap_err().to_string();
    assert!(
        e.contains("observes 2 dimensions, the domain gives 4"),
        "{e}"
    );
    let e = rbf.fits(&hybrid).unwrap_err().to_string();
    assert!(e.contains("observes 4"), "{e}");
}

/// Values that once hung a learner or its workers, or grew memory without bound
/// (issue 12, case 3): each is refused at load, naming its key.
#[test]
fn values_that_would_make_the_work_endless_or_unbounded_are_refused() {
    let car = "[domain]\nkind = \"car-sd\"\n";
    let map_at: Vec<String> = (1..=100).map(|i| i.to_string()).collect();
    let cases = [
        (
            "[domain]\nkind = \"car-sd\"\ndt = 1e12\n".to_string(),
            "domain.dt",
        ),
        (
            "[domain]\nkind = \"car-sd\"\ndt = 1e308\n".to_string(),
            "domain.dt",
        ),
        (
            "[domain]\nkind = \"car-sd\"\n[domain.car]\nlength = 1e-300\n".to_string(),
            "domain.car.length",
        ),
        (
            "[domain]\nkind = \"car-barrier\"\ngoal = [100.0, 100.0]\n".to_string(),
            "domain.goal",
        ),
        (
            format!("{car}[train]\nhidden_sizes = [3000000000]\n"),
            "train.hidden_sizes",
        ),
        (
            format!("{car}[train]\ngru_hidden = 1000000000\n"),
            "train.gru_hidden",
        ),
        (
            format!("{car}[train]\nbatch_size = 4611686018427387904\n"),
            "train.batch_size",
        ),
        (
            format!("{car}[train]\nmap_at = [{}]\n", map_at.join(", ")),
            "train.map_at",
        ),
        (
            format!("{car}[basis]\ndistractors = 100000000\n"),
            "basis.distractors",
        ),
        (
            format!("{car}[service]\nmin_workers = 300\nmax_workers = 256\n"),
            "service.min_workers",
        ),
        (
            "[domain]\nkind = \"hybrid\"\nmap_size = 1e300\n".to_string(),
            "domain.map_size",
        ),
    ];
    for (text, key) in cases {
        let e = config_error(&text);
        assert!(e.contains(key) && e.contains("exp.toml"), "{text}: {e}");
    }
}

/// A weight changed in a policy file's text (issue 19, case 6: a basis-cache policy
/// with negated weights, an edited policy.json under `learner eval`, were used
/// silently) is an error naming the file; a file of an older release, without a
/// checksum, still loads.
#[test]
fn an_edited_policy_file_fails_its_checksum() {
    let mut v: serde_json::Value = serde_json::from_slice(&lqr_file().to_bytes()).unwrap();
    assert!(v["checksum"].is_u64(), "{v}");
    let gain = v["policy"]["gain"][0][0].as_f64().unwrap();
    v["policy"]["gain"][0][0] = (-gain).into();
    let e = PolicyFile::from_bytes(v.to_string().as_bytes(), Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("p.json") && e.contains("checksum does not match"),
        "{e}"
    );
    v.as_object_mut().unwrap().remove("checksum");
    PolicyFile::from_bytes(v.to_string().as_bytes(), Path::new("p.json")).unwrap();
}
