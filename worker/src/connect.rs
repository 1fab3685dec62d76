//! `worker --connect URL`: runs the episodes a learner assigns, with the weights of
//! the version it was given, and streams the trajectories back.
//!
//! The learner sends everything needed (config, basis policy files); the worker keeps
//! nothing between sessions. When the learner goes away, or goes silent for too many
//! heartbeats, the worker reconnects with backoff. SIGINT or SIGTERM makes it finish
//! the episodes it holds, hand them in, and exit 0.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use metapolicy_common::config::HEARTBEATS_MISSED_LIMIT;
use metapolicy_proto::learner_message::Body as In;
use metapolicy_proto::rollout_client::RolloutClient;
use metapolicy_proto::wire::{
    MAX_MESSAGE_BYTES, PROTOCOL_VERSION, heartbeat_now, weights_from_message,
};
use metapolicy_proto::worker_message::Body as Out;
use metapolicy_proto::{Register, TrajectoryBatch, WorkerMessage};
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tracing::{info, warn};

pub use crate::endpoint::ClientTls;
use crate::endpoint::{endpoint, fatal, hint};
use crate::environments::AllowedEnvironments;
use crate::rollouts::{Job, Received};

/// Longest wait between reconnection attempts.
const MAX_BACKOFF: Duration = Duration::from_secs(5);
/// A session at least this long resets the reconnection backoff.
const SESSION_THAT_COUNTS: Duration = Duration::from_secs(10);
/// How long a stopping worker waits for the learner to take its last results.
const DRAIN_GRACE: Duration = Duration::from_secs(10);

/// Everything `worker --connect` was told.
#[derive(Clone, Debug)]
pub struct ConnectOptions {
    pub url: String,
    pub threads: usize,
    pub name: String,
    pub token: Option<String>,
    pub tls: ClientTls,
    /// Exit 0 once the learner says the run is finished.
    pub once: bool,
    /// Touched at every heartbeat while a session is up.
    pub status_file: Option<PathBuf>,
    /// The external environments this worker may run, and their servers.
    pub environments: AllowedEnvironments,
    /// Send the token in plaintext beyond loopback.
    pub insecure: bool,
}

/// How a session ended, when it ended without an error.
enum SessionEnd {
    /// The learner closed the session; `finished` when the run is over.
    Closed { finished: bool },
    /// A signal arrived; in-flight work was handed in.
    Stopped,
}

/// Connects, works, and reconnects until a signal arrives (or, with `once`, the run
/// is finished).
pub fn run(options: &ConnectOptions) -> Result<()> {
    let endpoint = endpoint(
        &options.url,
        &options.tls,
        options.token.as_deref(),
        options.insecure,
    )?;
    // One thread for all network work: the cores are for the rollout threads.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let (stop_tx, stop) = watch::channel(false);
        tokio::spawn(async move {
            shutdown_signal().await;
            info!("signal received: finishing the episodes in hand");
            let _ = stop_tx.send(true);
        });
        let mut backoff = Duration::from_millis(200);
        loop {
            let started = std::time::Instant::now();
            match session(&endpoint, options, stop.clone()).await {
                Ok(SessionEnd::Stopped) => return Ok(()),
                Ok(SessionEnd::Closed { finished }) => {
                    info!(finished, "the learner ended the session");
                    if finished && options.once {
                        return Ok(());
                    }
                    // Only a session that lasted, or a run that finished (the next
                    // one, of a report, starts at once), resets the backoff: a
                    // learner that closes every session at once is not hammered.
                    if finished || started.elapsed() >= SESSION_THAT_COUNTS {
                        backoff = Duration::from_millis(200);
                    }
                }
                Err(e) => {
                    if let Some(fatal) = fatal(&e, &options.url) {
                        return Err(fatal);
                    }
                    let hint = hint(&e, &options.url);
                    warn!(error = %metapolicy_proto::peer_text(&format!("{e:#}{hint}"), 2000), retry_in = ?backoff, "session failed");
                }
            }
            if *stop.borrow() {
                return Ok(());
            }
            let mut stop = stop.clone();
            tokio::select! {
                _ = tokio::time::sleep(jitter(backoff)) => {}
                _ = stop.changed() => return Ok(()),
            }
            backoff = (backoff * 2).min(MAX_BACKOFF);
        }
    })
}

