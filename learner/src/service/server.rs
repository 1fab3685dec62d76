//! The rollout service's tonic server, on a tokio runtime of its own (the learner's
//! training loop is synchronous): plaintext or TLS, connections admitted by
//! `admission` (capped, timed out before their first byte, TCP_NODELAY),
//! and a shutdown that tells every worker why before it closes. Beside the rollout
//! service: grpc.health.v1 and gRPC reflection (v1).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use metapolicy_proto::rollout_server::{Rollout, RolloutServer};
use metapolicy_proto::wire::MAX_MESSAGE_BYTES;
use tokio::sync::watch;
use tracing::warn;

use super::{Goodbye, RolloutService};
use crate::error::{Error, Result};

/// A running rollout server; `stop` shuts it down. One signal does it all: the
/// service's goodbye channel, which every session watches (to tell its worker why)
/// and so does the server (to stop accepting and close). Dropped without `stop`
/// (an error on the way out), it says the learner stopped on an error.
pub struct RunningServer {
    pub addr: SocketAddr,
    shutdown: Arc<watch::Sender<Option<Goodbye>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// On a shared port: the run's place there (no thread of its own).
    mount: Option<super::shared_port::Mount>,
}

/// How long a stopping server waits for workers to end their sessions.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

impl RunningServer {
    /// Tells every worker why the learner stops, lets sessions end for a short grace
    /// period, then closes.
    pub fn stop(mut self, goodbye: Goodbye) {
        // Off the shared port first, so no new session comes in to be sent away.
        self.mount.take();
        let _ = self.shutdown.send(Some(goodbye));
    }

    /// A run's service mounted on a shared port at `addr`: stopping it ends its
    /// sessions and unmounts it; the port goes on.
    pub(super) fn mounted(mount: super::shared_port::Mount, addr: SocketAddr) -> RunningServer {
        RunningServer {
            addr,
            shutdown: mount.service().shutdown_tx.clone(),
            thread: None,
            mount: Some(mount),
        }
    }
}

