//! `learner report --quick` on configs/paper/all.toml, as CI runs it: the report is
//! written, every claim gets a three-valued verdict (or "not measured in quick mode"
//! where the short runs cannot say), the Car-SD ordering holds, and report.json
//! (less its wall-clock seconds) has the recorded bits: recorded before the
//! learner's redesign (issue 11), re-recorded when the TRPO update began summing over
//! fixed shards of the batch (issue 13; the order of the sums changed) and when the
//! verdicts became three-valued with Wilson intervals for rates (issue 14: a seed
//! that never reaches a level now counts at its budget, success means are pooled over
//! the episodes) and the paper's budgets were restored (Car-Barrier 500 iterations,
//! Hybrid 1,500, the noise meta-policies 150: quick mode runs 30% of each), and
//! when Car-SD was calibrated, Hybrid Control's observations scaled and the
//! calibration and noise-regime tables added (issue 14), and when quick mode went
//! from 30% to 15% of each budget (CI time: 218 s -> 145 s for this test's report),
//! and when every claim became named tests over per-seed values kept in report.json,
//! with levels fixed in the suite and success rates over seeds (issue 30), and when
//! a basis set's name stopped depending on the directory the configs are in.

use std::path::Path;

use metapolicy_tests::{binary, fnv1a, workspace};

/// The quick report's report.json without its timings, hashed (see below).
const REPORT_JSON_HASH: u64 = 0x17b1_8bf8_754d_bd8d;

/// `learner report --quick` on the paper's suite, with `extra` arguments, in `cwd`,
/// its stderr in `out`.log; killed if dropped unwaited (a failing test leaves
/// nothing running).
struct QuickReport {
    child: std::process::Child,
    log: std::path::PathBuf,
}

