//! A worker against a learner that misbehaves (issue 12, case 8), played by a fake
//! learner on 127.0.0.1 that sends a real experiment: weights of the wrong length
//! must end the session with an error naming the problem, never panic a rollout
//! thread; a learner that hangs up at once must see the worker back off; a learner
//! that sends a command for the worker to run (issue 19, case 1) gets nothing run.

use std::time::{Duration, Instant};

use metapolicy_proto::learner_message::Body as Out;
use metapolicy_proto::rollout_server::{Rollout, RolloutServer};
use metapolicy_proto::wire::{MAX_MESSAGE_BYTES, weights_to_message};
use metapolicy_proto::{EpisodeAssignment, Experiment, LearnerMessage, WorkerMessage};
use metapolicy_tests::{Reaped, car_sd_basis, workspace};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

/// Sends `messages` to every worker that connects, then keeps the stream open (or,
/// with `hang_up`, ends it at once); counts the sessions.
struct FakeLearner {
    messages: Vec<LearnerMessage>,
    hang_up: bool,
    sessions: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

#[tonic::async_trait]
impl Rollout for FakeLearner {
    type SessionStream = ReceiverStream<Result<LearnerMessage, Status>>;

    async fn session(
        &self,
        request: Request<Streaming<WorkerMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        self.sessions
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let mut inbound = request.into_inner();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let messages = self.messages.clone();
        let hang_up = self.hang_up;
        tokio::spawn(async move {
            for m in messages {
                if tx.send(Ok(m)).await.is_err() {
                    return;
                }
            }
            if hang_up {
                return;
            }
            // Read (and drop) what the worker sends until it leaves.
            while let Ok(Some(_)) = inbound.message().await {}
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

/// The experiment message of configs/car_sd_meta.toml over the test's basis policies.
fn experiment() -> LearnerMessage {
    let basis = car_sd_basis();
    let config = std::fs::read_to_string(workspace().join("configs/car_sd_meta.toml")).unwrap();
    let basis_policies = ["car-sd-d1", "car-sd-d2"]
        .iter()
        .map(|n| std::fs::read(basis.join(format!("{n}.policy.json"))).unwrap())
        .collect();
    LearnerMessage {
        body: Some(Out::Experiment(Experiment {
            config_toml: config,
            basis_policies,
            run_seed: 0,
            worker_id: 7,
            max_in_flight: 4,
        })),
    }
}

/// An experiment whose external domain asks the worker to run `command`.
fn experiment_running(command: &[String], environment: Option<&str>) -> LearnerMessage {
    let name = environment.map_or(String::new(), |n| format!("environment = {n:?}\n"));
    let config = format!(
        "seed = 0\n[domain]\nkind = \"external\"\n{name}command = {command:?}\n\
         [train]\npolicy = \"new\"\n"
    );
    LearnerMessage {
        body: Some(Out::Experiment(Experiment {
            config_toml: config,
            basis_policies: vec![],
            run_seed: 0,
            worker_id: 1,
            max_in_flight: 4,
        })),
    }
}

/// Serves `fake` on a fresh port of 127.0.0.1 from `runtime`; returns the URL.
fn serve(runtime: &tokio::runtime::Runtime, fake: FakeLearner) -> String {
    // Bound here, not by the server task: a port picked free and bound later can be
    // taken in between (by another test's connection), and the task's failure to bind
    // would leave the worker retrying a refused address.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let port = listener.local_addr().unwrap().port();
    runtime.spawn(async move {
        let listener = tokio::net::TcpListener::from_std(listener).unwrap();
        tonic::transport::Server::builder()
            .add_service(
                RolloutServer::new(fake)
                    .max_decoding_message_size(MAX_MESSAGE_BYTES)
                    .max_encoding_message_size(MAX_MESSAGE_BYTES),
            )
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener))
            .await
    });
    format!("http://127.0.0.1:{port}")
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn weights_of_the_wrong_length_end_the_session_with_a_reason_and_no_panic() {
    let body = |b| LearnerMessage { body: Some(b) };
    let fake = FakeLearner {
        messages: vec![
            experiment(),
            // The meta-policy MLP has 1,282 parameters; these are 5.
            body(Out::Weights(weights_to_message(0, &[0.1; 5]))),
            body(Out::Assignment(EpisodeAssignment {
                version: 0,
                iteration: 0,
                episodes: vec![0, 1],
            })),
        ],
        hang_up: false,
        sessions: Default::default(),
    };
    let runtime = runtime();
    let url = serve(&runtime, fake);
    let dir = tempfile::tempdir().unwrap();
    let mut worker = Reaped::spawn(
        "worker",
        &["--connect", &url, "--threads", "1"],
        &[],
        &dir.path().join("worker.log"),
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    let expected = "the learner sent bad weights: weights version 0 has 5 parameters";
    while !worker.log_text().contains(expected) {
        assert!(
            Instant::now() < deadline && worker.running(),
            "the worker never refused the weights:\n{}",
            worker.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let log = worker.log_text();
    assert!(log.contains("the experiment's network has 1282"), "{log}");
    assert!(!log.contains("panicked"), "{log}");
    // It keeps trying (the learner may be fixed), it does not die.
    assert!(worker.running(), "{log}");
}

/// A learner that ends every session at once is not hammered: only a session that
/// lasted resets the worker's backoff (it once reconnected every ~220 ms).
#[test]
fn a_learner_that_hangs_up_at_once_sees_the_worker_back_off() {
    let sessions: std::sync::Arc<std::sync::atomic::AtomicUsize> = Default::default();
    let fake = FakeLearner {
        messages: vec![experiment()],
        hang_up: true,
        sessions: sessions.clone(),
    };
    let runtime = runtime();
    let url = serve(&runtime, fake);
    let dir = tempfile::tempdir().unwrap();
    let _worker = Reaped::spawn(
        "worker",
        &["--connect", &url, "--threads", "1"],
        &[],
        &dir.path().join("worker.log"),
    );
    // Backoff 0.2, 0.4, 0.8, 1.6, 3.2 s (+ up to 25% jitter): at most 5 sessions in
    // 4 s where a reset backoff would make ~18.
    std::thread::sleep(Duration::from_secs(4));
    let n = sessions.load(std::sync::atomic::Ordering::SeqCst);
    assert!((1..=6).contains(&n), "{n} sessions in 4 s");
}

/// A learner (or whoever answers at its address) that sends an external domain
/// whose command writes a file: the worker runs nothing, exits 1, and its error names
/// the flag that would allow the environment; with that flag, it runs its own
/// operator's command instead, never the learner's.
#[test]
fn a_command_sent_by_a_learner_is_never_run() {
    let dir = tempfile::tempdir().unwrap();
    let pwned = dir.path().join("PWNED");
    let attack = vec![
        "sh".to_string(),
        "-c".to_string(),
        format!("echo PWNED > {}", pwned.display()),
    ];
    let runtime = runtime();
    for (environment, flags, expected) in [
        (None, vec![], "without a name (domain.environment)"),
        (
            Some("walk"),
            vec![],
            "--environment walk=COMMAND or --environment-address walk=HOST:PORT",
        ),
        (
            Some("walk"),
            vec!["--environment", "other=true"],
            "--environment walk=COMMAND",
        ),
    ] {
        let fake = FakeLearner {
            messages: vec![experiment_running(&attack, environment)],
            hang_up: false,
            sessions: Default::default(),
        };
        let url = serve(&runtime, fake);
        let mut args = vec!["--connect", url.as_str(), "--threads", "2"];
        args.extend(flags.iter().copied());
        let mut worker = Reaped::spawn("worker", &args, &[], &dir.path().join("worker.log"));
        let status = worker.wait(Duration::from_secs(30));
        let log = worker.log_text();
        assert_eq!(status.code(), Some(1), "{log}");
        assert!(log.contains(expected), "{expected}:\n{log}");
        assert!(
            log.contains("never runs a learner's command") || environment.is_none(),
            "{log}"
        );
        std::thread::sleep(Duration::from_millis(200));
        assert!(!pwned.exists(), "the learner's command ran:\n{log}");
    }

    // Allowed by name, the operator's own command runs (this one is no environment
    // server: the session then fails on it, not on the learner's).
    let mine = dir.path().join("MINE");
    let fake = FakeLearner {
        messages: vec![experiment_running(&attack, Some("walk"))],
        hang_up: false,
        sessions: Default::default(),
    };
    let url = serve(&runtime, fake);
    let own = format!(r#"walk=["sh", "-c", "touch {}"]"#, mine.display());
    let worker = Reaped::spawn(
        "worker",
        &["--connect", &url, "--threads", "1", "--environment", &own],
        &[],
        &dir.path().join("allowed.log"),
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    while !mine.exists() {
        assert!(
            Instant::now() < deadline,
            "the operator's command never ran:\n{}",
            worker.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(worker);
    assert!(!pwned.exists(), "the learner's command ran");
}

/// A worker sends its token in plaintext only to loopback unless told --insecure.
#[test]
fn a_token_is_not_sent_in_plaintext_beyond_loopback() {
    let dir = tempfile::tempdir().unwrap();
    let mut worker = Reaped::spawn(
        "worker",
        &["--connect", "http://learner.invalid:50051"],
        &[("METAPOLICY_TOKEN", "s3cret")],
        &dir.path().join("worker.log"),
    );
    let status = worker.wait(Duration::from_secs(30));
    let log = worker.log_text();
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(
        log.contains("refusing to send the token in plaintext") && log.contains("--insecure"),
        "{log}"
    );
}

/// A learner's goodbye reaches the worker's log escaped and capped (issue 19, case
/// 8): a reason with a forged log line, ANSI escapes and 1 MiB of text, sent at every
/// reconnection, once made 20 MB of log in 7 s.
#[test]
fn a_learners_goodbye_cannot_forge_or_flood_the_workers_log() {
    let reason = format!(
        "bye\n2026-12-20T00:00:00Z  INFO FORGED run finished\x1b[2J{}",
        "x".repeat(1 << 20)
    );
    let fake = FakeLearner {
        messages: vec![
            experiment(),
            LearnerMessage {
                body: Some(Out::Shutdown(metapolicy_proto::Shutdown {
                    reason,
                    finished: false,
                })),
            },
        ],
        hang_up: true,
        sessions: Default::default(),
    };
    let runtime = runtime();
    let url = serve(&runtime, fake);
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("worker.log");
    let worker = Reaped::spawn("worker", &["--connect", &url, "--threads", "1"], &[], &log);
    std::thread::sleep(Duration::from_secs(3));
    let text = worker.log_text();
    assert!(text.contains("the learner is stopping"), "{text}");
    assert!(
        !text
            .lines()
            .any(|l| l.contains("FORGED") && !l.contains("learner is stopping")),
        "a forged line:\n{text}"
    );
    assert!(!text.contains('\x1b'), "an escape sequence reached the log");
    let bytes = std::fs::metadata(&log).unwrap().len();
    assert!(bytes < 64 << 10, "{bytes} bytes of log in 3 s");
}