impl Drop for RunningServer {
    fn drop(&mut self) {
        self.mount.take();
        self.shutdown.send_if_modified(|g| {
            g.get_or_insert_with(|| Goodbye {
                reason: "the learner stopped on an error".into(),
                finished: false,
            });
            true
        });
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The server's TLS identity and optional client CA, read from PEM files (their
/// paths are absolute: the config resolved them).
pub fn tls_config(
    tls: &metapolicy_common::config::TlsConfig,
) -> Result<tonic::transport::ServerTlsConfig> {
    let read = |path: &std::path::Path, what: &str| {
        metapolicy_common::files::read_bounded(path, &format!("service.tls.{what}"))
    };
    let identity =
        tonic::transport::Identity::from_pem(read(&tls.cert, "cert")?, read(&tls.key, "key")?);
    let mut config = tonic::transport::ServerTlsConfig::new().identity(identity);
    if let Some(ca) = &tls.client_ca {
        config = config.client_ca_root(tonic::transport::Certificate::from_pem(read(
            ca,
            "client_ca",
        )?));
    }
    Ok(config)
}

/// What a server's lifecycle runs on: the connections with an authenticated
/// session (for admission) and the goodbye that stops it.
pub struct Lifecycle {
    pub authenticated: super::admission::Authenticated,
    pub shutdown: Arc<watch::Sender<Option<Goodbye>>>,
}

impl RolloutService {
    fn lifecycle(&self) -> Lifecycle {
        Lifecycle {
            authenticated: self.authenticated.clone(),
            shutdown: self.shutdown_tx.clone(),
        }
    }
}

/// Serves `service` on `addr` on a runtime of its own, over TLS when `tls` is given,
/// with at most `connection_limit` connections open at once (see `admission`).
pub fn spawn_server(
    service: RolloutService,
    addr: SocketAddr,
    tls: Option<tonic::transport::ServerTlsConfig>,
    connection_limit: usize,
) -> Result<RunningServer> {
    let lifecycle = service.lifecycle();
    spawn(service, lifecycle, addr, tls, connection_limit)
}

/// [`spawn_server`] for anything that answers the rollout protocol (one run's
/// service, or the port runs share), stopped by `lifecycle`'s goodbye.
pub fn spawn<S: Rollout>(
    service: S,
    lifecycle: Lifecycle,
    addr: SocketAddr,
    tls: Option<tonic::transport::ServerTlsConfig>,
    connection_limit: usize,
) -> Result<RunningServer> {
    let Lifecycle {
        authenticated,
        shutdown,
    } = lifecycle;
    let serving = |e: std::io::Error| Error::Serve {
        addr: addr.to_string(),
        source: Box::new(e),
    };
    let mut threads = tokio::runtime::Builder::new_multi_thread();
    threads.worker_threads(2);
    let crate::listen::Bound {
        runtime,
        listener,
        addr: local,
    } = crate::listen::bind(addr, threads)?;
    let mut builder = tonic::transport::Server::builder()
        // Workers behind NAT or a dead peer: probe the connection too.
        .http2_keepalive_interval(Some(Duration::from_secs(10)))
        .http2_keepalive_timeout(Some(Duration::from_secs(20)))
        // A worker needs one stream; a few more for retries, not thousands of
        // parallel guesses on one connection.
        .max_concurrent_streams(Some(8));
    if let Some(tls) = tls {
        builder = builder
            .tls_config(tls)
            .map_err(|e| Error::parse("the service.tls certificate or key is not valid PEM", e))?;
    }
    let (mut stopping, mut stopped) = (shutdown.subscribe(), shutdown.subscribe());
    let thread = std::thread::Builder::new()
        .name("rollout-server".into())
        .spawn(move || {
            runtime.block_on(async move {
                let server = RolloutServer::new(service)
                    .max_decoding_message_size(MAX_MESSAGE_BYTES)
                    .max_encoding_message_size(MAX_MESSAGE_BYTES);
                // grpc.health.v1 for probes (compose, Kubernetes, grpc-health-probe):
                // SERVING while the run takes workers, NOT_SERVING once it stops. It
                // needs no token: it says nothing but that.
                let (health, health_service) = tonic_health::server::health_reporter();
                health.set_serving::<RolloutServer<S>>().await;
                // Reflection, so grpcurl and grpcui can list and call the services
                // without the .proto files. Like health, it only describes.
                let reflection = match tonic_reflection::server::Builder::configure()
                    .register_encoded_file_descriptor_set(metapolicy_proto::FILE_DESCRIPTOR_SET)
                    .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
                    .build_v1()
                {
                    Ok(r) => Some(r),
                    Err(e) => {
                        warn!(error = %e, "no gRPC reflection: its descriptors did not load");
                        None
                    }
                };
                let incoming =
                    super::admission::admitted(listener, connection_limit, authenticated);
                let serve = builder
                    .add_service(health_service)
                    .add_optional_service(reflection)
                    .add_service(server)
                    .serve_with_incoming_shutdown(incoming, async move {
                        let _ = stopping.wait_for(Option::is_some).await;
                    });
                tokio::pin!(serve);
                tokio::select! {
                    result = &mut serve => {
                        if let Err(e) = result {
                            warn!(error = %e, "rollout server stopped");
                        }
                        return;
                    }
                    _ = stopped.wait_for(Option::is_some) => {}
                }
                health.set_not_serving::<RolloutServer<S>>().await;
                // Sessions end at once (workers get Shutdown); a stuck one does not
                // hold the learner.
                let _ = tokio::time::timeout(SHUTDOWN_GRACE, serve).await;
            });
            runtime.shutdown_background();
        })
        .map_err(serving)?;
    Ok(RunningServer {
        addr: local,
        shutdown,
        thread: Some(thread),
        mount: None,
    })
}