impl QuickReport {
    fn start(cwd: &Path, out: &Path, extra: &[&str]) -> QuickReport {
        let suite = workspace().join("configs/paper/all.toml");
        let log = out.with_extension("log");
        let child = std::process::Command::new(binary("learner"))
            .args(["report", "--quick", "--config", suite.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .current_dir(cwd)
            .env("RUST_LOG", "warn")
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        QuickReport { child, log }
    }

    fn succeeds(mut self) {
        let status = self.child.wait().unwrap();
        assert!(
            status.success(),
            "{}",
            std::fs::read_to_string(&self.log).unwrap_or_default()
        );
    }
}

impl Drop for QuickReport {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// `learner report --verify DIR`.
fn verify(dir: &Path) -> std::process::Output {
    std::process::Command::new(binary("learner"))
        .args(["report", "--verify"])
        .arg(dir)
        .output()
        .unwrap()
}

/// `learner report --verify DIR` finds every verdict as recorded.
fn verifies(dir: &Path) {
    let output = verify(dir);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        String::from_utf8_lossy(&output.stdout)
            .contains("every verdict, test and cited value agrees")
    );
}

/// The quick report as two machines would make it: shards 1/2 and 2/2 at once (one
/// run each at a time: the cores of one unsharded report), then merged. Its
/// report.json is pinned below to the bits the unsharded report gave, so the merge
/// is checked against them too (and tests/tests/report_shards.rs compares a merged
/// report with an unsharded one directly).
#[test]
fn the_quick_report_is_written_and_the_car_sd_ordering_holds() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    // In a scratch directory, so the basis cache (runs/basis-cache) is the test's own,
    // and the shards' shared one (its lock keeps one maker per entry).
    let shards = [dir.path().join("shard-1"), dir.path().join("shard-2")];
    let running: Vec<QuickReport> = shards
        .iter()
        .enumerate()
        .map(|(k, shard)| {
            let which = format!("{}/2", k + 1);
            QuickReport::start(dir.path(), shard, &["--shard", &which, "--jobs", "1"])
        })
        .collect();
    running.into_iter().for_each(QuickReport::succeeds);
    QuickReport::start(
        dir.path(),
        &out,
        &[
            "--merge",
            shards[0].to_str().unwrap(),
            shards[1].to_str().unwrap(),
        ],
    )
    .succeeds();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## Car-SD",
        "## Claims",
        "## Definitions",
        // The markdown embeds the PNGs (written beside the SVGs).
        "(car_sd_curves.png)",
        "## Car-SD with sensing noise",
        "(noise_10.png)",
        "## Car-SD calibration",
        "| slip 0.05, 30 degrees, cost 0.01 (first version, v1)",
        "## Car-SD with sensing noise: where the paper's regime begins",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}:\n{md}");
    }
    let svg = std::fs::read_to_string(out.join("car_sd_curves.svg")).unwrap();
    assert!(svg.contains("TRPO iteration") && svg.contains("meta-policy"));
    // Every figure the markdown embeds is there, as PNG.
    for embedded in md.split("](").skip(1).filter_map(|s| s.split(')').next()) {
        let bytes = std::fs::read(out.join(embedded))
            .unwrap_or_else(|e| panic!("report.md embeds {embedded}: {e}"));
        assert!(
            embedded.ends_with(".png") && &bytes[1..4] == b"PNG",
            "{embedded}"
        );
    }
    // The sensing-noise figure: the quick mode runs its 10% level only.
    let svg = std::fs::read_to_string(out.join("noise_10.svg")).unwrap();
    for label in [
        "meta-policy, GRU",
        "meta-policy, MLP",
        "new policy, GRU",
        "new policy, MLP",
    ] {
        assert!(svg.contains(label), "noise_10.svg lacks {label}");
    }
    assert!(
        !out.join("noise_05.svg").exists(),
        "--quick ran a level it skips"
    );

    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let tables = &report["tables"];
    let mean = |row: &str, what: &str| -> f64 {
        let key = tables
            .as_object()
            .unwrap()
            .keys()
            .find(|k| k.starts_with(row))
            .unwrap_or_else(|| panic!("no row {row} in {tables}"));
        tables[key][what]["mean"].as_f64().unwrap()
    };
    let best_basis = tables
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.starts_with("basis policy"))
        .map(|(_, v)| v["return"]["mean"].as_f64().unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    let best_basis_success = tables
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.starts_with("basis policy"))
        .map(|(_, v)| v["success_rate"]["mean"].as_f64().unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    let (meta, voting) = (mean("meta-policy", "return"), mean("voting", "return"));
    // Every run's own numbers are there, and the table's mean is theirs.
    let runs = report["runs"].as_array().unwrap();
    let meta_runs: Vec<f64> = runs
        .iter()
        .filter(|r| r["experiment"] == "car-sd-meta")
        .map(|r| r["final_return"].as_f64().unwrap())
        .collect();
    assert!(meta_runs.len() >= 2, "{runs:?}");
    let recomputed = meta_runs.iter().sum::<f64>() / meta_runs.len() as f64;
    assert!((recomputed - meta).abs() < 1e-9, "{recomputed} vs {meta}");
    assert!(
        runs.iter()
            .all(|r| r["seed"].is_u64() && r["env_steps"].is_u64())
    );
    // In return the meta-policy beats voting and every basis policy alone.
    assert!(
        meta > voting && meta > best_basis,
        "{meta} {voting} {best_basis}"
    );
    // Voting beats the best basis policy in success rate; in return it does not in
    // our reward setting (see the report and the README), so that is not asserted.
    let (meta_s, voting_s) = (
        mean("meta-policy", "success_rate"),
        mean("voting", "success_rate"),
    );
    assert!(
        meta_s > voting_s && voting_s > best_basis_success,
        "success rates {meta_s} > {voting_s} > {best_basis_success}"
    );
    // The machine's speed at the start and the end, and the report's wall time in
    // its units (timings, so not pinned).
    let probe = &report["probe"];
    for at in ["start", "end"] {
        for update in ["mlp_update_seconds", "gru_update_seconds"] {
            let s = probe[at][update].as_f64().unwrap_or(0.0);
            assert!(s > 0.0 && s < 10.0, "{probe}");
        }
    }
    let units = probe["seconds_in_units"].as_f64().unwrap();
    let unit = probe["unit_seconds"].as_f64().unwrap();
    assert!(
        (units * unit - report["seconds"].as_f64().unwrap()).abs() < 1e-6,
        "{probe}"
    );
    assert!(md.contains("probe units"), "{md}");
    // Every number and word of report.json but the timings, pinned: serde_json's
    // maps are sorted, so the text is canonical.
    let mut pinned = report.clone();
    for timing in ["seconds", "rollout_seconds", "update_seconds", "probe"] {
        pinned.as_object_mut().unwrap().remove(timing);
    }
    let hash = fnv1a(serde_json::to_string(&pinned).unwrap().as_bytes());
    // Which part moved, for a failure on another machine: the runs (simulation and
    // training) or only what the report computes from them.
    let parts: Vec<String> = pinned
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| format!("{k} {:#018x}", fnv1a(v.to_string().as_bytes())))
        .collect();
    println!(
        "report.json hash {hash:#018x}; by key: {}",
        parts.join(", ")
    );
    assert_eq!(
        hash,
        REPORT_JSON_HASH,
        "report.json changed: {hash:#018x}; by key: {}",
        parts.join(", ")
    );

    let claims = report["claims"].as_array().unwrap();
    assert!(claims.len() >= 4, "{claims:?}");
    assert!(
        claims
            .iter()
            .all(|c| c["measured"].as_str().is_some_and(|m| !m.is_empty())),
        "{claims:?}"
    );
    // Three-valued verdicts (and "not measured" with its reason); a claim decided
    // seed by seed says how many seeds agree.
    for c in claims {
        let verdict = c["verdict"].as_str().unwrap_or_default();
        assert!(
            ["holds", "does_not_hold", "inconclusive", "not_measured"].contains(&verdict),
            "{c}"
        );
        if verdict == "not_measured" {
            assert!(c["reason"].as_str().is_some_and(|r| !r.is_empty()), "{c}");
        }
        if let Some(k) = c["seeds_agreeing"].as_u64() {
            assert!(k <= c["seeds"].as_u64().unwrap(), "{c}");
        }
    }
    // What 24-iteration runs cannot reach (the paper's iterations 41-50) and what
    // needs the experiments' budgets are "not measured in quick mode", not verdicts.
    let claim = |prefix: &str| {
        claims
            .iter()
            .find(|c| c["claim"].as_str().unwrap().starts_with(prefix))
            .unwrap_or_else(|| panic!("no claim {prefix}: {claims:?}"))
    };
    for prefix in [
        "Sensing noise: the new policy (GRU and MLP) after",
        "Sensing noise: the meta-policy (GRU and MLP) converges",
        "Hybrid Control: with up to 16 controllers",
    ] {
        let c = claim(prefix);
        assert_eq!(c["verdict"], "not_measured", "{c}");
        assert!(
            c["reason"].as_str().unwrap().starts_with("in quick mode"),
            "{c}"
        );
    }
    assert!(md.contains("not measured in quick mode"), "{md}");
    // Two seeds cannot decide the Car-SD ratio (paired t), and are too few for the
    // sign test of UCB1's per-seed claim (p = 1/4), though both seeds meet it.
    assert_eq!(
        claim("Car-SD: the meta-policy's return is >=")["verdict"],
        "inconclusive"
    );
    let ucb = claim("UCB1 best-in-set");
    assert_eq!(ucb["verdict"], "inconclusive", "{ucb}");
    assert_eq!(
        (ucb["seeds_agreeing"].as_u64(), ucb["seeds"].as_u64()),
        (Some(2), Some(2)),
        "{ucb}"
    );
    // Every verdict recomputes from report.json alone, and one changed number in
    // it fails the check, naming the claim that read it.
    verifies(&out);
    let seed_0 = runs
        .iter()
        .position(|r| r["experiment"] == "car-sd-meta" && r["seed"] == 0)
        .unwrap();
    let mut changed = report.clone();
    let v = changed["runs"][seed_0]["final_return"].as_f64().unwrap();
    changed["runs"][seed_0]["final_return"] = serde_json::json!(v + 1.0);
    let tampered = dir.path().join("tampered");
    std::fs::create_dir_all(&tampered).unwrap();
    std::fs::write(tampered.join("report.json"), changed.to_string()).unwrap();
    let output = verify(&tampered);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(
        stderr.contains("Car-SD: the meta-policy's return is >= 2.6x the next best composition's")
            && stderr.contains("seed 0's value"),
        "{stderr}"
    );
    // Success rates carry intervals over seeds, inside 0-100%.
    for (name, row) in tables.as_object().unwrap() {
        if let Some(rate) = row.get("success_rate").filter(|r| r.get("lower").is_some()) {
            let (lo, hi) = (
                rate["lower"].as_f64().unwrap(),
                rate["upper"].as_f64().unwrap(),
            );
            assert!((0.0..=hi).contains(&lo) && hi <= 1.0, "{name}: {rate}");
        }
    }
}

/// The committed full report (docs/paper-report) recomputes from its report.json:
/// its verdicts, tests and cited cells are what this code gives, on any machine.
#[test]
fn the_committed_full_report_verifies() {
    verifies(&workspace().join("docs/paper-report"));
}
