//! The learner's local rollout workers: each takes episodes from the episode
//! scheduler, simulates them with its own [`Simulation`] (the same type a remote
//! worker uses) and hands the trajectories back. They own no threads: each
//! iteration's rollouts run as one map over the run's [`ComputePool`], the threads
//! that then run the update, so rollouts and updates take turns on the same cores.

use std::sync::Mutex;

use metapolicy_common::simulation::Simulation;

use crate::compute_pool::ComputePool;
use crate::scheduler::EpisodeScheduler;
use crate::stop::Stop;

/// The local workers (ids 0..count) and their simulations.
pub struct LocalWorkers {
    /// One per worker; locked only by the thread running that worker (the lock
    /// makes a worker's simulation shareable with the pool's closure).
    simulations: Vec<Mutex<Simulation>>,
}

impl LocalWorkers {
    /// `count` workers, each with a fork of `simulation`.
    pub fn new(count: usize, simulation: &Simulation) -> LocalWorkers {
        LocalWorkers {
            simulations: (0..count).map(|_| Mutex::new(simulation.fork())).collect(),
        }
    }

    pub fn count(&self) -> usize {
        self.simulations.len()
    }

    /// Runs every worker on `pool` (one thread each, as far as the pool has them)
    /// until the current iteration needs no more episodes: its batch is complete, an
    /// episode failed, the scheduler closed, or `stop` was asked for. The caller then
    /// collects the batch from the scheduler, which says which of these it was.
    pub fn sample(&self, pool: &ComputePool, scheduler: &EpisodeScheduler, stop: &Stop) {
        let count = self.count();
        pool.map_on(count, count, |w| {
            let mut simulation = self.simulations[w]
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            while let Some(a) = scheduler.next_assignment_for_batch(w as u64, &|| stop.requested())
            {
                // A panic is a bug, but it ends the batch with an error naming the
                // episode, like a failed one, instead of unwinding through the pool.
                let episode = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    simulation.training_episode(&a.params, a.iteration, a.episode)
                }));
                match episode {
                    Ok(Ok(t)) => {
                        scheduler.submit(&a, t);
                    }
                    // A signal mid-episode: the iteration is dropped, not failed.
                    Ok(Err(metapolicy_common::Error::Interrupted { .. })) => return,
                    Ok(Err(e)) => {
                        scheduler.fail(format!("local worker {w}, episode {}: {e}", a.episode))
                    }
                    Err(_) => scheduler.fail(format!(
                        "local worker {w}, episode {}: the simulation panicked (a bug; the \
                         log above has its message)",
                        a.episode
                    )),
                }
            }
        });
    }
}
