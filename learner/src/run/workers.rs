//! The learner's local rollout workers: threads that take episodes from the episode
//! scheduler, simulate them with the experiment's [`Simulation`] (the same type a
//! remote worker uses) and hand the trajectories back.

use std::sync::Arc;
use std::thread::JoinHandle;

use metapolicy_common::simulation::Simulation;

use crate::scheduler::EpisodeScheduler;

/// Running local workers; [`LocalWorkers::join`] waits for them after the scheduler
/// is closed.
pub struct LocalWorkers {
    threads: Vec<JoinHandle<()>>,
}

impl LocalWorkers {
    /// Starts `count` workers (ids 0..count) on `scheduler`.
    pub fn start(
        count: usize,
        scheduler: &Arc<EpisodeScheduler>,
        simulation: &Simulation,
    ) -> crate::error::Result<LocalWorkers> {
        let threads = (0..count)
            .map(|w| {
                let scheduler = scheduler.clone();
                let mut simulation = simulation.fork();
                std::thread::Builder::new()
                    .name(format!("local-worker-{w}"))
                    .spawn(move || {
                        while let Some(a) = scheduler.next_assignment(w as u64) {
                            match simulation.training_episode(&a.params, a.iteration, a.episode) {
                                Ok(t) => {
                                    scheduler.submit(&a, t);
                                }
                                Err(e) => scheduler
                                    .fail(format!("local worker {w}, episode {}: {e}", a.episode)),
                            }
                        }
                    })
                    .map_err(|e| crate::error::Error::io("spawning a local worker", e))
            })
            .collect::<crate::error::Result<_>>()?;
        Ok(LocalWorkers { threads })
    }

    /// Waits for every worker to end (the scheduler must be closed first).
    pub fn join(self) {
        for t in self.threads {
            let _ = t.join();
        }
    }
}
