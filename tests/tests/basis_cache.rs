//! The basis cache is checked, not trusted (issue 12, case 4): an entry whose index
//! is swapped, duplicated or cut short, whose policy holds a 1e308 parameter, or
//! whose policy belongs to another domain is made again, with a warning, and the run
//! gives the results it gives from a sound entry. (Hybrid Control's LQR basis
//! policies are computed in milliseconds, so each case is cheap.)

use std::path::{Path, PathBuf};

use metapolicy_common::domains::ActionSpace;
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::policies::random::RandomParameters;
use metapolicy_tests::{final_parameters, progress_without_time, run};

fn config(dir: &Path, name: &str, cache: &Path) -> (PathBuf, PathBuf) {
    let run_dir = dir.join(format!("{name}-run"));
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!(
            "seed = 0\n[domain]\nkind = \"hybrid\"\nmodels = 4\nmap_seed = 0\n[basis]\nkind = \"lqr\"\n[train]\npolicy = \"meta\"\niterations = 3\nbatch_size = 1000\nlocal_workers = 2\n[run]\ndir = {run_dir:?}\nbasis_cache = {cache:?}\n"
        ),
    )
    .unwrap();
    (path, run_dir)
}

/// Runs a config; returns (stderr, progress without time, final parameters).
fn run_it(path: &Path, run_dir: &Path) -> (String, Vec<String>, Vec<f64>) {
    let out = run("learner", &["--config", path.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    (
        err,
        progress_without_time(run_dir),
        final_parameters(run_dir),
    )
}

#[test]
fn a_damaged_cache_entry_is_made_again_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let (path, run_dir) = config(dir.path(), "sound", &cache);
    let (_, progress, parameters) = run_it(&path, &run_dir);
    let entry = std::fs::read_dir(&cache)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let index = entry.join("policies.txt");
    let sound_index = std::fs::read_to_string(&index).unwrap();
    let policy = |i: usize| entry.join(format!("hybrid-lqr-{i}.policy.json"));
    let sound_policy = std::fs::read_to_string(policy(0)).unwrap();
    let names: Vec<&str> = sound_index.lines().collect();

    type Damage = Box<dyn Fn()>;
    let cases: Vec<(&str, Damage)> = vec![
        ("swapped index", {
            let (index, names) = (
                index.clone(),
                names.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
            );
            Box::new(move || {
                let mut swapped = names.clone();
                swapped.swap(0, 1);
                std::fs::write(&index, swapped.join("\n")).unwrap();
            })
        }),
        ("duplicated entry", {
            let (index, first) = (index.clone(), names[0].to_string());
            Box::new(move || std::fs::write(&index, [first.as_str(); 4].join("\n")).unwrap())
        }),
        ("one-entry index", {
            let (index, first) = (index.clone(), names[0].to_string());
            Box::new(move || std::fs::write(&index, &first).unwrap())
        }),
        ("a 1e308 gain", {
            let (file, text) = (policy(0), sound_policy.clone());
            Box::new(move || {
                let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
                v["policy"]["gain"][0][0] = 1e308.into();
                std::fs::write(&file, v.to_string()).unwrap();
            })
        }),
        ("a policy of another domain", {
            let file = policy(1);
            Box::new(move || {
                PolicyFile::new(
                    "hybrid-lqr-1",
                    4,
                    ActionSpace::Discrete { n: 9 },
                    PolicyParameters::Random(RandomParameters {}),
                )
                .save(&file)
                .unwrap()
            })
        }),
    ];
    for (i, (what, damage)) in cases.iter().enumerate() {
        damage();
        let (path, run_dir) = config(dir.path(), &format!("after-{i}"), &cache);
        let (err, p, w) = run_it(&path, &run_dir);
        assert!(
            err.contains("damaged") && err.contains("training them again"),
            "{what}: {err}"
        );
        assert_eq!(p, progress, "{what}");
        assert_eq!(w, parameters, "{what}");
        // Made again, the entry is sound: the next run loads it without a word.
        let (path, run_dir) = config(dir.path(), &format!("again-{i}"), &cache);
        let (err, _, _) = run_it(&path, &run_dir);
        assert!(!err.contains("damaged"), "{what}: {err}");
    }
}
