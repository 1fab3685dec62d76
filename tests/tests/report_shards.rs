//! `learner report --shard K/N` and `--merge`: two shards make disjoint shares of a
//! suite's runs that together are all of them, and the report merged from their
//! directories is the report made in one go (report.json, its timing aside, with the
//! experiment whose environment does not start listed as skipped in both); a merge
//! that lacks a shard names the shard it is missing and leaves no --out behind.

use std::path::{Path, PathBuf};
use std::time::Duration;

use metapolicy_tests::{Reaped, car_sd_meta_config, spawn_report};

/// Three small Car-SD experiments, two seeds each, and the Car-SD section over them;
/// and an experiment whose environment server is a program that does not exist, so
/// every report of the suite skips its runs.
fn suite(dir: &Path) -> PathBuf {
    let scratch = dir.join("unused-run");
    let meta = car_sd_meta_config(
        dir,
        "meta",
        0,
        "iterations = 12\nlocal_workers = 1",
        &scratch,
    );
    metapolicy_tests::append(&meta, "[compare]\nbaselines = true\nucb_episodes = 20");
    car_sd_meta_config(
        dir,
        "meta-wide",
        0,
        "iterations = 20\nbatch_size = 2000\nlocal_workers = 1",
        &scratch,
    );
    let new = car_sd_meta_config(
        dir,
        "new",
        0,
        "iterations = 16\nlocal_workers = 1",
        &scratch,
    );
    let text = std::fs::read_to_string(&new)
        .unwrap()
        .replace("policy = \"meta\"", "policy = \"new\"");
    std::fs::write(&new, text).unwrap();
    std::fs::write(
        dir.join("offline.toml"),
        "[domain]\nkind = \"external\"\ncommand = [\"/nonexistent/environment-server\"]\n\
         [train]\npolicy = \"new\"\niterations = 5\n",
    )
    .unwrap();
    let path = dir.join("suite.toml");
    let mut suite = String::from("seeds = 2\n");
    for name in ["meta", "meta-wide", "new", "offline"] {
        suite.push_str(&format!(
            "[[experiment]]\nname = \"{name}\"\nconfig = \"{name}.toml\"\n\n"
        ));
    }
    suite.push_str(
        "[car_sd]\nmeta = \"meta\"\nnew = \"new\"\nsetting = \"a short test\"\n\
         [car_sd.claims]\nmin_ratio = 2.6\nexploration_saving = 0.8\nexploration_level = 70.32\n\
         [car_sd.paper]\nbest_basis = 9.55\nvoting = 31.92\ntransition_estimator = 10.32\n\
         new = 89.16\nnew_iterations = 500\nmeta = 87.90\nmeta_iterations = 100\n",
    );
    std::fs::write(&path, suite).unwrap();
    path
}

/// report.json less its timings (the report's wall clock, and the runs' rollout and
/// update seconds summed: runs made twice take different times).
fn report_json(out: &Path) -> serde_json::Value {
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    for timing in ["seconds", "rollout_seconds", "update_seconds", "probe"] {
        json.as_object_mut().unwrap().remove(timing);
    }
    json
}

/// The run directories (experiment/seed-k) a report's --out holds.
fn runs(out: &Path) -> Vec<String> {
    let mut found = Vec::new();
    let Ok(experiments) = std::fs::read_dir(out.join("runs")) else {
        return found;
    };
    for e in experiments.flatten() {
        for seed in std::fs::read_dir(e.path()).unwrap().flatten() {
            if seed.path().join("summary.json").exists() {
                found.push(format!(
                    "{}/{}",
                    e.file_name().to_string_lossy(),
                    seed.file_name().to_string_lossy()
                ));
            }
        }
    }
    found.sort();
    found
}

