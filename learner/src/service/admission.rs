//! Admission of TCP connections, before any of them has authenticated. At most
//! `limit` are open at once, and a connection that has not authenticated cannot
//! keep one that an honest worker or a health probe needs: each address holds at
//! most `UNAUTHENTICATED_PER_ADDRESS` connections without an authenticated session,
//! and when every slot is taken a new connection evicts the oldest unauthenticated
//! one (an authenticated connection is never evicted). Each connection must open a
//! session that passes the token check within `AUTHENTICATION_TIMEOUT` or be closed
//! (however many bytes or pings it sends), accept errors such as "too many open
//! files" back off instead of spinning, and the limit leaves file-descriptor
//! headroom for the learner's own files (checkpoints, progress). So no number of
//! idle, half-open or churning connections can take the run down or lock anyone out.

use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc, oneshot};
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

/// Connections without an authenticated session one address may hold; more evict
/// its oldest. A worker opens one; a host behind NAT, a few at once.
pub const UNAUTHENTICATED_PER_ADDRESS: usize = 16;

/// How long a new connection waits for the slot of the connection it evicted.
const EVICTION_WAIT: Duration = Duration::from_secs(1);

/// The connections that have not (yet) authenticated, oldest first, each with the
/// sender that evicts it.
#[derive(Clone, Default)]
struct Unauthenticated(Arc<std::sync::Mutex<Pending>>);

#[derive(Default)]
struct Pending {
    next_id: u64,
    connections: std::collections::BTreeMap<u64, (std::net::SocketAddr, oneshot::Sender<()>)>,
}

impl Unauthenticated {
    fn lock(&self) -> std::sync::MutexGuard<'_, Pending> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Registers a new connection from `peer`, first evicting the oldest of that
    /// address's when it already holds its share, or the oldest of all when
    /// `full`. Connections that have since authenticated are dropped from the
    /// register (never evicted). Its id and the receiver its eviction fires.
    fn register(
        &self,
        peer: std::net::SocketAddr,
        full: bool,
        authenticated: &Authenticated,
    ) -> (u64, oneshot::Receiver<()>, bool) {
        let mut pending = self.lock();
        pending
            .connections
            .retain(|_, (p, _)| !authenticated.contains(p));
        let same_address = pending
            .connections
            .iter()
            .filter(|(_, (p, _))| p.ip() == peer.ip())
            .map(|(id, _)| *id)
            .collect::<Vec<_>>();
        let victim = if same_address.len() >= UNAUTHENTICATED_PER_ADDRESS {
            same_address.first().copied()
        } else if full {
            pending.connections.keys().next().copied()
        } else {
            None
        };
        if let Some(id) = victim
            && let Some((_, evict)) = pending.connections.remove(&id)
        {
            let _ = evict.send(());
        }
        let (tx, rx) = oneshot::channel();
        let id = pending.next_id;
        pending.next_id += 1;
        pending.connections.insert(id, (peer, tx));
        (id, rx, victim.is_some())
    }

    fn forget(&self, id: u64) {
        self.lock().connections.remove(&id);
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
    let evicted = Arc::new(AtomicU64::new(0));
    let unauthenticated = Unauthenticated::default();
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
            let full = permits.available_permits() == 0;
            let (id, evict, evicting) = unauthenticated.register(peer, full, &authenticated);
            if evicting {
                let n = evicted.fetch_add(1, Ordering::Relaxed) + 1;
                warn_now(format_args!(
                    "closing connections that have not authenticated to admit new ones \
                     ({limit} open at most, {UNAUTHENTICATED_PER_ADDRESS} per address; \
                     {n} closed so far)"
                ));
            }
            // The evicted connection gives its slot back as soon as its task sees
            // the eviction; every slot held by an authenticated session waits.
            let permit =
                match tokio::time::timeout(EVICTION_WAIT, permits.clone().acquire_owned()).await {
                    Ok(Ok(permit)) => permit,
                    _ => {
                        unauthenticated.forget(id);
                        warn_now(format_args!(
                            "refusing a connection: {limit} open already, all authenticated"
                        ));
                        continue;
                    }
                };
            // Small messages both ways: Nagle's algorithm would hold them back.
            let _ = stream.set_nodelay(true);
            let admitted = AdmittedStream {
                io: stream,
                _permit: permit,
                peer,
                authenticated: authenticated.clone(),
                deadline: Some(Box::pin(tokio::time::sleep(AUTHENTICATION_TIMEOUT))),
                unauthenticated: unauthenticated.clone(),
                id,
                evict: Some(evict),
            };
            if tx.send(Ok(admitted)).await.is_err() {
                return;
            }
        }
    });
    ReceiverStream::new(rx)
}

/// A connection that holds one of the admission permits until it closes, and whose
/// reads fail once its deadline passes without an authenticated session on it, or
/// once a newer connection evicted it before it authenticated.
pub struct AdmittedStream {
    io: TcpStream,
    _permit: OwnedSemaphorePermit,
    peer: std::net::SocketAddr,
    authenticated: Authenticated,
    deadline: Option<Pin<Box<tokio::time::Sleep>>>,
    unauthenticated: Unauthenticated,
    id: u64,
    /// Fires (or closes) when this connection is evicted; `None` once it has
    /// authenticated.
    evict: Option<oneshot::Receiver<()>>,
}

impl AdmittedStream {
    /// Polls the deadline and the eviction (registering the waker): true once the
    /// deadline passed without an authenticated session, or the connection was
    /// evicted before it had one.
    fn expired(&mut self, cx: &mut Context<'_>) -> bool {
        if self.evict.is_none() {
            return false;
        }
        if self.authenticated.contains(&self.peer) {
            self.unauthenticated.forget(self.id);
            self.evict = None;
            self.deadline = None;
            return false;
        }
        let evicted = self
            .evict
            .as_mut()
            .is_some_and(|e| Pin::new(e).poll(cx).is_ready());
        let late = self
            .deadline
            .as_mut()
            .is_some_and(|d| d.as_mut().poll(cx).is_ready());
        evicted || late
    }
}

impl Drop for AdmittedStream {
    fn drop(&mut self) {
        self.authenticated.forget(&self.peer);
        self.unauthenticated.forget(self.id);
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
                "no authenticated session before the connection's deadline or eviction",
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
