//! The docker-compose cluster of deploy/ on the local Docker engine: builds the
//! images (the base image by debootstrap when it is missing), runs a Car-SD
//! experiment on 1 learner + 2 worker containers and checks it against the local run
//! of the same config; then, in a second run, kills a worker container, cuts another
//! off the network for longer than the timeouts and restarts the learner container,
//! and checks the results are still identical. The results are on a host bind
//! mount, the learner's /metrics is scraped from the host mid-run, and each run ends
//! with every container exited 0 by itself (workers run with `--once`).
//!
//! Skipped, with a message saying so, when no Docker engine answers.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use metapolicy_tests::docker::{
    build_images, cluster_experiment, docker, docker_ok, engine_answers, local_reference_run,
    owner, run_locally, say,
};
use metapolicy_tests::{assert_same_run, free_port, http, metric_sample, workspace};

/// How the engine's Compose is spelled here: `docker compose` or `docker-compose`.
fn compose_program() -> Option<Vec<&'static str>> {
    let works = |program: &str, args: &[&str]| {
        Command::new(program)
            .args(args)
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if works("docker", &["compose", "version"]) {
        Some(vec!["docker", "compose"])
    } else if works("docker-compose", &["version"]) {
        Some(vec!["docker-compose"])
    } else {
        None
    }
}

/// One compose project (its own containers and network, its results in `runs` on
/// the host), taken down when dropped.
struct Cluster {
    program: Vec<&'static str>,
    project: String,
    config: PathBuf,
    runs: PathBuf,
    metrics_port: u16,
}

impl Cluster {
    fn compose(&self, args: &[&str]) -> Output {
        let file = workspace().join("deploy/docker-compose.yml");
        let mut command = Command::new(self.program[0]);
        command
            .args(&self.program[1..])
            .args(["-p", &self.project, "-f", file.to_str().unwrap()])
            .args(args)
            .env("METAPOLICY_CONFIG", &self.config)
            .env("METAPOLICY_RUNS", &self.runs)
            .env("METAPOLICY_METRICS_PORT", self.metrics_port.to_string())
            .env("METAPOLICY_USER", owner(&self.runs));
        command.output().expect("running compose")
    }

