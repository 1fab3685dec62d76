//! The run's threads, one pool for all its compute: the local workers' rollouts and
//! the TRPO update take turns on the same threads, so the two never compete for the
//! cores and no thread idles in one phase while the other runs short of them.
//!
//! `map(n, f)` runs f(0..n) spread over the pool's map width of threads (the caller
//! among them) and returns the results in index order; `map_on(k, n, f)` uses at
//! most k. (The run's pool has as many threads as the larger of the update's and the
//! local workers', and the update's as its width.) The pool decides only *where*
//! each item runs, never how results combine, so what a caller computes from them is
//! the same for any number of threads.
//!
//! The threads live as long as the pool (one per run). Between maps a thread spins
//! for a moment (`SPIN`) before it sleeps: the update posts ~15 maps a few
//! microseconds apart, and waking a sleeping thread costs more than one of them. A
//! map borrows its closure only until every thread that took it has finished with
//! it; a map posted from inside an item runs there, on that thread alone; a helper
//! that has not woken by the time the caller has done all the items is not waited
//! for (the map is withdrawn), so a descheduled helper never holds a map up.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle thread watches for the next map before it sleeps: longer than
/// the serial work between two of the update's maps (vector sums, CG's scalars),
/// far shorter than a phase.
const SPIN: Duration = Duration::from_micros(100);

/// The pool: `threads - 1` helpers plus the caller.
pub struct ComputePool {
    shared: Arc<Shared>,
    helpers: Vec<JoinHandle<()>>,
    /// How many threads `map` uses.
    width: usize,
}

struct Shared {
    state: Mutex<State>,
    /// `State::generation`, readable without the lock (the helpers' spin).
    generation: AtomicU64,
    /// Helpers inside the current map's closure. Raised under the lock (so that a
    /// withdrawn map gains none), lowered without it.
    running: AtomicUsize,
    /// A new map was posted (or the pool is closing).
    posted: Condvar,
    /// The last helper finished the current map.
    finished: Condvar,
}

struct State {
    generation: u64,
    /// The current map, until the caller withdraws it.
    job: Option<Job>,
    /// Helpers that may still join the current map (its thread limit less the caller
    /// and those that joined).
    seats: usize,
    closing: bool,
}

/// A map's work loop with its lifetime erased: sound because `map` withdraws it and
/// then waits until no helper runs it (`running == 0`) before returning.
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn() + Sync));

// SAFETY: the pointee is `Sync` and outlives every use (see `Job`).
unsafe impl Send for Job {}

/// A run's evaluations run on its pool, every thread of it.
impl metapolicy_common::evaluation::Threads for ComputePool {
    fn count(&self) -> usize {
        self.threads()
    }

