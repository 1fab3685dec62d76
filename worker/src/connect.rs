//! `worker --connect URL`: runs the episodes a learner assigns, with the weights of
//! the version it was given, and streams the trajectories back.
//!
//! The learner sends everything needed (config, basis policy files); the worker keeps
//! nothing between sessions. When the learner goes away the worker reconnects with
//! backoff; SIGINT or SIGTERM makes it exit 0.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use common::config::ExperimentConfig;
use common::config::PolicyKind;
use common::policies::Policy;
use common::policies::file::PolicyFile;
use common::policies::network::Architecture;
use common::rollout::{Controller, episode_seed, rollout};
use metapolicy_proto::learner_message::Body as In;
use metapolicy_proto::rollout_client::RolloutClient;
use metapolicy_proto::worker_message::Body as Out;
use metapolicy_proto::{Register, WorkerMessage};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tracing::{info, warn};

/// Protocol version spoken (the learner refuses others).
const PROTOCOL_VERSION: u32 = 1;
const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// Connects, works, and reconnects until a signal arrives.
pub fn run(url: &str, threads: usize, name: &str, token: Option<&str>) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let mut backoff = Duration::from_millis(200);
        loop {
            tokio::select! {
                result = session(url, threads, name, token) => match result {
                    Ok(()) => {
                        info!("the learner ended the session");
                        backoff = Duration::from_millis(200);
                    }
                    // Retrying cannot fix a refused token.
                    Err(e) if e.downcast_ref::<tonic::Status>().is_some_and(|s| s.code() == tonic::Code::Unauthenticated) => {
                        return Err(e.context(format!("the learner at {url} refused this worker")));
                    }
                    Err(e) => warn!(error = %format!("{e:#}"), retry_in = ?backoff, "session failed"),
                },
                _ = shutdown_signal() => {
                    info!("signal received: exiting");
                    return Ok(());
                }
            }
            tokio::select! {
                _ = tokio::time::sleep(backoff) => {}
                _ = shutdown_signal() => return Ok(()),
            }
            backoff = (backoff * 2).min(Duration::from_secs(5));
        }
    })
}

