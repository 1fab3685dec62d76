//! deploy/docker-stack.yml on the local engine's Swarm: `docker swarm init` (a node
//! of its own), the token as a Swarm secret and the experiment as a Swarm config,
//! `docker stack deploy`, a Car-SD run by 1 learner task and 2 worker tasks whose
//! progress.csv and parameters equal the local run's, with a worker task's container
//! killed mid-run and replaced by Swarm and the workers scaled to 3 while it runs;
//! then the stack removed and the swarm left, nothing of it behind.
//!
//! Skipped, with a message saying so, when no Docker engine answers, or when the
//! engine is in a swarm already (the test does not touch a swarm it did not make).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use metapolicy_tests::docker::{
    build_images, cluster_experiment, docker, docker_ok, engine_answers, local_reference_run,
    owner, say,
};
use metapolicy_tests::{assert_same_run, workspace};

/// Enough iterations that a killed worker's replacement joins before the end (the
/// compose test's fault run: ~25 s on a fast host).
const ITERATIONS: usize = 200;

/// A swarm this test made, with one stack on it; dropped, it removes the stack, its
/// secret and config, leaves the swarm, and checks nothing is left.
struct Swarm {
    stack: String,
    secret: String,
    config_name: String,
    config: PathBuf,
    runs: PathBuf,
    /// `swarm init` made the engine's docker_gwbridge network (leaving keeps it).
    made_gwbridge: bool,
}

impl Swarm {
    fn deploy(&self) -> Output {
        Command::new("docker")
            .args(["stack", "deploy", "--detach=true", "-c"])
            .arg(workspace().join("deploy/docker-stack.yml"))
            .arg(&self.stack)
            .env("METAPOLICY_RUNS", &self.runs)
            .env("METAPOLICY_USER", owner(&self.runs))
            .env("METAPOLICY_CONFIG", &self.config)
            .env("METAPOLICY_CONFIG_NAME", &self.config_name)
            .env("METAPOLICY_TOKEN_SECRET", &self.secret)
            .env("METAPOLICY_WORKERS", "2")
            .output()
            .expect("docker stack deploy")
    }

    /// Running containers of one of the stack's services.
    fn containers(&self, service: &str) -> Vec<String> {
        let filter = format!(
            "label=com.docker.swarm.service.name={}_{service}",
            self.stack
        );
        docker_ok(&["ps", "-q", "--filter", &filter])
            .lines()
            .map(str::to_string)
            .collect()
    }

    /// Every container of the stack, running or not.
    fn all_containers(&self) -> Vec<String> {
        let filter = format!("label=com.docker.stack.namespace={}", self.stack);
        docker_ok(&["ps", "-aq", "--filter", &filter])
            .lines()
            .map(str::to_string)
            .collect()
    }

