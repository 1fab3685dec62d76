//! Remote workers over gRPC on 127.0.0.1, with the real `learner` and `worker`
//! binaries: every run here must give the same progress.csv (minus time columns) and
//! final parameters as the local run of the same config and seed, whatever happens to
//! its workers, its learner or its network peers.
//!
//! It is longer than 500 lines because its ten fault scenarios share one reference
//! run and one set of helpers (spawning, waiting, comparing); split up, each file
//! would train the reference again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use metapolicy_tests::{
    Reaped, append, car_sd_meta_config, final_parameters, free_port, progress_without_time, run_ok,
};

/// Every run of this file trains the same meta-policy, with one of two configs.
const SEED: u64 = 11;
/// Short iterations: rollouts take ~5 ms of each ~25 ms iteration.
const QUICK: &str = "iterations = 20\ncheckpoint_every = 2";
/// Long rollouts (~100 ms of 20,000 steps per iteration), for faults that must strike
/// while episodes are out with workers.
const LONG: &str = "iterations = 8\nbatch_size = 20000\ncheckpoint_every = 2";
/// Long enough (~100 iterations, a few seconds) that a string of misbehaving
/// clients, one after another, all meet a learner that is still running.
const PATIENT: &str = "iterations = 100\ncheckpoint_every = 10";
/// Long enough for a loaded 2-core machine, short enough to fail a hung run.
const RUN_LIMIT: Duration = Duration::from_secs(180);

/// The local run (two embedded workers) of a config, which every remote run of it
/// must reproduce.
#[derive(Clone)]
struct Reference {
    progress: Vec<String>,
    parameters: Vec<f64>,
}

fn reference(train: &'static str) -> Reference {
    static REFERENCES: Mutex<BTreeMap<&'static str, Reference>> = Mutex::new(BTreeMap::new());
    let mut references = REFERENCES.lock().unwrap_or_else(|e| e.into_inner());
    references
        .entry(train)
        .or_insert_with(|| {
            let dir = tempfile::tempdir().unwrap();
            let run_dir = dir.path().join("local");
            let cfg = car_sd_meta_config(
                dir.path(),
                "local",
                SEED,
                &format!("{train}\nlocal_workers = 2"),
                &run_dir,
            );
            run_ok("learner", &["--config", cfg.to_str().unwrap()]);
            Reference {
                progress: progress_without_time(&run_dir),
                parameters: final_parameters(&run_dir),
            }
        })
        .clone()
}

/// A learner with no local workers serving on a fresh port.
struct RemoteRun {
    train: &'static str,
    dir: tempfile::TempDir,
    config: PathBuf,
    run_dir: PathBuf,
    port: u16,
}