    fn each(&self, chunks: usize, chunk: &(dyn Fn(usize) + Sync)) {
        self.map_on(self.threads(), chunks, chunk);
    }
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl ComputePool {
    /// A pool of `threads` (at least 1; 1 runs everything on the caller), all of
    /// them used by `map`.
    pub fn new(threads: usize) -> std::io::Result<ComputePool> {
        ComputePool::with_width(threads, threads)
    }

    /// A pool of `threads` whose `map` uses `width` of them (at least 1).
    pub fn with_width(threads: usize, width: usize) -> std::io::Result<ComputePool> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                seats: 0,
                closing: false,
            }),
            generation: AtomicU64::new(0),
            running: AtomicUsize::new(0),
            posted: Condvar::new(),
            finished: Condvar::new(),
        });
        // Built up in place, so that a failed spawn drops (closes and joins) the
        // helpers already started.
        let mut pool = ComputePool {
            shared,
            helpers: Vec::new(),
            width: width.clamp(1, threads.max(1)),
        };
        for i in 1..threads.max(1) {
            let shared = pool.shared.clone();
            let helper = std::thread::Builder::new()
                .name(format!("compute-{i}"))
                .spawn(move || helper(&shared))?;
            pool.helpers.push(helper);
        }
        Ok(pool)
    }

    pub fn threads(&self) -> usize {
        self.helpers.len() + 1
    }

    /// f(i) for i in 0..n, on the pool's map width of threads; results in index
    /// order.
    pub fn map<T: Send>(&self, n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
        self.map_on(self.width, n, f)
    }

    /// f(i) for i in 0..n on at most `threads` of the pool's threads (the caller's
    /// among them); results in index order.
    pub fn map_on<T: Send>(
        &self,
        threads: usize,
        n: usize,
        f: impl Fn(usize) -> T + Sync,
    ) -> Vec<T> {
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
        let helpers = threads
            .min(self.threads())
            .saturating_sub(1)
            .min(n.saturating_sub(1));
        if helpers == 0 || IN_MAP.get() {
            work();
        } else {
            let job: &(dyn Fn() + Sync) = &work;
            // SAFETY: only the lifetime changes; the wait below outlives every use.
            let job: &'static (dyn Fn() + Sync) = unsafe { std::mem::transmute(job) };
            {
                let mut s = lock(&self.shared.state);
                s.job = Some(Job(job));
                s.seats = helpers;
                s.generation += 1;
                self.shared
                    .generation
                    .store(s.generation, Ordering::Release);
            }
            self.shared.posted.notify_all();
            in_map(work);
            // No helper takes it from now on; those that did are waited for.
            lock(&self.shared.state).job = None;
            let spin_until = Instant::now() + SPIN;
            while self.shared.running.load(Ordering::Acquire) > 0 && Instant::now() < spin_until {
                std::hint::spin_loop();
            }
            let mut s = lock(&self.shared.state);
            while self.shared.running.load(Ordering::Acquire) > 0 {
                s = self
                    .shared
                    .finished
                    .wait(s)
                    .unwrap_or_else(|e| e.into_inner());
            }
        }
        assert!(
            !panicked.load(Ordering::Relaxed),
            "a compute thread panicked"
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

thread_local! {
    /// Set while this thread runs a map's items: a map posted from inside one runs
    /// on its caller alone (a helper waiting for its own map would wait for itself).
    static IN_MAP: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with `IN_MAP` set, restoring it after.
fn in_map(f: impl FnOnce()) {
    let outer = IN_MAP.replace(true);
    f();
    IN_MAP.set(outer);
}

fn helper(shared: &Shared) {
    let mut seen = 0;
    // Whether to watch for the next map before sleeping: not after a map with no
    // seat left (a pool wider than the update sleeps through the update's maps).
    let mut spin = true;
    loop {
        let spin_until = Instant::now() + if spin { SPIN } else { Duration::ZERO };
        while shared.generation.load(Ordering::Acquire) == seen && Instant::now() < spin_until {
            std::hint::spin_loop();
        }
        let job = {
            let mut s = lock(&shared.state);
            while s.generation == seen && !s.closing {
                s = shared.posted.wait(s).unwrap_or_else(|e| e.into_inner());
            }
            if s.closing {
                return;
            }
            seen = s.generation;
            // Withdrawn already (the caller did every item), or enough threads on it.
            let Some(job) = s.job else {
                spin = true;
                continue;
            };
            if s.seats == 0 {
                spin = false;
                continue;
            }
            spin = true;
            s.seats -= 1;
            shared.running.fetch_add(1, Ordering::AcqRel);
            job
        };
        // SAFETY: `map` keeps the closure alive until `running` is back to 0.
        in_map(|| unsafe { (*job.0)() });
        if shared.running.fetch_sub(1, Ordering::AcqRel) == 1 {
            // Under the lock, so that a caller about to wait cannot miss it.
            let _s = lock(&shared.state);
            shared.finished.notify_all();
        }
    }
}

impl Drop for ComputePool {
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
    fn an_evaluation_on_the_pool_is_the_one_on_threads_of_its_own() {
        use metapolicy_common::evaluation::{OwnThreads, run_parallel_with};
        // Each chunk's state counts the episodes it ran; the results must not show it.
        let run = |ran: &mut usize, i: usize| {
            *ran += 1;
            Ok(i * i)
        };
        let alone = run_parallel_with(37, &OwnThreads(1), || 0usize, run).unwrap();
        for threads in [1, 2, 3] {
            let pool = ComputePool::with_width(threads, 1).unwrap();
            assert_eq!(run_parallel_with(37, &pool, || 0usize, run).unwrap(), alone);
        }
        // A panicking episode is an error, on the pool as on threads of its own.
        let pool = ComputePool::new(2).unwrap();
        let panics = |_: &mut (), i: usize| -> metapolicy_common::Result<usize> {
            assert!(i != 20, "episode 20 breaks");
            Ok(i)
        };
        for threads in [
            &pool as &dyn metapolicy_common::evaluation::Threads,
            &OwnThreads(2),
        ] {
            let e = run_parallel_with(37, threads, || (), panics).unwrap_err();
            assert!(
                e.to_string().contains("an evaluation thread panicked"),
                "{e}"
            );
        }
        // The pool still works after it.
        assert_eq!(pool.map(3, |i| i), vec![0, 1, 2]);
    }

    #[test]
    fn results_come_back_in_index_order_for_any_thread_count() {
        for threads in [1, 2, 3, 8] {
            let pool = ComputePool::new(threads).unwrap();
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
        let pool = ComputePool::new(2).unwrap();
        let names = pool.map(64, |_| {
            std::thread::sleep(std::time::Duration::from_millis(1));
            std::thread::current().name().map(str::to_owned)
        });
        assert!(names.iter().any(|n| n.as_deref() == Some("compute-1")));
    }

    #[test]
    fn map_on_uses_at_most_the_threads_it_is_given() {
        let pool = ComputePool::new(3).unwrap();
        let caller = std::thread::current().id();
        let narrow = ComputePool::with_width(3, 2).unwrap();
        for limit in [1, 2] {
            for _ in 0..20 {
                let ids = if limit == 2 {
                    narrow.map(32, |_| {
                        std::thread::sleep(std::time::Duration::from_micros(200));
                        std::thread::current().id()
                    })
                } else {
                    pool.map_on(limit, 32, |_| {
                        std::thread::sleep(std::time::Duration::from_micros(200));
                        std::thread::current().id()
                    })
                };
                let mut distinct: Vec<_> = ids.clone();
                distinct.sort_by_key(|id| format!("{id:?}"));
                distinct.dedup();
                assert!(
                    distinct.len() <= limit,
                    "{} threads for a limit of {limit}",
                    distinct.len()
                );
                if limit == 1 {
                    assert!(ids.iter().all(|&id| id == caller));
                }
            }
        }
    }

    #[test]
    fn a_map_inside_an_item_runs_on_that_thread() {
        let pool = ComputePool::new(2).unwrap();
        let sums = pool.map(8, |i| {
            std::thread::sleep(std::time::Duration::from_micros(100));
            pool.map(4, |j| i * 10 + j).into_iter().sum::<usize>()
        });
        assert_eq!(sums, (0..8).map(|i| 40 * i + 6).collect::<Vec<_>>());
    }

    #[test]
    fn a_panicking_item_is_reported_to_the_caller_and_the_pool_goes_on() {
        let pool = ComputePool::new(3).unwrap();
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