#[test]
fn two_shards_merged_give_the_report_made_in_one_go() {
    let dir = tempfile::tempdir().unwrap();
    let suite = suite(dir.path());
    let whole = dir.path().join("whole");
    let status =
        spawn_report(dir.path(), &suite, &whole, &["--jobs", "2"]).wait(Duration::from_secs(300));
    assert!(status.success());

    // The two shards at once, as on two machines.
    let shards = [dir.path().join("shard-1"), dir.path().join("shard-2")];
    let mut running: Vec<Reaped> = shards
        .iter()
        .enumerate()
        .map(|(k, out)| {
            let shard = format!("{}/2", k + 1);
            spawn_report(dir.path(), &suite, out, &["--jobs", "1", "--shard", &shard])
        })
        .collect();
    for shard in &mut running {
        let status = shard.wait(Duration::from_secs(300));
        assert!(status.success(), "{}", shard.log_text());
    }
    for (k, out) in shards.iter().enumerate() {
        assert!(!out.join("report.json").exists(), "a shard wrote a report");
        let record: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("shard.json")).unwrap()).unwrap();
        assert_eq!(record["shard"], k + 1);
        assert_eq!(record["of"], 2);
        // The split gives each shard one of the offline experiment's two seeds.
        assert_eq!(record["skipped"][0]["experiment"], "offline", "{record}");
        assert_eq!(record["skipped"][0]["runs"], 1, "{record}");
    }
    let (first, second) = (runs(&shards[0]), runs(&shards[1]));
    assert!(
        !first.is_empty() && !second.is_empty(),
        "{first:?} {second:?}"
    );
    assert!(
        first.iter().all(|r| !second.contains(r)),
        "{first:?} {second:?}"
    );
    let mut both = [first.clone(), second].concat();
    both.sort();
    assert_eq!(both, runs(&whole));

    // One shard is not enough: the merge names the shard it lacks and writes nothing.
    let partial = dir.path().join("partial");
    let mut lacking = spawn_report(
        dir.path(),
        &suite,
        &partial,
        &["--merge", shards[0].to_str().unwrap()],
    );
    let status = lacking.wait(Duration::from_secs(60));
    assert_eq!(status.code(), Some(1), "{}", lacking.log_text());
    assert!(
        lacking.log_text().contains("shard(s) 2/2 missing"),
        "{}",
        lacking.log_text()
    );
    assert!(!partial.exists(), "a failed merge left its --out behind");

    // A merge of both shards into `out`.
    let merge_into = |out: &Path| {
        let shards = [shards[0].to_str().unwrap(), shards[1].to_str().unwrap()];
        spawn_report(dir.path(), &suite, out, &["--merge", shards[0], shards[1]])
    };
    let merged = dir.path().join("merged");
    let mut merge = merge_into(&merged);
    let status = merge.wait(Duration::from_secs(120));
    assert!(status.success(), "{}", merge.log_text());
    assert_eq!(report_json(&merged), report_json(&whole));
    // The offline experiment's two runs: skipped by the report in one go, and one by
    // each shard, summed by the merge.
    let skipped = &report_json(&whole)["skipped"];
    assert_eq!(skipped[0]["experiment"], "offline", "{skipped}");
    assert_eq!(skipped[0]["runs"], 2, "{skipped}");
    assert!(
        report_json(&whole)["tables"]
            .as_object()
            .is_some_and(|t| !t.is_empty()),
        "the report has no tables to compare"
    );
    let md = std::fs::read_to_string(merged.join("report.md")).unwrap();
    assert!(md.contains("gathered from 2 shards"), "{md}");
    // Nothing was made again: the merge reused every run.
    assert!(md.contains("made 0 run(s)"), "{md}");

    // A shard's finished run with one return changed (issue 19, case 6: the merge
    // gave changed figures and exit 0) is an error naming its progress.csv, and the
    // merge writes nothing.
    let edited_run = shards[0].join("runs").join(&first[0]).join("progress.csv");
    let text = std::fs::read_to_string(&edited_run).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut row: Vec<String> = lines[1].split(',').map(String::from).collect();
    row[1] = (row[1].parse::<f64>().unwrap() + 1.0).to_string();
    lines[1] = row.join(",");
    std::fs::write(&edited_run, lines.join("\n") + "\n").unwrap();
    let refused = dir.path().join("refused");
    let mut merge = merge_into(&refused);
    let status = merge.wait(Duration::from_secs(120));
    let log = merge.log_text();
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(
        log.contains("progress.csv") && log.contains("changed or damaged"),
        "{log}"
    );
    assert!(!refused.exists(), "a refused merge left its --out behind");
}
