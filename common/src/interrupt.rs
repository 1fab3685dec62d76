//! The process was asked to stop (SIGINT or SIGTERM to the learner): the long loops
//! and waits of this crate and of the environment client check it, so that a stop is
//! honoured within a fraction of a second in every phase, not when an episode of
//! ten million steps or a server's 24-hour start-up timeout ends. Each ends with
//! [`Error::Interrupted`]; its caller then drops the work in hand, as a stopped
//! iteration is dropped and redone on resume.
//!
//! Process-wide because a signal is: the learner's signal handler sets it. A worker
//! does not (a stopping worker finishes the episodes it holds).

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::{Error, Result};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// How often a blocking wait looks at the flag.
const SLICE: Duration = Duration::from_millis(100);

/// Asks every loop that checks to stop.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Whether a stop was asked for (a relaxed load: cheap enough for every step).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

thread_local! {
    /// Whether this thread's work is inside [`abandonable`].
    static ABANDONABLE: Cell<bool> = const { Cell::new(false) };
}

/// Runs `work` so that the loops inside it that ask [`abandon_now`] (a network's
/// recurrence over a batch, seconds for a large one) may end early once a stop is
/// asked for; `None` then, so that no result of work cut short is ever seen. Outside
/// such a call, [`abandon_now`] is always false: a network's output is whole.
pub fn abandonable<T>(work: impl FnOnce() -> T) -> Option<T> {
    /// Restores the thread's setting, also when `work` panics.
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            ABANDONABLE.with(|a| a.set(self.0));
        }
    }
    let _restore = Restore(ABANDONABLE.with(|a| a.replace(true)));
    let result = work();
    // The flag is never cleared while work runs, so work that saw it is discarded.
    (!requested()).then_some(result)
}

/// Whether the work in hand may stop now: a stop was asked for and the work runs
/// inside [`abandonable`], which discards its result.
pub fn abandon_now() -> bool {
    requested() && ABANDONABLE.with(Cell::get)
}

/// `Err(Interrupted { what })` once a stop was asked for.
pub fn check(what: &'static str) -> Result<()> {
    if requested() {
        Err(Error::Interrupted { what })
    } else {
        Ok(())
    }
}

/// [`mpsc::Receiver::recv_timeout`] that also ends, with `Interrupted { what }`,
/// within [`SLICE`] of a stop being asked for.
pub fn recv_timeout<T>(
    receiver: &mpsc::Receiver<T>,
    timeout: Duration,
    what: &'static str,
) -> Result<std::result::Result<T, mpsc::RecvTimeoutError>> {
    let deadline = Instant::now() + timeout;
    loop {
        check(what)?;
        let left = deadline.saturating_duration_since(Instant::now());
        match receiver.recv_timeout(left.min(SLICE)) {
            Err(mpsc::RecvTimeoutError::Timeout) if !left.is_zero() && left > SLICE => {}
            other => return Ok(other),
        }
    }
}
