//! A report plans its runs in memory from the suite's experiment configs: each run's
//! paths are those its config resolved at load (TLS files, basis files, `basis.from`
//! beside the experiment's config), never re-resolved against the report's output
//! directory, and the shared token survives (no config is re-serialised on the way).

use std::path::Path;

use metapolicy_learner::report::plan::plan;
use metapolicy_learner::report::suite::Suite;

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

#[test]
fn planned_runs_keep_the_paths_their_configs_resolved_and_their_token() {
    let tmp = tempfile::tempdir().unwrap();
    let suite_path = tmp.path().join("suites/mine.toml");
    write(
        &suite_path,
        "seeds = 2\n\n[[experiment]]\nname = \"tls-run\"\nconfig = \"../experiments/tls.toml\"\n",
    );
    write(
        &tmp.path().join("experiments/tls.toml"),
        "[domain]\nkind = \"car-sd\"\n\n[basis]\nfiles = [\"d1.policy.json\"]\n\n[service]\nlisten = \"127.0.0.1:0\"\ntoken = \"s3cret\"\n\n[service.tls]\ncert = \"certs/server.pem\"\nkey = \"certs/server.key\"\n",
    );
    let suite = Suite::load(&suite_path).unwrap();
    let out = tmp.path().join("report-out");
    let runs = plan(&suite, &suite_path, false, &Default::default(), &out).unwrap();
    assert_eq!(runs.len(), 2);
    let experiments = tmp.path().join("suites/../experiments");
    for (seed, r) in runs.iter().enumerate() {
        let cfg = &r.run.config;
        assert_eq!(cfg.seed, seed as u64);
        let tls = cfg.service.tls.as_ref().unwrap();
        assert_eq!(tls.cert, experiments.join("certs/server.pem"));
        assert_eq!(tls.key, experiments.join("certs/server.key"));
        assert_eq!(cfg.basis.files, vec![experiments.join("d1.policy.json")]);
        assert_eq!(cfg.service.token.as_deref(), Some("s3cret"));
        assert_eq!(
            r.dir(),
            std::path::absolute(out.join(format!("runs/tls-run/seed-{seed}"))).unwrap()
        );
        assert!(!r.reusable);
    }
}

#[test]
fn a_section_naming_an_unknown_experiment_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let suite_path = tmp.path().join("suite.toml");
    write(
        &suite_path,
        "[[experiment]]\nname = \"a\"\nconfig = \"a.toml\"\n\n[ucb]\nexperiment = \"b\"\npaper_steps = 4000\nsteps_bound = 5000\n",
    );
    let e = Suite::load(&suite_path).unwrap_err().to_string();
    assert!(e.contains("experiment `b`"), "{e}");
}