    fn compose_ok(&self, args: &[&str]) -> String {
        let out = self.compose(args);
        assert!(
            out.status.success(),
            "compose {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    }

    /// Container ids of a service.
    fn containers(&self, service: &str) -> Vec<String> {
        self.compose_ok(&["ps", "-q", service])
            .lines()
            .map(str::to_string)
            .collect()
    }

    fn learner(&self) -> String {
        self.containers("learner")
            .pop()
            .expect("a learner container")
    }

    fn learner_log(&self) -> String {
        let out = docker(&["logs", &self.learner()]);
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr)
    }

    /// A run directory of the cluster (`/runs/...` in the learner container) on the
    /// host.
    fn on_host(&self, run_dir: &str) -> PathBuf {
        self.runs
            .join(run_dir.strip_prefix("/runs/").expect("a run under /runs"))
    }

    /// Completed iterations of the run in `run_dir`, read on the host.
    fn iterations_done(&self, run_dir: &str) -> usize {
        std::fs::read_to_string(self.on_host(run_dir).join("progress.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    }

    fn wait_for_iterations(&self, run_dir: &str, n: usize) {
        let deadline = Instant::now() + Duration::from_secs(300);
        while self.iterations_done(run_dir) < n {
            assert!(
                Instant::now() < deadline,
                "no iteration {n}:\n{}",
                self.learner_log()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Waits for the learner container to exit 0 (its run finished).
    fn wait_for_learner_exit(&self) {
        self.wait_for_exit(&self.learner(), Duration::from_secs(300));
    }

    /// Waits for `container` to exit by itself, and asserts it exited 0.
    fn wait_for_exit(&self, container: &str, limit: Duration) {
        let deadline = Instant::now() + limit;
        loop {
            let state = docker_ok(&[
                "inspect",
                "-f",
                "{{.State.Status}} {{.State.ExitCode}}",
                container,
            ]);
            if state.starts_with("exited") {
                let log = docker(&["logs", container]);
                assert_eq!(
                    state,
                    "exited 0",
                    "{container}: {}",
                    String::from_utf8_lossy(&log.stderr)
                );
                return;
            }
            assert!(
                Instant::now() < deadline,
                "container {container} did not finish ({state}):\n{}",
                self.learner_log()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Waits for the learner and then every worker to exit 0 by themselves.
    fn wait_for_the_run_to_end(&self) {
        self.wait_for_learner_exit();
        for worker in self.containers("worker") {
            self.wait_for_exit(&worker, Duration::from_secs(60));
        }
    }

    /// The learner's /metrics, from the host.
    fn scrape(&self) -> Option<String> {
        match http(
            &format!("127.0.0.1:{}", self.metrics_port),
            "GET",
            "/metrics",
        ) {
            Some((200, body)) => Some(body),
            _ => None,
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = self.compose(&["down", "--remove-orphans", "-t", "5"]);
    }
}

/// Iterations of the experiment: enough that the faults below, one after another,
/// all land before the run ends. 60 took ~25 s on the first 2-core host and ~7 s on a
/// faster one, where the run ended before the cut-off worker had rejoined; 200 take
/// ~25 s on the faster host.
const ITERATIONS: usize = 200;

/// Iterations of the fault-free run: it shows the documented `up` and the results
/// matching, for which a few iterations do (it was 200, ~40 s of CI).
const PLAIN_ITERATIONS: usize = 20;

#[test]
fn a_compose_cluster_gives_the_local_runs_results_through_faults() {
    let (Some(program), true) = (compose_program(), engine_answers()) else {
        say(
            "SKIPPED a_compose_cluster_gives_the_local_runs_results_through_faults: no Docker engine with Compose answers here",
        );
        return;
    };
    let started = Instant::now();
    build_images();
    say(&format!(
        "docker cluster: images ready after {:?}",
        started.elapsed()
    ));

    // The local run on this host, basis policies trained here (shared with the
    // Swarm test).
    let dir = tempfile::tempdir().unwrap();
    let (local, cache) = local_reference_run(Path::new(env!("CARGO_TARGET_TMPDIR")), ITERATIONS);
    let local_plain = dir.path().join("local-plain");
    run_locally(
        &dir.path().join("local-plain.toml"),
        &local_plain,
        &cache,
        PLAIN_ITERATIONS,
    );

    // The cluster trains its own basis policies in the learner container: the same
    // bits, or nothing below matches.
    let config = dir.path().join("cluster.toml");
    std::fs::write(
        &config,
        cluster_experiment("/runs/plain", true, "/runs/basis-cache", PLAIN_ITERATIONS),
    )
    .unwrap();
    let runs = dir.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let cluster = Cluster {
        program,
        project: format!("metapolicy-test-{}", std::process::id()),
        config: config.clone(),
        runs,
        metrics_port: free_port(),
    };
    // As deploy/README.md says to: in the foreground, to the end, with the
    // learner's exit code (Compose stops the rest once one container exits: the
    // learner tells its workers the run is finished only after writing its files).
    cluster.compose_ok(&["up", "--scale", "worker=2", "--exit-code-from", "learner"]);
    let exited =
        |c: &str| docker_ok(&["inspect", "-f", "{{.State.Status}} {{.State.ExitCode}}", c]);
    assert_eq!(exited(&cluster.learner()), "exited 0");
    for worker in cluster.containers("worker") {
        assert_eq!(exited(&worker), "exited 0", "worker {worker}");
    }
    let plain = cluster.on_host("/runs/plain");
    assert_same_run(&plain, &local_plain);
    say(&format!(
        "docker cluster: fault-free run matched after {:?}",
        started.elapsed()
    ));

    // The same experiment again (another run directory), with faults, in the
    // background: each container must exit 0 by itself.
    std::fs::write(
        &config,
        cluster_experiment("/runs/faults", true, "/runs/basis-cache", ITERATIONS),
    )
    .unwrap();
    let workers = cluster.containers("worker");
    assert_eq!(workers.len(), 2, "two worker containers");
    cluster.compose_ok(&["up", "-d", "--scale", "worker=2"]);
    assert_eq!(
        cluster.containers("worker"),
        workers,
        "the same two workers"
    );
    cluster.wait_for_iterations("/runs/faults", 2);
    // Its metrics, scraped from the host mid-run: the iteration, both workers.
    let scrape = cluster.scrape().expect("the learner's /metrics");
    assert!(
        metric_sample(&scrape, "metapolicy_iteration").is_some_and(|i| i >= 2.0),
        "{scrape}"
    );
    assert_eq!(
        metric_sample(&scrape, "metapolicy_workers_connected"),
        Some(2.0),
        "{scrape}"
    );
    // The learner's health check (grpc.health.v1 through `worker health`) passes
    // while its run takes workers.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let health = docker_ok(&[
            "inspect",
            "-f",
            "{{.State.Health.Status}}",
            &cluster.learner(),
        ]);
        if health == "healthy" {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the learner's health check says {health}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    // A worker container dies mid-iteration and is started again (Docker's restart
    // policy leaves a killed container down: an operator's or supervisor's job).
    docker_ok(&["kill", &workers[0]]);
    docker_ok(&["start", &workers[0]]);
    // Another is cut off from the network for longer than the episode timeout and
    // the heartbeat silence limit, then comes back and must rejoin by itself.
    cluster.wait_for_iterations("/runs/faults", 4);
    let network = format!("{}_default", cluster.project);
    let name = docker_ok(&["inspect", "-f", "{{.Config.Hostname}}", &workers[1]]);
    let joined = |log: &str| {
        log.lines()
            .filter(|l| l.contains("worker connected") && l.contains(&name))
            .count()
    };
    let before = joined(&cluster.learner_log());
    docker_ok(&["network", "disconnect", &network, &workers[1]]);
    std::thread::sleep(Duration::from_secs(5));
    docker_ok(&["network", "connect", &network, &workers[1]]);
    let deadline = Instant::now() + Duration::from_secs(60);
    while joined(&cluster.learner_log()) <= before {
        assert!(
            Instant::now() < deadline,
            "worker {name} did not rejoin:\n{}",
            cluster.learner_log()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // The learner container is restarted mid-run: it checkpoints, comes back with
    // --resume-if-present, and the workers find it again.
    let done = cluster.iterations_done("/runs/faults");
    assert!(
        done + 1 < ITERATIONS,
        "the run ended before the learner could be restarted ({done} iterations)"
    );
    docker_ok(&["restart", "-t", "30", &cluster.learner()]);
    cluster.wait_for_the_run_to_end();
    assert!(
        cluster.learner_log().contains("resuming"),
        "the restarted learner did not resume:\n{}",
        cluster.learner_log()
    );
    let faults = cluster.on_host("/runs/faults");
    assert_same_run(&faults, &local);

    // `down` leaves nothing behind.
    let project = cluster.project.clone();
    drop(cluster);
    let label = format!("label=com.docker.compose.project={project}");
    assert_eq!(docker_ok(&["ps", "-aq", "--filter", &label]), "");
    assert_eq!(docker_ok(&["volume", "ls", "-q", "--filter", &label]), "");
    assert_eq!(docker_ok(&["network", "ls", "-q", "--filter", &label]), "");
    say(&format!(
        "docker cluster: faults run matched, test took {:?}",
        started.elapsed()
    ));
}
