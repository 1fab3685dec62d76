//! Configs are resolved once, at load: every path in them is absolute afterwards,
//! relative ones taken against the config file's directory (the run directory and
//! basis cache against the current one), so nothing downstream sees a relative path.

use std::path::Path;

use metapolicy_common::config::ExperimentConfig;

const CONFIG: &str = r#"
seed = 3

[domain]
kind = "car-sd"

[basis]
files = ["policies/d1.policy.json", "/elsewhere/d2.policy.json"]
from = "../other.toml"

[service]
listen = "127.0.0.1:0"

[service.tls]
cert = "certs/server.pem"
key = "certs/server.key"
client_ca = "ca.pem"
"#;

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn every_path_is_absolute_after_load_and_relative_ones_sit_beside_the_config() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("experiments");
    let cfg = ExperimentConfig::load(&write(&dir, "split.toml", CONFIG)).unwrap();
    let tls = cfg.service.tls.as_ref().unwrap();
    assert_eq!(tls.cert, dir.join("certs/server.pem"));
    assert_eq!(tls.key, dir.join("certs/server.key"));
    assert_eq!(tls.client_ca.as_deref(), Some(dir.join("ca.pem").as_path()));
    assert_eq!(cfg.basis.files[0], dir.join("policies/d1.policy.json"));
    assert_eq!(cfg.basis.files[1], Path::new("/elsewhere/d2.policy.json"));
    assert_eq!(
        cfg.basis.from.as_deref(),
        Some(dir.join("../other.toml").as_path())
    );
    // The defaults: runs/<stem>-<hash of the results table>-seed<seed> and
    // runs/basis-cache, from the current directory.
    let cwd = std::env::current_dir().unwrap();
    let name = cfg
        .run
        .dir
        .as_ref()
        .unwrap()
        .strip_prefix(cwd.join("runs"))
        .unwrap();
    let name = name.to_str().unwrap();
    assert!(
        name.starts_with("split-")
            && name.ends_with("-seed3")
            && name.len() == "split-".len() + 8 + "-seed3".len(),
        "{name}"
    );
    assert_eq!(cfg.run.basis_cache, Some(cwd.join("runs/basis-cache")));
    // Resolving again (a derived experiment, a run's own config.toml) changes nothing.
    let mut again = cfg.clone();
    again
        .resolve_paths(Path::new("/somewhere/else.toml"))
        .unwrap();
    assert_eq!(again, cfg);
    // The run's resolved config reads back as the same config.
    let written = write(tmp.path(), "config.toml", &cfg.to_toml());
    let mut back = ExperimentConfig::load(&written).unwrap();
    back.service.token = cfg.service.token.clone();
    assert_eq!(back, cfg);
}

#[test]
fn an_empty_run_directory_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let text = "[domain]\nkind = \"car-sd\"\n\n[run]\ndir = \"\"\n";
    let e = ExperimentConfig::load(&write(tmp.path(), "empty.toml", text)).unwrap_err();
    let message = e.to_string();
    assert!(
        message.contains("run.dir") && message.contains("empty.toml"),
        "{message}"
    );
}

/// A malformed `token` line is not echoed in the error (issue 12, case 9).
#[test]
fn a_malformed_token_line_is_not_echoed() {
    for line in [
        "token = s3cret-value",
        "token = \"s3cret-value",
        "token s3cret-value",
        "tokn = \"s3cret-value\"",
        "\"token\" = s3cret-value",
    ] {
        let text = format!("[domain]\nkind = \"car-sd\"\n\n[service]\n{line}\n");
        let e = ExperimentConfig::from_toml(&text, Path::new("exp.toml"))
            .unwrap_err()
            .to_string();
        assert!(!e.contains("s3cret"), "{line}: {e}");
        assert!(e.contains("exp.toml"), "{e}");
    }
}

/// An empty or blank token is no token: refused at load, by name.
#[test]
fn a_blank_token_is_refused() {
    for token in ["\"\"", "\"   \""] {
        let text = format!("[domain]\nkind = \"car-sd\"\n\n[service]\ntoken = {token}\n");
        let e = ExperimentConfig::from_toml(&text, Path::new("exp.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("service.token"), "{e}");
    }
}
