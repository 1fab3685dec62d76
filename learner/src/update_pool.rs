//! A persistent pool of threads for the TRPO update: `map(n, f)` runs f(0..n) spread
//! over the threads and the calling one, and returns the results in index order. It
//! decides only *where* each item runs, never how results combine, so what a caller
//! computes from them is the same for any number of threads.
//!
//! The threads live as long as the pool (one per run), and sleep between maps; a map
//! borrows its closure only until every thread that took it has finished with it. A
//! helper that has not woken by the time the caller has done all the items is not
//! waited for (the map is withdrawn), so a descheduled helper never holds a map up.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

/// The pool: `threads - 1` helpers plus the caller.
pub struct UpdatePool {
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
}

struct Shared {
    state: Mutex<State>,
    /// A new map was posted (or the pool is closing).
    posted: Condvar,
    /// The last helper finished the current map.
    finished: Condvar,
}

struct State {
    generation: u64,
    /// The current map, until the caller withdraws it.
    job: Option<Job>,
    /// Helpers inside the current map's work loop.
    running: usize,
    closing: bool,
}

/// A map's work loop with its lifetime erased: sound because `map` withdraws it and
/// then waits until no helper runs it (`running == 0`) before returning.
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn() + Sync));

// SAFETY: the pointee is `Sync` and outlives every use (see `Job`).
unsafe impl Send for Job {}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl UpdatePool {
    /// A pool of `threads` (at least 1; 1 runs everything on the caller).
    pub fn new(threads: usize) -> UpdatePool {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                running: 0,
                closing: false,
            }),
            posted: Condvar::new(),
            finished: Condvar::new(),
        });
        // Built up in place, so that a failed spawn drops (closes and joins) the
        // helpers already started.
        let mut pool = UpdatePool {
            shared,
            helpers: Vec::new(),
        };
        for i in 1..threads.max(1) {
            let shared = pool.shared.clone();
            let helper = std::thread::Builder::new()
                .name(format!("update-{i}"))
                .spawn(move || helper(&shared))
                .expect("spawning an update thread");
            pool.helpers.push(helper);
        }
        pool
    }

    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// f(i) for i in 0..n, on all the pool's threads; results in index order.
    pub fn map<T: Send>(&self, n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
        let next = AtomicUsize::new(0);
        let slots: Vec<Mutex<Option<T>>> = (0..n).map(|_| Mutex::new(None)).collect();
        let panicked = AtomicBool::new(false);
        let work = || {
            loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                match catch_unwind(AssertUnwindSafe(|| f(i))) {
                    Ok(v) => *slots[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(v),
                    Err(payload) => {
                        // Not dropped here: a payload whose drop panics would escape
                        // the loop, and the loop must not unwind (see `Job`).
                        std::mem::forget(payload);
                        panicked.store(true, Ordering::Relaxed);
                    }
                }
            }
        };
        if self.helpers.is_empty() || n <= 1 {
            work();
        } else {
            let job: &(dyn Fn() + Sync) = &work;
            // SAFETY: only the lifetime changes; the wait below outlives every use.
            let job: &'static (dyn Fn() + Sync) = unsafe { std::mem::transmute(job) };
            {
                let mut s = lock(&self.shared.state);
                s.job = Some(Job(job));
                s.generation += 1;
            }
            self.shared.posted.notify_all();
            work();
            let mut s = lock(&self.shared.state);
            // No helper takes it from now on; those that did are waited for.
            s.job = None;
            while s.running > 0 {
                s = self
                    .shared
                    .finished
                    .wait(s)
                    .unwrap_or_else(|e| e.into_inner());
            }
        }
        assert!(
            !panicked.load(Ordering::Relaxed),
            "an update thread panicked"
        );
        slots
            .into_iter()
            .map(|m| {
                m.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .expect("every item ran")
            })
            .collect()
    }
}

fn helper(shared: &Shared) {
    let mut seen = 0;
    loop {
        let job = {
            let mut s = lock(&shared.state);
            while s.generation == seen && !s.closing {
                s = shared.posted.wait(s).unwrap_or_else(|e| e.into_inner());
            }
            if s.closing {
                return;
            }
            seen = s.generation;
            // Withdrawn already: the caller did every item.
            let Some(job) = s.job else { continue };
            s.running += 1;
            job
        };
        // SAFETY: `map` keeps the closure alive until `running` is back to 0.
        unsafe { (*job.0)() };
        let mut s = lock(&shared.state);
        s.running -= 1;
        if s.running == 0 {
            shared.finished.notify_all();
        }
    }
}

impl Drop for UpdatePool {
    fn drop(&mut self) {
        lock(&self.shared.state).closing = true;
        self.shared.posted.notify_all();
        for h in self.helpers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_index_order_for_any_thread_count() {
        for threads in [1, 2, 3, 8] {
            let pool = UpdatePool::new(threads);
            assert_eq!(pool.threads(), threads);
            for round in 0..50usize {
                let n = round % 17;
                let data: Vec<usize> = (0..n).map(|i| i * round).collect();
                let out = pool.map(n, |i| data[i] + 1);
                assert_eq!(out, (0..n).map(|i| i * round + 1).collect::<Vec<_>>());
            }
        }
    }

    #[test]
    fn work_is_spread_over_the_threads() {
        let pool = UpdatePool::new(2);
        let names = pool.map(64, |_| {
            std::thread::sleep(std::time::Duration::from_millis(1));
            std::thread::current().name().map(str::to_owned)
        });
        assert!(names.iter().any(|n| n.as_deref() == Some("update-1")));
    }

    #[test]
    fn a_panicking_item_is_reported_to_the_caller_and_the_pool_goes_on() {
        let pool = UpdatePool::new(3);
        let caught = catch_unwind(AssertUnwindSafe(|| {
            pool.map(10, |i| {
                if i == 7 {
                    panic!("item 7");
                }
                i
            })
        }));
        assert!(caught.is_err());
        assert_eq!(pool.map(4, |i| i * 2), vec![0, 2, 4, 6]);
    }
}
