//! A session's gRPC stream, on a thread of its own with a one-thread runtime: the
//! session sends requests through an unbounded channel (never blocks, never needs a
//! runtime) and waits for replies on a std channel, with its own timeout.

use std::sync::mpsc;
use std::time::Duration;

use tokio::sync::{mpsc as async_mpsc, oneshot};
use tokio_stream::wrappers::UnboundedReceiverStream;

use super::MAX_MESSAGE_BYTES;
use crate::environment_v1 as pb;
use crate::environment_v1::environment_client::EnvironmentClient as GrpcClient;
use crate::error_chain;

/// A session's gRPC stream, driven by a thread of its own.
pub(super) struct Connection {
    pub(super) requests: async_mpsc::UnboundedSender<pb::EnvironmentRequest>,
    pub(super) replies: mpsc::Receiver<std::result::Result<pb::EnvironmentReply, String>>,
    /// Ends the stream's thread when the session is dropped (even if the server hangs).
    _cancel: oneshot::Sender<()>,
}

impl Connection {
    pub(super) fn open(address: &str, timeout: Duration) -> Connection {
        let (requests, outbound) = async_mpsc::unbounded_channel();
        let (reply_tx, replies) = mpsc::channel();
        let (cancel, cancelled) = oneshot::channel();
        let url = format!("http://{address}");
        let thread = std::thread::Builder::new().name("environment-session".into());
        let spawned = thread.spawn(move || {
            let runtime = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(r) => r,
                Err(e) => {
                    let _ = reply_tx.send(Err(format!("no runtime for the session: {e}")));
                    return;
                }
            };
            runtime.block_on(async move {
                tokio::select! {
                    _ = cancelled => {}
                    _ = drive(url, timeout, outbound, &reply_tx) => {}
                }
            });
        });
        if let Err(e) = spawned {
            // The receiver then reports the session closed, with no reply.
            tracing::warn!(error = %e, "cannot start an environment session's thread");
        }
        Connection {
            requests,
            replies,
            _cancel: cancel,
        }
    }

    pub(super) fn why_closed(&self) -> String {
        match self.replies.try_recv() {
            Ok(Err(e)) => e,
            _ => "closed".into(),
        }
    }
}

async fn drive(
    url: String,
    timeout: Duration,
    outbound: async_mpsc::UnboundedReceiver<pb::EnvironmentRequest>,
    replies: &mpsc::Sender<std::result::Result<pb::EnvironmentReply, String>>,
) {
    let endpoint = match tonic::transport::Endpoint::from_shared(url.clone()) {
        Ok(e) => e.connect_timeout(timeout).tcp_nodelay(true),
        Err(e) => {
            let _ = replies.send(Err(format!("{url} is not an address: {e}")));
            return;
        }
    };
    let channel = match endpoint.connect().await {
        Ok(c) => c,
        Err(e) => {
            let _ = replies.send(Err(format!("cannot connect: {}", error_chain(&e))));
            return;
        }
    };
    let mut client = GrpcClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut inbound = match client.session(UnboundedReceiverStream::new(outbound)).await {
        Ok(r) => r.into_inner(),
        Err(status) => {
            let _ = replies.send(Err(format!(
                "the server refused the session: {}",
                crate::peer_text(status.message(), 2000)
            )));
            return;
        }
    };
    loop {
        let next = match inbound.message().await {
            Ok(Some(m)) => Ok(m),
            Ok(None) => Err("the server ended the session".to_string()),
            Err(status) => Err(format!(
                "the stream failed: {}",
                crate::peer_text(status.message(), 2000)
            )),
        };
        let end = next.is_err();
        if replies.send(next).is_err() || end {
            return;
        }
    }
}
