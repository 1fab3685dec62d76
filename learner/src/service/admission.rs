//! Admission of TCP connections, before any of them has authenticated: at most
//! `limit` open at once (the rest are closed on accept), each must open a session
//! that passes the token check within `AUTHENTICATION_TIMEOUT` or be closed
//! (however many bytes or pings it sends), accept errors such as "too many open
//! files" back off instead of spinning, and the limit leaves file-descriptor
//! headroom for the learner's own files (checkpoints, progress). So no number of
//! idle, half-open or churning connections can take the run down.

use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::server::{Connected, TcpConnectInfo};
use tracing::warn;

/// How long a new connection may take to open an authenticated session.
pub const AUTHENTICATION_TIMEOUT: Duration = Duration::from_secs(10);

/// The peers (address and port) whose connection has an authenticated session: the
/// service adds them, a closing connection removes itself.
#[derive(Clone, Default)]
pub struct Authenticated(Arc<std::sync::Mutex<std::collections::HashSet<std::net::SocketAddr>>>);

impl Authenticated {
    pub fn admit(&self, peer: std::net::SocketAddr) {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(peer);
    }

    fn contains(&self, peer: &std::net::SocketAddr) -> bool {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .contains(peer)
    }

    fn forget(&self, peer: &std::net::SocketAddr) {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(peer);
    }
}

/// File descriptors kept free for the learner's own files and threads.
const FD_HEADROOM: u64 = 64;

/// Connections beyond the worker limit, for clients that retry or probe.
const SPARE_CONNECTIONS: u64 = 32;

/// How many connections may be open at once: the workers allowed plus some spare,
/// within the process's open-file limit less the headroom.
/// Warns when the open-file limit admits fewer connections than `max_workers`.
pub fn connection_limit(max_workers: usize) -> usize {
    let files = open_file_limit().unwrap_or(1024);
    let limit = limit_within(max_workers, files);
    if limit < max_workers {
        warn!(
            open_files = files,
            connections = limit,
            max_workers,
            "the open-file limit admits fewer connections than service.max_workers; \
             raise it (ulimit -n) or lower max_workers"
        );
    }
    limit
}

fn limit_within(max_workers: usize, open_files: u64) -> usize {
    let wanted = max_workers as u64 + SPARE_CONNECTIONS;
    wanted.min(open_files.saturating_sub(FD_HEADROOM).max(1)) as usize
}

/// The soft limit on open files (`Max open files` in /proc/self/limits).
fn open_file_limit() -> Option<u64> {
    let limits = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = limits.lines().find(|l| l.starts_with("Max open files"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

/// The stream of admitted connections of `listener`, for tonic's
/// `serve_with_incoming`. Its task ends with the runtime.
pub fn admitted(
    listener: TcpListener,
    limit: usize,
    authenticated: Authenticated,
) -> ReceiverStream<std::io::Result<AdmittedStream>> {
    let (tx, rx) = mpsc::channel(16);
    let permits = Arc::new(Semaphore::new(limit));
    let refused = Arc::new(AtomicU64::new(0));
    tokio::spawn(async move {
        let mut last_warning: Option<tokio::time::Instant> = None;
        let mut warn_now = |what: std::fmt::Arguments| {
            // One line per 10 s at most, whatever the flood.
            if last_warning.is_none_or(|t| t.elapsed() > Duration::from_secs(10)) {
                last_warning = Some(tokio::time::Instant::now());
                warn!("{what}");
            }
        };
        loop {
            let (stream, peer) = match listener.accept().await {
                Ok(accepted) => accepted,
                Err(e) => {
                    // Out of file descriptors (or another transient error): wait a
                    // little instead of spinning; open connections will close.
                    warn_now(format_args!("accepting a connection: {e}"));
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            };
            let Ok(permit) = permits.clone().try_acquire_owned() else {
                let n = refused.fetch_add(1, Ordering::Relaxed) + 1;
                warn_now(format_args!(
                    "refusing connections: {limit} open already (refused {n} so far)"
                ));
                drop(stream);
                continue;
            };
            // Small messages both ways: Nagle's algorithm would hold them back.
            let _ = stream.set_nodelay(true);
            let admitted = AdmittedStream {
                io: stream,
                _permit: permit,
                peer,
                authenticated: authenticated.clone(),
                deadline: Some(Box::pin(tokio::time::sleep(AUTHENTICATION_TIMEOUT))),
            };
            if tx.send(Ok(admitted)).await.is_err() {
                return;
            }
        }
    });
    ReceiverStream::new(rx)
}

/// A connection that holds one of the admission permits until it closes, and whose
/// reads fail once its deadline passes without an authenticated session on it.
pub struct AdmittedStream {
    io: TcpStream,
    _permit: OwnedSemaphorePermit,
    peer: std::net::SocketAddr,
    authenticated: Authenticated,
    deadline: Option<Pin<Box<tokio::time::Sleep>>>,
}

impl AdmittedStream {
    /// Polls the deadline (registering the waker): an error once it passed without
    /// an authenticated session; `None` from then on when there was one.
    fn expired(&mut self, cx: &mut Context<'_>) -> bool {
        let Some(deadline) = self.deadline.as_mut() else {
            return false;
        };
        if deadline.as_mut().poll(cx).is_pending() {
            return false;
        }
        if self.authenticated.contains(&self.peer) {
            self.deadline = None;
            return false;
        }
        true
    }
}

impl Drop for AdmittedStream {
    fn drop(&mut self) {
        self.authenticated.forget(&self.peer);
    }
}

impl AsyncRead for AdmittedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let this = &mut *self;
        if this.expired(cx) {
            return Poll::Ready(Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                "no authenticated session before the connection's deadline",
            )));
        }
        Pin::new(&mut this.io).poll_read(cx, buf)
    }
}

impl AsyncWrite for AdmittedStream {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }
}

impl Connected for AdmittedStream {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.io.connect_info()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limit_leaves_headroom_below_the_open_file_limit() {
        let files = open_file_limit().expect("Linux reports its limits");
        assert!(files >= 64);
        let limit = connection_limit(10_000) as u64;
        assert!(
            limit <= files - FD_HEADROOM || limit == 1,
            "{limit} of {files}"
        );
        assert_eq!(
            connection_limit(4) as u64,
            (4 + SPARE_CONNECTIONS).min(files - FD_HEADROOM)
        );
    }

    #[test]
    fn the_limit_keeps_headroom_for_the_learners_own_files() {
        assert_eq!(limit_within(256, 1024), 288);
        assert_eq!(limit_within(256, 256), 192);
        assert_eq!(limit_within(8, 10), 1);
    }
}
