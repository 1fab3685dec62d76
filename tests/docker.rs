//! What the tests on the local Docker engine share: running `docker`, building the
//! image from this build's binaries, the cluster's Car-SD experiment, and saying
//! what they do past the harness's output capture.

use std::process::{Command, Output};

use crate::{binary, workspace};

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

/// `uid:gid` of `path`'s owner: containers write results as it.
pub fn owner(path: &std::path::Path) -> String {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).expect("the results directory");
    format!("{}:{}", m.uid(), m.gid())
}
