//! What the tests on the local Docker engine share: running `docker`, building the
//! image from this build's binaries, the cluster's Car-SD experiment and its local
//! run, and saying what they do past the harness's output capture.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::{binary, run_ok, workspace};

/// Writes past the test harness's output capture, so CI logs show it.
pub fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{line}");
}

pub fn docker(args: &[&str]) -> Output {
    Command::new("docker")
        .args(args)
        .output()
        .expect("running docker")
}

/// `docker args`, which must succeed; its stdout, trimmed.
pub fn docker_ok(args: &[&str]) -> String {
    let out = docker(args);
    assert!(
        out.status.success(),
        "docker {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// Whether a Docker engine answers here.
pub fn engine_answers() -> bool {
    Command::new("docker")
        .arg("info")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Builds `metapolicy:local` from this build's binaries (and the base image when
/// it is missing).
pub fn build_images() {
    let build = Command::new("bash")
        .arg(workspace().join("deploy/build-images.sh"))
        .env("BINARIES", binary("learner").parent().unwrap())
        .output()
        .unwrap();
    assert!(
        build.status.success(),
        "building the images: {}{}",
        String::from_utf8_lossy(&build.stdout),
        String::from_utf8_lossy(&build.stderr)
    );
}

/// The clusters' experiment: Car-SD meta-policy, long rollouts (batch 20,000) so
/// faults land mid-iteration, checkpoints every iteration, quick fault detection.
/// `remote`: no local workers, served on 0.0.0.0:50051 for 2 workers at least.
pub fn cluster_experiment(
    run_dir: &str,
    remote: bool,
    basis_cache: &str,
    iterations: usize,
) -> String {
    let service = if remote {
        "[service]\nlisten = \"0.0.0.0:50051\"\nmin_workers = 2\nepisode_timeout_seconds = 2.0\nheartbeat_seconds = 0.5\nmetrics_listen = \"0.0.0.0:9464\"\n"
    } else {
        ""
    };
    let workers = if remote { 0 } else { 2 };
    format!(
        "seed = 5\n[domain]\nkind = \"car-sd\"\n[basis.q_lambda]\nseed = 1\n[train]\npolicy = \"meta\"\niterations = {iterations}\nbatch_size = 20000\ncheckpoint_every = 1\nlocal_workers = {workers}\n[run]\ndir = {run_dir:?}\nbasis_cache = {basis_cache:?}\n{service}"
    )
}

/// The local run of the clusters' experiment (`cluster_experiment` with 2 local
/// workers) that the clusters' runs must equal, and its basis cache: made once per
/// learner binary and iteration count under `tmp` (an integration test's
/// `CARGO_TARGET_TMPDIR`), so the Compose and the Swarm tests do not both make it
/// (in CI the Swarm test's image and local run took 52 s, then 0.4 s). A run
/// stopped half-way is made again.
pub fn local_reference_run(tmp: &Path, iterations: usize) -> (PathBuf, PathBuf) {
    let learner = binary("learner");
    let built = std::fs::metadata(&learner).expect("the learner binary");
    let mut key = std::collections::hash_map::DefaultHasher::new();
    cluster_experiment("run", false, "basis-cache", iterations).hash(&mut key);
    (built.len(), built.modified().ok()).hash(&mut key);
    let dir = tmp.join(format!("cluster-reference-{:016x}", key.finish()));
    let (run, cache) = (dir.join("run"), dir.join("basis-cache"));
    let finished = std::fs::read(run.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|summary| summary.get("evaluation").is_some());
    if !finished {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("the reference run's directory");
        run_locally(&dir.join("local.toml"), &run, &cache, iterations);
    }
    (run, cache)
}

/// Runs the clusters' experiment on this host (2 local workers) into `run`, its
/// config written to `config`.
pub fn run_locally(config: &Path, run: &Path, cache: &Path, iterations: usize) {
    let text = cluster_experiment(
        run.to_str().unwrap(),
        false,
        cache.to_str().unwrap(),
        iterations,
    );
    std::fs::write(config, text).expect("the local run's config");
    run_ok("learner", &["--config", config.to_str().unwrap()]);
}

/// `uid:gid` of `path`'s owner: containers write results as it.
pub fn owner(path: &std::path::Path) -> String {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).expect("the results directory");
    format!("{}:{}", m.uid(), m.gid())
}
