//! The learner's one shutdown mechanism: a flag that SIGINT or SIGTERM sets and that
//! every long phase (waiting for workers, each training iteration, each run of a
//! report) checks. A stopped run finishes its iteration, writes a checkpoint and
//! returns; nothing is torn down mid-write.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Whether a stop was asked for; clones share the flag.
#[derive(Clone, Debug, Default)]
pub struct Stop(Arc<AtomicBool>);

impl Stop {
    /// A flag that SIGINT or SIGTERM sets, watched on a thread of its own.
    pub fn on_signals() -> Stop {
        let stop = Stop::default();
        let flag = stop.clone();
        std::thread::spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            else {
                return;
            };
            rt.block_on(async {
                use tokio::signal::unix::{SignalKind, signal};
                let Ok(mut term) = signal(SignalKind::terminate()) else {
                    return;
                };
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
                tracing::info!("signal received: finishing the iteration and writing a checkpoint");
                flag.request();
                // Episodes, evaluations and environment servers starting stop too.
                metapolicy_common::interrupt::request();
            });
        });
        stop
    }

    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    pub fn requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}