impl RemoteRun {
    /// The `train` config with `service` lines in its `[service]` section.
    fn new(train: &'static str, service: &str) -> RemoteRun {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("remote");
        let config = car_sd_meta_config(
            dir.path(),
            "remote",
            SEED,
            &format!("{train}\nlocal_workers = 0"),
            &run_dir,
        );
        let port = free_port();
        append(
            &config,
            &format!("[service]\nlisten = \"127.0.0.1:{port}\"\n{service}"),
        );
        RemoteRun {
            train,
            dir,
            config,
            run_dir,
            port,
        }
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    fn log(&self, name: &str) -> PathBuf {
        self.dir.path().join(format!("{name}.log"))
    }

    fn learner(&self, extra: &[&str]) -> Reaped {
        let mut args = vec!["--config", self.config.to_str().unwrap()];
        args.extend_from_slice(extra);
        let name = if extra.is_empty() {
            "learner"
        } else {
            "learner-resumed"
        };
        Reaped::spawn("learner", &args, &[], &self.log(name))
    }

    fn worker(&self, name: &str, extra: &[&str]) -> Reaped {
        let url = self.url();
        let mut args = vec!["--connect", url.as_str(), "--name", name];
        args.extend_from_slice(extra);
        Reaped::spawn("worker", &args, &[], &self.log(name))
    }

    /// Waits for the learner to succeed and checks the results against the reference.
    fn assert_matches_reference(&self, learner: &mut Reaped) {
        let status = learner.wait(RUN_LIMIT);
        assert!(
            status.success(),
            "learner exited with {status}:\n{}",
            learner.log_text()
        );
        let reference = reference(self.train);
        assert_eq!(progress_without_time(&self.run_dir), reference.progress);
        assert_eq!(final_parameters(&self.run_dir), reference.parameters);
    }

    /// Completed iterations so far (rows of progress.csv).
    fn iterations_done(&self) -> usize {
        std::fs::read_to_string(self.run_dir.join("progress.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    }
}

#[test]
fn two_remote_workers_give_the_local_runs_results() {
    let run = RemoteRun::new(QUICK, "min_workers = 2");
    let mut learner = run.learner(&[]);
    let _workers = [run.worker("w0", &[]), run.worker("w1", &[])];
    run.assert_matches_reference(&mut learner);
}

impl RemoteRun {
    /// Waits until `n` iterations are done (the next one's rollouts start at once).
    fn wait_for_iterations(&self, n: usize, learner: &mut Reaped) {
        let deadline = Instant::now() + RUN_LIMIT;
        while self.iterations_done() < n {
            assert!(learner.running(), "{}", learner.log_text());
            assert!(Instant::now() < deadline, "no iteration {n}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

#[test]
fn killing_a_worker_mid_iteration_again_and_again_changes_nothing() {
    let run = RemoteRun::new(LONG, "min_workers = 2");
    let mut learner = run.learner(&[]);
    let mut workers = [run.worker("w0", &["--threads", "2"]), run.worker("w1", &[])];
    // As each iteration's rollouts begin, kill one worker (alternating) and start a
    // fresh one in its place.
    let mut kills = 0;
    for done in 1..7 {
        run.wait_for_iterations(done, &mut learner);
        std::thread::sleep(Duration::from_millis(20));
        let victim = kills % 2;
        workers[victim].signal("KILL");
        kills += 1;
        workers[victim] = run.worker(&format!("w{victim}-{kills}"), &[]);
    }
    run.assert_matches_reference(&mut learner);
    let log = learner.log_text();
    let mid_iteration = log.matches("episodes in flight go to others").count();
    eprintln!("{mid_iteration} of {kills} kills caught a worker holding episodes");
    assert!(
        mid_iteration >= 4,
        "only {mid_iteration} of {kills} kills caught a worker holding episodes:\n{log}"
    );
}

#[test]
fn a_stalled_worker_loses_its_episodes_after_the_timeout() {
    let run = RemoteRun::new(
        LONG,
        "min_workers = 2\nepisode_timeout_seconds = 0.5\nheartbeat_seconds = 0.2",
    );
    let mut learner = run.learner(&[]);
    let stalled = run.worker("stalled", &[]);
    let _healthy = run.worker("healthy", &[]);
    run.wait_for_iterations(2, &mut learner);
    std::thread::sleep(Duration::from_millis(20));
    stalled.signal("STOP");
    // Longer than the silence limit (5 heartbeats, 1 s).
    std::thread::sleep(Duration::from_secs(2));
    stalled.signal("CONT");
    run.assert_matches_reference(&mut learner);
    assert!(
        learner.log_text().contains("no message from the worker"),
        "the stalled worker was not dropped for its silence:\n{}",
        learner.log_text()
    );
}

#[test]
fn a_worker_finishes_its_episodes_and_exits_0_on_sigterm() {
    let run = RemoteRun::new(LONG, "min_workers = 2");
    let mut learner = run.learner(&[]);
    let mut leaving = run.worker("leaving", &["--threads", "2"]);
    let _staying = run.worker("staying", &[]);
    run.wait_for_iterations(2, &mut learner);
    std::thread::sleep(Duration::from_millis(20));
    leaving.signal("TERM");
    let status = leaving.wait(Duration::from_secs(15));
    assert_eq!(status.code(), Some(0), "{}", leaving.log_text());
    assert!(
        leaving
            .log_text()
            .contains("handed in the episodes in hand"),
        "{}",
        leaving.log_text()
    );
    run.assert_matches_reference(&mut learner);
}

#[test]
fn workers_find_a_killed_and_resumed_learner_by_themselves() {
    let run = RemoteRun::new(LONG, "min_workers = 2");
    let mut learner = run.learner(&[]);
    let mut workers = [run.worker("w0", &[]), run.worker("w1", &[])];
    // Iteration 5 is under way; the last checkpoint is of iteration 4.
    run.wait_for_iterations(5, &mut learner);
    std::thread::sleep(Duration::from_millis(20));
    learner.signal("KILL");
    learner.wait(Duration::from_secs(10));
    let mut resumed = run.learner(&["--resume"]);
    run.assert_matches_reference(&mut resumed);
    for w in &mut workers {
        assert!(w.running(), "a worker exited:\n{}", w.log_text());
    }
    assert!(
        resumed.log_text().contains("resuming"),
        "{}",
        resumed.log_text()
    );
}

#[test]
fn thirty_two_workers_at_once() {
    let run = RemoteRun::new(QUICK, "min_workers = 32");
    let mut learner = run.learner(&[]);
    let mut workers: Vec<Reaped> = (0..32)
        .map(|i| run.worker(&format!("w{i}"), &["--once"]))
        .collect();
    let started = Instant::now();
    let (mut peak_kib, mut workers_kib) = (0, 0);
    while learner.running() {
        peak_kib = peak_kib.max(learner.peak_rss_kib().unwrap_or(0));
        workers_kib = workers_kib.max(workers.iter().filter_map(Reaped::peak_rss_kib).sum());
        assert!(started.elapsed() < RUN_LIMIT, "the run did not finish");
        std::thread::sleep(Duration::from_millis(50));
    }
    run.assert_matches_reference(&mut learner);
    eprintln!(
        "peak RSS with 32 workers: learner {} MiB, the 32 workers {} MiB together",
        peak_kib / 1024,
        workers_kib / 1024
    );
    assert!(
        peak_kib < 512 * 1024,
        "the learner's peak RSS {peak_kib} KiB is not bounded"
    );
    for w in &mut workers {
        let status = w.wait(Duration::from_secs(20));
        assert!(
            status.success(),
            "--once worker: {status}\n{}",
            w.log_text()
        );
    }
}

#[test]
fn workers_without_the_right_token_are_refused_with_a_clear_error() {
    let run = RemoteRun::new(QUICK, "min_workers = 1\ntoken = \"s3cret\"");
    let mut learner = run.learner(&[]);
    for (name, extra) in [
        ("no-token", vec![]),
        ("wrong-token", vec!["--token", "guess"]),
    ] {
        // The learner may still be loading: the worker retries connections, and exits
        // (non-zero) once the learner answers and refuses it.
        let mut w = run.worker(name, &extra);
        let status = w.wait(Duration::from_secs(60));
        let err = w.log_text();
        assert_eq!(status.code(), Some(1), "{name}: {err}");
        assert!(
            err.contains("refused this worker") && err.contains("token"),
            "{name}: {err}"
        );
        assert!(
            !err.contains("s3cret"),
            "the token must not be printed: {err}"
        );
    }
    assert!(
        learner.running(),
        "the learner keeps waiting for a worker with the token"
    );
    let _worker = Reaped::spawn(
        "worker",
        &["--connect", &run.url()],
        &[("METAPOLICY_TOKEN", "s3cret")],
        &run.log("right-token"),
    );
    run.assert_matches_reference(&mut learner);
    let resolved = std::fs::read_to_string(run.run_dir.join("config.toml")).unwrap();
    assert!(
        !resolved.contains("s3cret"),
        "the token must not be written to the run directory"
    );
    assert!(!learner.log_text().contains("s3cret"));
}

/// A CA, a server certificate for 127.0.0.1 and a client certificate, as PEM files.
struct Certificates {
    ca: PathBuf,
    server_cert: PathBuf,
    server_key: PathBuf,
    client_cert: PathBuf,
    client_key: PathBuf,
}

fn certificates(dir: &Path) -> Certificates {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let server_key = KeyPair::generate().unwrap();
    let server = CertificateParams::new(vec!["127.0.0.1".to_string(), "localhost".to_string()])
        .unwrap()
        .signed_by(&server_key, &ca)
        .unwrap();
    let client_key = KeyPair::generate().unwrap();
    let client = CertificateParams::new(vec!["worker".to_string()])
        .unwrap()
        .signed_by(&client_key, &ca)
        .unwrap();
    let write = |name: &str, pem: String| {
        let path = dir.join(name);
        std::fs::write(&path, pem).unwrap();
        path
    };
    Certificates {
        ca: write("ca.pem", ca.pem()),
        server_cert: write("server.pem", server.pem()),
        server_key: write("server.key", server_key.serialize_pem()),
        client_cert: write("client.pem", client.pem()),
        client_key: write("client.key", client_key.serialize_pem()),
    }
}

#[test]
fn a_run_over_tls_works_and_a_plaintext_worker_is_told_why_it_cannot_connect() {
    let probe = tempfile::tempdir().unwrap();
    let certs = certificates(probe.path());
    let run = RemoteRun::new(
        QUICK,
        &format!(
            "min_workers = 2\n[service.tls]\ncert = {:?}\nkey = {:?}",
            certs.server_cert, certs.server_key
        ),
    );
    let mut learner = run.learner(&[]);
    let mut plaintext = run.worker("plaintext", &[]);
    let https = format!("https://127.0.0.1:{}", run.port);
    let ca = certs.ca.to_str().unwrap();
    let tls_worker = |name: &str| {
        Reaped::spawn(
            "worker",
            &["--connect", &https, "--ca-cert", ca, "--name", name],
            &[],
            &run.log(name),
        )
    };
    // A CA that did not sign the learner's certificate, and a key passed as a CA:
    // both are final errors that say so, not endless retries.
    let stranger = tempfile::tempdir().unwrap();
    let other_ca = certificates(stranger.path()).ca;
    let mut untrusting = Reaped::spawn(
        "worker",
        &["--connect", &https, "--ca-cert", other_ca.to_str().unwrap()],
        &[],
        &run.log("untrusting"),
    );
    let status = untrusting.wait(Duration::from_secs(30));
    assert_eq!(status.code(), Some(1), "{}", untrusting.log_text());
    assert!(
        untrusting.log_text().contains("does not trust"),
        "{}",
        untrusting.log_text()
    );
    let mut confused = Reaped::spawn(
        "worker",
        &[
            "--connect",
            &https,
            "--ca-cert",
            certs.server_key.to_str().unwrap(),
        ],
        &[],
        &run.log("confused"),
    );
    let status = confused.wait(Duration::from_secs(30));
    assert_eq!(status.code(), Some(1), "{}", confused.log_text());
    assert!(
        confused
            .log_text()
            .contains("holds a private key, not a certificate"),
        "{}",
        confused.log_text()
    );
    let _workers = [tls_worker("tls0"), tls_worker("tls1")];
    run.assert_matches_reference(&mut learner);
    let err = plaintext.log_text();
    assert!(plaintext.running(), "the plaintext worker keeps retrying");
    assert!(
        err.contains("if the learner serves TLS, connect to https://"),
        "the plaintext worker's log does not say why:\n{err}"
    );
}

#[test]
fn a_learner_with_a_client_ca_takes_only_workers_with_a_certificate() {
    let probe = tempfile::tempdir().unwrap();
    let certs = certificates(probe.path());
    let run = RemoteRun::new(
        QUICK,
        &format!(
            "min_workers = 1\n[service.tls]\ncert = {:?}\nkey = {:?}\nclient_ca = {:?}",
            certs.server_cert, certs.server_key, certs.ca
        ),
    );
    let mut learner = run.learner(&[]);
    let https = format!("https://127.0.0.1:{}", run.port);
    let ca = certs.ca.to_str().unwrap();
    let mut anonymous = Reaped::spawn(
        "worker",
        &["--connect", &https, "--ca-cert", ca],
        &[],
        &run.log("anonymous"),
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    while !anonymous.log_text().contains("session failed") {
        assert!(Instant::now() < deadline, "{}", anonymous.log_text());
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(anonymous.running());
    assert!(learner.running(), "no worker with a certificate yet");
    assert_eq!(run.iterations_done(), 0);
    drop(anonymous);
    let _worker = Reaped::spawn(
        "worker",
        &[
            "--connect",
            &https,
            "--ca-cert",
            ca,
            "--tls-cert",
            certs.client_cert.to_str().unwrap(),
            "--tls-key",
            certs.client_key.to_str().unwrap(),
        ],
        &[],
        &run.log("certified"),
    );
    run.assert_matches_reference(&mut learner);
}

/// A hand-written client that speaks the protocol and then breaks it.
mod bad_client {
    use metapolicy_proto::learner_message::Body as In;
    use metapolicy_proto::rollout_client::RolloutClient;
    use metapolicy_proto::worker_message::Body as Out;
    use metapolicy_proto::{LearnerMessage, Register, Trajectory, WorkerMessage};
    use tokio::sync::mpsc;
    use tokio_stream::wrappers::ReceiverStream;

    /// What the bad client does wrong.
    #[derive(Clone, Copy, Debug)]
    pub enum Misbehaviour {
        NanReward,
        /// A reward of 1e6: within the old generic bound (1e9), far beyond Car-SD's.
        HugeReward,
        /// A car 1e6 m away from a 10 m room.
        ObservationOutsideTheRoom,
        WrongLength,
        ActionOutOfRange,
        UnassignedEpisode,
        OldVersion,
        OldProtocol,
        NoRegister,
        Oversized,
        /// Reports that it cannot simulate its first episode.
        ReportFailure,
    }

    /// Connects, registers, waits for an assignment and answers it wrongly; returns
    /// the status the learner ended the session with.
    pub async fn misbehave(url: String, how: Misbehaviour) -> tonic::Status {
        let mut client = RolloutClient::connect(url)
            .await
            .expect("connecting")
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20);
        let (tx, rx) = mpsc::channel(8);
        let first = match how {
            Misbehaviour::NoRegister => {
                Out::Heartbeat(metapolicy_proto::Heartbeat { unix_millis: 0 })
            }
            _ => Out::Register(Register {
                name: format!("{how:?}"),
                threads: 1,
                protocol_version: if matches!(how, Misbehaviour::OldProtocol) {
                    0
                } else {
                    metapolicy_proto::wire::PROTOCOL_VERSION
                },
            }),
        };
        tx.send(WorkerMessage { body: Some(first) }).await.unwrap();
        let mut inbound = match client.session(ReceiverStream::new(rx)).await {
            Ok(r) => r.into_inner(),
            Err(status) => return status,
        };
        let mut obs_dim = 0;
        let mut assignment = None;
        while assignment.is_none() {
            match inbound.message().await {
                Ok(Some(LearnerMessage {
                    body: Some(In::Experiment(e)),
                })) => {
                    let cfg = metapolicy_common::config::ExperimentConfig::from_toml(
                        &e.config_toml,
                        std::path::Path::new("experiment"),
                    )
                    .unwrap();
                    obs_dim = cfg.domain.build().unwrap().obs_dim();
                }
                Ok(Some(LearnerMessage {
                    body: Some(In::Assignment(a)),
                })) => assignment = Some(a),
                Ok(Some(_)) => {}
                Ok(None) => panic!("{how:?}: the session ended before an assignment"),
                Err(status) => return status,
            }
        }
        let a = assignment.unwrap();
        if matches!(how, Misbehaviour::ReportFailure) {
            tx.send(WorkerMessage {
                body: Some(Out::Failure(metapolicy_proto::Failure {
                    iteration: a.iteration,
                    episode: a.episodes[0],
                    message: "cannot simulate this".into(),
                })),
            })
            .await
            .unwrap();
            loop {
                match inbound.message().await {
                    Ok(Some(_)) => {}
                    Ok(None) => return tonic::Status::ok("the learner closed the session"),
                    Err(status) => return status,
                }
            }
        }
        // A trajectory of the right shape, then the one thing wrong with it.
        let steps = 5;
        let mut t = Trajectory {
            version: a.version,
            iteration: a.iteration,
            episode: a.episodes[0],
            obs_dim: obs_dim as u32,
            observations: vec![0.0; steps * obs_dim],
            actions: vec![1; steps],
            rewards: vec![-1.0; steps],
            terminated: false,
            continuous_actions: vec![],
            success: false,
        };
        match how {
            Misbehaviour::NanReward => t.rewards[2] = f64::NAN,
            Misbehaviour::HugeReward => t.rewards[2] = 1e6,
            Misbehaviour::ObservationOutsideTheRoom => t.observations[4] = 1e6,
            Misbehaviour::WrongLength => {
                t.observations.pop();
            }
            Misbehaviour::ActionOutOfRange => t.actions[3] = 7,
            Misbehaviour::UnassignedEpisode => t.episode += 1000,
            Misbehaviour::OldVersion => t.version = t.version.wrapping_sub(1),
            Misbehaviour::Oversized => t.observations = vec![0.5; 3 << 20],
            Misbehaviour::OldProtocol | Misbehaviour::NoRegister | Misbehaviour::ReportFailure => {
                unreachable!()
            }
        }
        tx.send(WorkerMessage {
            body: Some(Out::Trajectories(metapolicy_proto::TrajectoryBatch {
                trajectories: vec![t],
            })),
        })
        .await
        .unwrap();
        loop {
            match inbound.message().await {
                Ok(Some(_)) => {}
                Ok(None) => return tonic::Status::ok("the learner closed the session"),
                Err(status) => return status,
            }
        }
    }
}

#[test]
fn clients_that_break_the_protocol_are_refused_and_the_run_is_unharmed() {
    use bad_client::Misbehaviour::*;
    let run = RemoteRun::new(PATIENT, "min_workers = 1");
    let mut learner = run.learner(&[]);
    let _honest = run.worker("honest", &[]);
    while run.iterations_done() < 1 {
        assert!(learner.running(), "{}", learner.log_text());
        std::thread::sleep(Duration::from_millis(10));
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    for (how, code, expected) in [
        (NanReward, tonic::Code::InvalidArgument, "non-finite"),
        (
            HugeReward,
            tonic::Code::InvalidArgument,
            "step 2's reward 1e6 is beyond the domain's largest",
        ),
        (
            ObservationOutsideTheRoom,
            tonic::Code::InvalidArgument,
            "step 1's observation 0 is 1e6, outside the domain's range",
        ),
        (
            WrongLength,
            tonic::Code::InvalidArgument,
            "observation values",
        ),
        (
            ActionOutOfRange,
            tonic::Code::InvalidArgument,
            "action 7 out of range 0..2",
        ),
        (
            UnassignedEpisode,
            tonic::Code::InvalidArgument,
            "was not assigned to this worker",
        ),
        (
            OldVersion,
            tonic::Code::InvalidArgument,
            "the trajectory claims version",
        ),
        (
            OldProtocol,
            tonic::Code::FailedPrecondition,
            "protocol version 0",
        ),
        (NoRegister, tonic::Code::InvalidArgument, "must be Register"),
    ] {
        let status = runtime.block_on(bad_client::misbehave(run.url(), how));
        assert_eq!(status.code(), code, "{how:?}: {status:?}");
        assert!(status.message().contains(expected), "{how:?}: {status:?}");
    }
    // Larger than the learner's message limit: the stream is cut, the learner lives.
    let status = runtime.block_on(bad_client::misbehave(run.url(), Oversized));
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(
        status.code(),
        tonic::Code::OutOfRange,
        "{status:?}\n{}",
        learner.log_text()
    );
    assert!(status.message().contains("too large"), "{status:?}");
    assert!(learner.running(), "{}", learner.log_text());
    // One client, two sessions, failing the same kind of episode twice: failures
    // count per worker (address and name), so the run goes on.
    for _ in 0..2 {
        let status = runtime.block_on(bad_client::misbehave(run.url(), ReportFailure));
        assert_eq!(status.code(), tonic::Code::Ok, "{status:?}");
    }
    assert!(learner.running(), "{}", learner.log_text());
    run.assert_matches_reference(&mut learner);
}

/// grpc.health.v1: SERVING while the run waits for and takes workers (what the compose
/// health check asks, through `worker health`); nothing answers once it is over.
#[test]
fn the_health_service_is_serving_while_the_run_takes_workers() {
    let run = RemoteRun::new(QUICK, "min_workers = 1");
    let mut learner = run.learner(&[]);
    let url = run.url();
    let health = || metapolicy_tests::run("worker", &["health", "--connect", &url]);
    let deadline = Instant::now() + RUN_LIMIT;
    // No worker yet: the run waits for one, and its service is up.
    let serving = loop {
        let out = health();
        if out.status.success() {
            break String::from_utf8_lossy(&out.stdout).into_owned();
        }
        assert!(learner.running(), "{}", learner.log_text());
        assert!(Instant::now() < deadline, "never SERVING");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(serving.trim(), "SERVING");
    let _worker = run.worker("w0", &[]);
    run.assert_matches_reference(&mut learner);
    let out = health();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no learner answers"), "{err}");
}