async fn shutdown_signal() {
    let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
        Ok(t) => t,
        Err(_) => return std::future::pending().await,
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

/// One job for a rollout thread.
struct Job {
    iteration: u64,
    version: u64,
    episode: u64,
    params: Arc<Vec<f64>>,
}

/// One session with the learner: register, receive the experiment, then run
/// assignments until the stream ends.
async fn session(url: &str, threads: usize, name: &str, token: Option<&str>) -> Result<()> {
    let channel = tonic::transport::Endpoint::from_shared(url.to_string())
        .with_context(|| format!("`{url}` is not a learner URL"))?
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .with_context(|| format!("connecting to {url}"))?;
    let mut client = RolloutClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (out_tx, out_rx) = mpsc::channel::<WorkerMessage>(4 * threads + 4);
    out_tx
        .send(WorkerMessage {
            body: Some(Out::Register(Register {
                name: name.to_string(),
                threads: threads as u32,
                protocol_version: PROTOCOL_VERSION,
            })),
        })
        .await
        .map_err(|_| anyhow!("session closed"))?;
    let mut request = tonic::Request::new(ReceiverStream::new(out_rx));
    if let Some(t) = token {
        let value = format!("Bearer {t}")
            .parse()
            .map_err(|_| anyhow!("the token has characters a header cannot carry"))?;
        request.metadata_mut().insert("authorization", value);
    }
    // Keep the Status itself as the error, so the caller can tell a refusal apart.
    let mut inbound = client
        .session(request)
        .await
        .map_err(anyhow::Error::new)?
        .into_inner();

    let experiment = match inbound.message().await? {
        Some(metapolicy_proto::LearnerMessage {
            body: Some(In::Experiment(e)),
        }) => e,
        other => {
            return Err(anyhow!(
                "the learner's first message was not the experiment: {other:?}"
            ));
        }
    };
    let cfg = ExperimentConfig::from_toml(
        &experiment.config_toml,
        std::path::Path::new("<experiment from the learner>"),
    )?;
    let domain = cfg.domain.build()?;
    let basis: Vec<Box<dyn Policy>> = experiment
        .basis_policies
        .iter()
        .enumerate()
        .map(|(i, b)| {
            Ok(
                PolicyFile::from_bytes(b, std::path::Path::new(&format!("<basis policy {i}>")))?
                    .build()?,
            )
        })
        .collect::<Result<_>>()?;
    let arch =
        Architecture::for_experiment(&cfg, domain.obs_dim(), domain.action_space(), basis.len());
    let network: Arc<dyn common::networks::PolicyNetwork> = Arc::from(arch.build());
    let basis = Arc::new(basis);
    let meta = cfg.train.policy == PolicyKind::Meta;
    info!(
        worker = experiment.worker_id,
        domain = domain.name(),
        basis = basis.len(),
        "experiment received"
    );

    let (job_tx, job_rx) = std::sync::mpsc::channel::<Job>();
    let job_rx = Arc::new(Mutex::new(job_rx));
    let mut handles = Vec::new();
    for _ in 0..threads {
        let (job_rx, out_tx, network, basis) = (
            job_rx.clone(),
            out_tx.clone(),
            network.clone(),
            basis.clone(),
        );
        let mut domain = domain.box_clone();
        let run_seed = experiment.run_seed;
        handles.push(std::thread::spawn(move || {
            loop {
                let job = match job_rx.lock().expect("job lock").recv() {
                    Ok(j) => j,
                    Err(_) => return,
                };
                let controller = if meta {
                    Controller::Meta { basis: &basis }
                } else {
                    Controller::Direct
                };
                let seed = episode_seed(run_seed, job.iteration, job.episode);
                let t = match rollout(
                    domain.as_mut(),
                    network.as_ref(),
                    &job.params,
                    &controller,
                    seed,
                ) {
                    Ok(t) => t,
                    Err(e) => {
                        warn!(error = %e, "episode failed");
                        return;
                    }
                };
                let msg = metapolicy_proto::Trajectory {
                    version: job.version,
                    iteration: job.iteration,
                    episode: job.episode,
                    obs_dim: t.obs_dim as u32,
                    observations: t.observations,
                    actions: t.choices.iter().map(|&c| c as u32).collect(),
                    rewards: t.rewards,
                    terminated: t.terminated,
                    continuous_actions: t.continuous_actions,
                    success: t.success,
                };
                if out_tx
                    .blocking_send(WorkerMessage {
                        body: Some(Out::Trajectory(msg)),
                    })
                    .is_err()
                {
                    return;
                }
            }
        }));
    }

    // Weights by version; an assignment names the version it must run with.
    let weights: RwLock<HashMap<u64, Arc<Vec<f64>>>> = RwLock::default();
    let result = loop {
        let msg = match inbound.message().await {
            Ok(Some(m)) => m,
            Ok(None) => break Ok(()),
            Err(status) => {
                break Err(anyhow!(
                    "the learner ended the session: {}",
                    status.message()
                ));
            }
        };
        match msg.body {
            Some(In::Weights(w)) => {
                let mut map = weights.write().expect("weights lock");
                // Keep only the newest versions.
                map.retain(|&v, _| v + 1 >= w.version);
                map.insert(w.version, Arc::new(w.parameters));
            }
            Some(In::Assignment(a)) => {
                let Some(params) = weights
                    .read()
                    .expect("weights lock")
                    .get(&a.version)
                    .cloned()
                else {
                    break Err(anyhow!(
                        "assignment for weights version {} that were never sent",
                        a.version
                    ));
                };
                for episode in a.episodes {
                    let _ = job_tx.send(Job {
                        iteration: a.iteration,
                        version: a.version,
                        episode,
                        params: params.clone(),
                    });
                }
            }
            Some(In::Shutdown(s)) => {
                info!(reason = %s.reason, "the learner asked us to stop");
                break Ok(());
            }
            Some(In::Heartbeat(_)) | Some(In::Experiment(_)) | None => {}
        }
    };
    drop(job_tx);
    drop(out_tx);
    for h in handles {
        let _ = tokio::task::spawn_blocking(move || h.join()).await;
    }
    result
}