/// Spreads reconnections of many workers over time (up to +25%).
fn jitter(d: Duration) -> Duration {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |t| t.subsec_nanos());
    d + d.mul_f64(f64::from(nanos % 1000) / 4000.0)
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

/// One session with the learner: register, receive the experiment, then run
/// assignments until the stream ends or a signal arrives.
async fn session(
    endpoint: &tonic::transport::Endpoint,
    options: &ConnectOptions,
    mut stop: watch::Receiver<bool>,
) -> Result<SessionEnd> {
    let threads = options.threads;
    let channel = tokio::select! {
        c = endpoint.connect() => c.with_context(|| format!("connecting to {}", options.url))?,
        _ = stop.changed() => return Ok(SessionEnd::Stopped),
    };
    let mut client = RolloutClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let (out_tx, out_rx) = mpsc::channel::<WorkerMessage>(8 * threads + 4);
    out_tx
        .send(WorkerMessage {
            body: Some(Out::Register(Register {
                name: options.name.clone(),
                threads: threads as u32,
                protocol_version: PROTOCOL_VERSION,
            })),
        })
        .await
        .map_err(|_| anyhow!("session closed"))?;
    let mut request = tonic::Request::new(ReceiverStream::new(out_rx));
    if let Some(t) = &options.token {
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

    let experiment = match inbound.message().await.map_err(anyhow::Error::new)? {
        Some(metapolicy_proto::LearnerMessage {
            body: Some(In::Experiment(e)),
        }) => e,
        other => {
            return Err(anyhow!(
                "the learner's first message was not the experiment: {other:?}"
            ));
        }
    };
    let received = Received::from_experiment(&experiment, &options.environments)?;
    info!(
        worker = experiment.worker_id,
        domain = received.simulation.domain().name(),
        basis = received.simulation.basis().len(),
        "experiment received"
    );
    // The learner never has more than `max_in_flight` episodes out with us; more is a
    // broken learner.
    let max_in_flight = (experiment.max_in_flight as usize).clamp(threads, 64 * threads);
    let (job_tx, job_rx) = std::sync::mpsc::sync_channel::<Job>(max_in_flight);
    let (results_tx, results_rx) = mpsc::channel::<Out>(max_in_flight);
    let handles = received.spawn_threads(threads, job_rx, &results_tx);
    drop(results_tx);
    let sender = tokio::spawn(send_results(results_rx, out_tx.clone()));
    let heartbeats = {
        let (out, period) = (out_tx.clone(), received.heartbeat);
        let status_file = options.status_file.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            loop {
                tick.tick().await;
                if let Some(path) = &status_file
                    && let Err(e) = std::fs::write(path, b"connected\n")
                {
                    warn!(path = %path.display(), error = %e, "cannot write the status file");
                }
                let beat = WorkerMessage {
                    body: Some(Out::Heartbeat(heartbeat_now())),
                };
                if out.send(beat).await.is_err() {
                    return;
                }
            }
        })
    };
    let silence = received.heartbeat * HEARTBEATS_MISSED_LIMIT;

    // Weights by version; an assignment names the version it must run with.
    let mut weights: HashMap<u64, Arc<Vec<f64>>> = HashMap::new();
    let result = loop {
        let msg = tokio::select! {
            m = tokio::time::timeout(silence, inbound.message()) => m,
            _ = stop.changed() => break Ok(SessionEnd::Stopped),
        };
        let msg = match msg {
            Err(_) => break Err(anyhow!("the learner sent nothing for {silence:?}")),
            Ok(Ok(Some(m))) => m,
            Ok(Ok(None)) => break Ok(SessionEnd::Closed { finished: false }),
            Ok(Err(status)) => break Err(anyhow::Error::new(status)),
        };
        match msg.body {
            Some(In::Weights(w)) => {
                let expected = received.simulation.network().parameter_count();
                let params = match weights_from_message(&w, expected) {
                    Ok(params) => params,
                    Err(why) => break Err(anyhow!("the learner sent bad weights: {why}")),
                };
                // Keep only the newest versions.
                weights.retain(|&v, _| v + 1 >= w.version);
                weights.insert(w.version, Arc::new(params));
            }
            Some(In::Assignment(a)) => {
                let Some(params) = weights.get(&a.version).cloned() else {
                    break Err(anyhow!(
                        "assignment for weights version {} that were never sent",
                        a.version
                    ));
                };
                let mut overfull = false;
                for episode in a.episodes {
                    let job = Job {
                        iteration: a.iteration,
                        version: a.version,
                        episode,
                        params: params.clone(),
                    };
                    if job_tx.try_send(job).is_err() {
                        overfull = true;
                    }
                }
                if overfull {
                    break Err(anyhow!(
                        "the learner had more than the {max_in_flight} episodes it promised out with this worker"
                    ));
                }
            }
            Some(In::Shutdown(s)) => {
                info!(reason = %metapolicy_proto::peer_text(&s.reason, 500), "the learner is stopping");
                break Ok(SessionEnd::Closed {
                    finished: s.finished,
                });
            }
            Some(In::Heartbeat(_)) | Some(In::Experiment(_)) | None => {}
        }
    };
    // Let the threads finish the episodes in hand (they were assigned to us), then
    // close our side so the learner sees everything before the end of the stream.
    drop(job_tx);
    heartbeats.abort();
    let _ = heartbeats.await;
    if matches!(result, Ok(SessionEnd::Stopped)) {
        let joined = tokio::task::spawn_blocking(move || {
            for h in handles {
                let _ = h.join();
            }
        });
        let _ = tokio::time::timeout(DRAIN_GRACE, joined).await;
        let _ = tokio::time::timeout(DRAIN_GRACE, sender).await;
        drop(out_tx);
        // The learner ends its side once it has read ours.
        let _ = tokio::time::timeout(DRAIN_GRACE, async {
            while let Ok(Some(_)) = inbound.message().await {}
        })
        .await;
        info!("handed in the episodes in hand: exiting");
    }
    // Otherwise the threads are left to end by themselves: their queue is closed, and
    // a send to a dead session fails once tonic drops its request stream.
    result
}

/// Sends the rollout threads' results: every trajectory that is ready goes in one
/// batch message, so a busy worker sends few messages.
async fn send_results(mut results: mpsc::Receiver<Out>, out: mpsc::Sender<WorkerMessage>) {
    let send = |body: Out| {
        let out = out.clone();
        async move { out.send(WorkerMessage { body: Some(body) }).await.is_ok() }
    };
    while let Some(first) = results.recv().await {
        let mut ready = vec![first];
        while let Ok(more) = results.try_recv() {
            ready.push(more);
        }
        let mut batch = Vec::with_capacity(ready.len());
        for body in ready {
            match body {
                Out::Trajectories(mut b) => batch.append(&mut b.trajectories),
                other => {
                    // A failure goes after the trajectories finished before it.
                    let done = std::mem::take(&mut batch);
                    if !done.is_empty()
                        && !send(Out::Trajectories(TrajectoryBatch { trajectories: done })).await
                    {
                        return;
                    }
                    if !send(other).await {
                        return;
                    }
                }
            }
        }
        if !batch.is_empty()
            && !send(Out::Trajectories(TrajectoryBatch {
                trajectories: batch,
            }))
            .await
        {
            return;
        }
    }
}