    fn learner_log(&self) -> String {
        let out = docker(&[
            "service",
            "logs",
            "--raw",
            &format!("{}_learner", self.stack),
        ]);
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr)
    }

    fn iterations_done(&self, run: &str) -> usize {
        std::fs::read_to_string(self.runs.join(run).join("progress.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    }

    fn wait_for(&self, what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
        let deadline = Instant::now() + limit;
        while !done() {
            assert!(
                Instant::now() < deadline,
                "{what}: not in {limit:?}\n{}",
                self.learner_log()
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    /// The state of the stack's tasks of `service` (`Complete`, `Running`, ...).
    fn task_states(&self, service: &str) -> Vec<String> {
        docker_ok(&[
            "service",
            "ps",
            "--format",
            "{{.CurrentState}}",
            &format!("{}_{service}", self.stack),
        ])
        .lines()
        .map(|l| l.split_whitespace().next().unwrap_or("").to_string())
        .collect()
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        let _ = docker(&["stack", "rm", &self.stack]);
        // The stack's containers and network go asynchronously.
        let deadline = Instant::now() + Duration::from_secs(60);
        while !self.all_containers().is_empty() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(500));
        }
        let _ = docker(&["secret", "rm", &self.secret]);
        let _ = docker(&["config", "rm", &self.config_name]);
        let _ = docker(&["swarm", "leave", "--force"]);
        if self.made_gwbridge {
            let _ = docker(&["network", "rm", "docker_gwbridge"]);
        }
    }
}

#[test]
fn a_swarm_stack_gives_the_local_runs_results_through_a_killed_worker() {
    if !engine_answers() {
        say(
            "SKIPPED a_swarm_stack_gives_the_local_runs_results_through_a_killed_worker: no Docker engine answers here",
        );
        return;
    }
    let state = docker_ok(&["info", "--format", "{{.Swarm.LocalNodeState}}"]);
    if state != "inactive" {
        say(&format!(
            "SKIPPED a_swarm_stack_gives_the_local_runs_results_through_a_killed_worker: this engine is in a swarm already ({state}); the test does not touch a swarm it did not make"
        ));
        return;
    }
    let started = Instant::now();
    build_images();

    // The local run on this host, its basis policies trained here (shared with the
    // Compose test).
    let dir = tempfile::tempdir().unwrap();
    let (local, _) = local_reference_run(Path::new(env!("CARGO_TARGET_TMPDIR")), ITERATIONS);
    say(&format!(
        "docker swarm: image and local run ready after {:?}",
        started.elapsed()
    ));

    let config = dir.path().join("cluster.toml");
    std::fs::write(
        &config,
        cluster_experiment("/runs/swarm", true, "/runs/basis-cache", ITERATIONS),
    )
    .unwrap();
    let runs = dir.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let id = std::process::id();
    let gwbridge = || {
        docker(&["network", "inspect", "docker_gwbridge"])
            .status
            .success()
    };
    let made_gwbridge = !gwbridge();
    docker_ok(&["swarm", "init", "--advertise-addr", "127.0.0.1"]);
    let swarm = Swarm {
        stack: format!("metapolicy-test-{id}"),
        secret: format!("metapolicy-test-{id}-token"),
        config_name: format!("metapolicy-test-{id}-experiment"),
        config,
        runs: runs.clone(),
        made_gwbridge,
    };
    let mut secret = Command::new("docker")
        .args(["secret", "create", &swarm.secret, "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    {
        use std::io::Write;
        let mut stdin = secret.stdin.take().unwrap();
        stdin
            .write_all(format!("swarm-test-{id}\n").as_bytes())
            .unwrap();
    }
    assert!(secret.wait().unwrap().success(), "docker secret create");

    let deployed = swarm.deploy();
    let said = String::from_utf8_lossy(&deployed.stdout).to_string()
        + &String::from_utf8_lossy(&deployed.stderr);
    assert!(deployed.status.success(), "docker stack deploy: {said}");
    assert!(!said.contains("Ignoring unsupported options"), "{said}");

    // Mid-run, a worker task's container is killed: Swarm starts another task,
    // which joins the run.
    swarm.wait_for("iteration 3", Duration::from_secs(300), || {
        swarm.iterations_done("swarm") >= 3
    });
    let workers = swarm.containers("worker");
    assert_eq!(workers.len(), 2, "two worker tasks: {workers:?}");
    let joined = |log: &str| log.matches("worker connected").count();
    let before = joined(&swarm.learner_log());
    docker_ok(&["kill", &workers[0]]);
    swarm.wait_for("a replacement worker task", Duration::from_secs(60), || {
        let now = swarm.containers("worker");
        now.len() == 2 && !now.contains(&workers[0])
    });
    swarm.wait_for("the replacement joining", Duration::from_secs(60), || {
        joined(&swarm.learner_log()) > before
    });
    let at_rejoin = swarm.iterations_done("swarm");
    assert!(
        at_rejoin < ITERATIONS,
        "the run ended before the replacement joined"
    );
    say(&format!(
        "docker swarm: the replacement joined at iteration {at_rejoin}, after {:?}",
        started.elapsed()
    ));
    // Scaled while it runs, as deploy/README.md says: a third worker task joins.
    let before = joined(&swarm.learner_log());
    docker_ok(&[
        "service",
        "scale",
        "--detach",
        &format!("{}_worker=3", swarm.stack),
    ]);
    swarm.wait_for("a third worker joining", Duration::from_secs(60), || {
        joined(&swarm.learner_log()) > before
    });
    assert!(
        swarm.iterations_done("swarm") < ITERATIONS,
        "the run ended before the third worker joined"
    );

    // The learner's task completes (exit 0) once the run is finished, and so do the
    // workers' (`--once`): no restart of a finished run.
    swarm.wait_for(
        "the learner's task to complete",
        Duration::from_secs(300),
        || {
            swarm
                .task_states("learner")
                .first()
                .is_some_and(|s| s == "Complete")
        },
    );
    swarm.wait_for(
        "the workers' tasks to complete",
        Duration::from_secs(60),
        || swarm.containers("worker").is_empty(),
    );
    let swarm_run = runs.join("swarm");
    assert_same_run(&swarm_run, &local);
    let stack = swarm.stack.clone();
    drop(swarm);

    // Nothing left: no container, network, secret or config of the stack, no swarm.
    let label = format!("label=com.docker.stack.namespace={stack}");
    assert_eq!(docker_ok(&["ps", "-aq", "--filter", &label]), "");
    assert_eq!(docker_ok(&["network", "ls", "-q", "--filter", &label]), "");
    assert_eq!(
        docker_ok(&["info", "--format", "{{.Swarm.LocalNodeState}}"]),
        "inactive"
    );
    assert_eq!(gwbridge(), !made_gwbridge, "docker_gwbridge left behind");
    say(&format!(
        "docker swarm: matched the local run and left nothing behind, after {:?}",
        started.elapsed()
    ));
}
