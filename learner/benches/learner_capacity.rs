//! How many workers one learner can feed: the rollout service on loopback with 1 to
//! 1,000 simulated worker sessions, each its own TCP connection and gRPC stream,
//! that answer every episode assigned to them at once with a ready trajectory (so
//! the workers cost nothing and the learner's side is what is measured: broadcasting
//! the weights, assigning episodes, receiving, decoding and validating the
//! trajectories, and assembling the batch in index order).
//!
//! One measured iteration is what the training loop does: `begin_iteration` with new
//! weights, then `wait_for_batch` for `BATCH_EPISODES` Hybrid Control episodes. The
//! throughput criterion prints is episodes per second; a worker simulating the same
//! episodes does `worker episodes/s` (the first benchmark), and their ratio is how
//! many such workers one learner can keep busy. The simulated sessions run on one
//! thread of this process beside the learner's two, on the same cores: the figure
//! is a lower bound.
//!
//! ```sh
//! cargo bench -p metapolicy-learner --bench learner_capacity
//! ```

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use metapolicy_common::simulation::Simulation;
use metapolicy_learner::experiment::Experiment;
use metapolicy_learner::scheduler::EpisodeScheduler;
use metapolicy_learner::service::{self, Serve};
use metapolicy_learner::stop::Stop;
use metapolicy_proto::learner_message::Body as In;
use metapolicy_proto::rollout_client::RolloutClient;
use metapolicy_proto::wire::{
    EpisodeId, MAX_MESSAGE_BYTES, PROTOCOL_VERSION, heartbeat_now, trajectory_to_message,
};
use metapolicy_proto::worker_message::Body as Out;
use metapolicy_proto::{Register, Trajectory, TrajectoryBatch, WorkerMessage};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// Episodes per measured iteration.
const BATCH_EPISODES: usize = 2_000;
const SESSIONS: [usize; 4] = [1, 10, 100, 1_000];

/// The learner's side: Hybrid Control (4 LQR basis policies, the meta-policy MLP)
/// served on loopback, and the trajectory every simulated worker sends back.
struct Learner {
    scheduler: Arc<EpisodeScheduler>,
    connected: Arc<AtomicU64>,
    server: service::RunningServer,
    params: Arc<Vec<f64>>,
    steps_per_episode: usize,
    trajectory: Trajectory,
    simulation: Simulation,
}

fn learner(scratch: &Path) -> Learner {
    let suite = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper/hybrid_4.toml");
    let mut cfg = Experiment::load(&suite).expect("hybrid_4.toml").config;
    cfg.train.local_workers = 1;
    cfg.service.listen = Some("127.0.0.1:0".into());
    cfg.service.max_workers = 2 * SESSIONS[SESSIONS.len() - 1];
    let stop = Stop::default();
    let files = metapolicy_learner::basis::train::train_and_save(&cfg, scratch, &stop)
        .expect("LQR basis policies");
    let mut simulation = Simulation::new(&cfg, &files).expect("simulation");
    let params = Arc::new(vec![0.0; simulation.network().parameter_count()]);
    let episode = simulation
        .training_episode(&params, 0, 0)
        .expect("an episode");
    let steps_per_episode = episode.len();
    let trajectory = trajectory_to_message(
        episode,
        EpisodeId {
            iteration: 0,
            episode: 0,
            version: 0,
        },
    );
    let scheduler = EpisodeScheduler::new(Duration::from_secs(60));
    let connected = Arc::new(AtomicU64::new(0));
    let server = service::start(
        &cfg,
        &scheduler,
        &simulation,
        &files,
        &connected,
        Serve::OwnAddress,
        &stop,
    )
    .expect("the rollout service")
    .expect("it serves");
    Learner {
        scheduler,
        connected,
        server,
        params,
        steps_per_episode,
        trajectory,
        simulation,
    }
}

/// One simulated worker: registers, then answers each assignment with `trajectory`
/// relabelled, and sends heartbeats, until the learner ends the session.
async fn session(url: String, name: String, trajectory: Trajectory) {
    let Ok(channel) = tonic::transport::Endpoint::from_shared(url)
        .expect("url")
        .tcp_nodelay(true)
        .connect()
        .await
    else {
        return;
    };
    let mut client = RolloutClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (tx, rx) = mpsc::channel::<WorkerMessage>(64);
    let register = WorkerMessage {
        body: Some(Out::Register(Register {
            name,
            threads: 1,
            protocol_version: PROTOCOL_VERSION,
        })),
    };
    if tx.send(register).await.is_err() {
        return;
    }
    let mut request = tonic::Request::new(ReceiverStream::new(rx));
    // The learner asks for the token the environment gives it, if any.
    if let Ok(Some(token)) = metapolicy_proto::token::token_from_env()
        && let Ok(value) = format!("Bearer {token}").parse()
    {
        request.metadata_mut().insert("authorization", value);
    }
    let Ok(response) = client.session(request).await else {
        return;
    };
    let mut inbound = response.into_inner();
    let beats = {
        let tx = tx.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            loop {
                tick.tick().await;
                let beat = WorkerMessage {
                    body: Some(Out::Heartbeat(heartbeat_now())),
                };
                if tx.send(beat).await.is_err() {
                    return;
                }
            }
        })
    };
    while let Ok(Some(message)) = inbound.message().await {
        match message.body {
            Some(In::Assignment(a)) => {
                let trajectories = a
                    .episodes
                    .iter()
                    .map(|&episode| Trajectory {
                        version: a.version,
                        iteration: a.iteration,
                        episode,
                        ..trajectory.clone()
                    })
                    .collect();
                let batch = WorkerMessage {
                    body: Some(Out::Trajectories(TrajectoryBatch { trajectories })),
                };
                if tx.send(batch).await.is_err() {
                    break;
                }
            }
            Some(In::Shutdown(_)) => break,
            _ => {}
        }
    }
    beats.abort();
}

fn bench(c: &mut Criterion) {
    let scratch = tempfile::tempdir().expect("scratch");
    let mut learner = learner(scratch.path());
    let steps = learner.steps_per_episode;

    // A worker's speed on the same episodes: one thread simulating them.
    let mut group = c.benchmark_group("worker episodes/s");
    group.throughput(Throughput::Elements(1));
    let mut episode = 0;
    group.bench_function(format!("hybrid-4, {steps} steps"), |b| {
        b.iter(|| {
            episode += 1;
            learner
                .simulation
                .training_episode(&learner.params, 1, episode)
                .expect("an episode")
        })
    });
    group.finish();

    let clients = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("the simulated workers' runtime");
    let url = format!("http://{}", learner.server.addr);
    let batch_steps = BATCH_EPISODES * steps;
    let mut group = c.benchmark_group("learner episodes/s");
    group.sample_size(10);
    group.throughput(Throughput::Elements(BATCH_EPISODES as u64));
    let mut iteration = 0u64;
    let mut running = 0;
    for sessions in SESSIONS {
        let waited = Instant::now();
        while running < sessions {
            // A few at a time: one address may hold only so many connections that
            // have not yet authenticated (the service's admission evicts the rest).
            let wave = (sessions - running).min(8);
            for _ in 0..wave {
                clients.spawn(session(
                    url.clone(),
                    format!("simulated-{running}"),
                    learner.trajectory.clone(),
                ));
                running += 1;
            }
            while (learner.connected.load(Ordering::SeqCst) as usize) < running
                && waited.elapsed() < Duration::from_secs(60)
            {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        while (learner.connected.load(Ordering::SeqCst) as usize) < sessions {
            assert!(
                waited.elapsed() < Duration::from_secs(60),
                "only {} of {sessions} sessions connected (each takes two file descriptors \
                 in this process: is `ulimit -n` above {}?)",
                learner.connected.load(Ordering::SeqCst),
                2 * sessions + 100
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        group.bench_with_input(
            BenchmarkId::from_parameter(format!("{sessions} sessions")),
            &sessions,
            |b, _| {
                b.iter(|| {
                    iteration += 1;
                    let params = Arc::new(vec![iteration as f64 * 1e-9; learner.params.len()]);
                    learner
                        .scheduler
                        .begin_iteration(iteration, iteration, params, batch_steps);
                    learner
                        .scheduler
                        .wait_for_batch(&|| false)
                        .expect("the batch")
                        .expect("not stopped")
                })
            },
        );
    }
    group.finish();
    learner.scheduler.close();
    drop(learner.server);
    clients.shutdown_timeout(Duration::from_secs(5));
}

criterion_group!(benches, bench);
criterion_main!(benches);
