//! The run's Prometheus metrics (`service.metrics_listen`): what the training loop
//! records after each iteration, and what the scheduler and the rollout service
//! count live, rendered in Prometheus's text exposition format on each scrape.
//!
//! - [`RunMetrics`]: the values, shared by the run and the endpoint;
//! - [`server`]: `GET /metrics` over HTTP/1.1 (hyper) on a thread of its own.

pub mod server;

use std::fmt::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::scheduler::EpisodeScheduler;

pub use server::RunningMetricsServer;

/// An `f64` read and written whole from any thread.
#[derive(Debug, Default)]
struct AtomicF64(AtomicU64);

impl AtomicF64 {
    fn set(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }

    fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// What an iteration adds to the metrics (from its progress row and its update).
#[derive(Clone, Copy, Debug, Default)]
pub struct IterationFigures {
    /// The iteration's index (0-based); the metric counts iterations done.
    pub iteration: usize,
    pub env_steps: u64,
    pub samples_per_second: f64,
    pub average_return: f64,
    pub success_rate: f64,
    pub update_seconds: f64,
}

/// One run's metrics. The training loop writes the per-iteration ones; the episode
/// counts come from the scheduler, and the worker count from the rollout service,
/// when they are read.
pub struct RunMetrics {
    /// `experiment="...",seed="..."`, on every series.
    labels: String,
    iterations_planned: u64,
    local_workers: u64,
    iteration: AtomicU64,
    env_steps: AtomicU64,
    samples_per_second: AtomicF64,
    average_return: AtomicF64,
    success_rate: AtomicF64,
    update_seconds_last: AtomicF64,
    update_seconds_total: AtomicF64,
    /// Remote workers connected now (the rollout service counts them).
    workers_connected: Arc<AtomicU64>,
    scheduler: Arc<EpisodeScheduler>,
}

impl RunMetrics {
    pub fn new(
        experiment: &str,
        seed: u64,
        iterations_planned: usize,
        local_workers: usize,
        scheduler: Arc<EpisodeScheduler>,
    ) -> RunMetrics {
        RunMetrics {
            labels: format!("experiment=\"{}\",seed=\"{seed}\"", label_value(experiment)),
            iterations_planned: iterations_planned as u64,
            local_workers: local_workers as u64,
            iteration: AtomicU64::new(0),
            env_steps: AtomicU64::new(0),
            samples_per_second: AtomicF64::default(),
            average_return: AtomicF64::default(),
            success_rate: AtomicF64::default(),
            update_seconds_last: AtomicF64::default(),
            update_seconds_total: AtomicF64::default(),
            workers_connected: Arc::new(AtomicU64::new(0)),
            scheduler,
        }
    }

    /// The counter the rollout service keeps its connected workers in.
    pub fn workers_connected(&self) -> Arc<AtomicU64> {
        self.workers_connected.clone()
    }

    /// Where a (resumed) run starts: its iterations and steps done, its update time.
    pub fn start_at(&self, iterations_done: usize, env_steps: u64, update_seconds: f64) {
        self.iteration
            .store(iterations_done as u64, Ordering::Relaxed);
        self.env_steps.store(env_steps, Ordering::Relaxed);
        self.update_seconds_total.set(update_seconds);
    }

    /// After an iteration.
    pub fn iteration_done(&self, it: &IterationFigures) {
        self.iteration
            .store(it.iteration as u64 + 1, Ordering::Relaxed);
        self.env_steps.store(it.env_steps, Ordering::Relaxed);
        self.samples_per_second.set(it.samples_per_second);
        self.average_return.set(it.average_return);
        self.success_rate.set(it.success_rate);
        self.update_seconds_last.set(it.update_seconds);
        self.update_seconds_total
            .set(self.update_seconds_total.get() + it.update_seconds);
    }

    /// The text exposition format (version 0.0.4): `# HELP`, `# TYPE`, one sample
    /// per metric.
    pub fn render(&self) -> String {
        let episodes = self.scheduler.counts();
        let metrics: [(&str, &str, &str, f64); 12] = [
            (
                "metapolicy_iteration",
                "gauge",
                "TRPO iterations done",
                self.iteration.load(Ordering::Relaxed) as f64,
            ),
            (
                "metapolicy_iterations_planned",
                "gauge",
                "TRPO iterations the run makes (train.iterations)",
                self.iterations_planned as f64,
            ),
            (
                "metapolicy_env_steps_total",
                "counter",
                "Environment steps sampled, over all iterations",
                self.env_steps.load(Ordering::Relaxed) as f64,
            ),
            (
                "metapolicy_samples_per_second",
                "gauge",
                "Environment steps per second of the last iteration (rollouts and update)",
                self.samples_per_second.get(),
            ),
            (
                "metapolicy_average_return",
                "gauge",
                "Mean undiscounted return of the last iteration's episodes",
                self.average_return.get(),
            ),
            (
                "metapolicy_success_rate",
                "gauge",
                "Share of the last iteration's episodes that reached the goal",
                self.success_rate.get(),
            ),
            (
                "metapolicy_workers_connected",
                "gauge",
                "Remote rollout workers connected",
                self.workers_connected.load(Ordering::Relaxed) as f64,
            ),
            (
                "metapolicy_local_workers",
                "gauge",
                "Rollout workers embedded in the learner (train.local_workers)",
                self.local_workers as f64,
            ),
            (
                "metapolicy_episodes_in_flight",
                "gauge",
                "Episodes of the current iteration out with a worker",
                episodes.in_flight as f64,
            ),
            (
                "metapolicy_episodes_reassigned_total",
                "counter",
                "Episodes handed to another worker after their holder timed out or was lost",
                episodes.reassigned as f64,
            ),
            (
                "metapolicy_trpo_update_seconds",
                "gauge",
                "Seconds the last iteration's TRPO update took",
                self.update_seconds_last.get(),
            ),
            (
                "metapolicy_trpo_update_seconds_total",
                "counter",
                "Seconds spent in TRPO updates, over all iterations",
                self.update_seconds_total.get(),
            ),
        ];
        let mut text = String::with_capacity(2048);
        for (name, kind, help, value) in metrics {
            let _ = writeln!(text, "# HELP {name} {help}");
            let _ = writeln!(text, "# TYPE {name} {kind}");
            let _ = writeln!(text, "{name}{{{}}} {}", self.labels, sample(value));
        }
        text
    }
}

/// A sample value as Prometheus writes one (`NaN`, `+Inf`, `-Inf` spelled its way).
fn sample(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 { "+Inf" } else { "-Inf" }.into()
    } else {
        format!("{v}")
    }
}

/// A label value with `\`, `"` and newlines escaped, as the format asks.
fn label_value(v: &str) -> String {
    v.replace('\\', r"\\")
        .replace('"', "\\\"")
        .replace('\n', r"\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn renders_every_metric_once_with_its_type_and_the_runs_labels() {
        let scheduler = EpisodeScheduler::new(Duration::from_secs(1));
        let m = RunMetrics::new("car \"sd\"", 3, 40, 2, scheduler);
        m.start_at(5, 5_000, 1.5);
        m.iteration_done(&IterationFigures {
            iteration: 5,
            env_steps: 6_000,
            samples_per_second: 2_500.0,
            average_return: f64::NAN,
            success_rate: 0.5,
            update_seconds: 0.25,
        });
        let text = m.render();
        let labels = r#"{experiment="car \"sd\"",seed="3"}"#;
        for line in [
            format!("metapolicy_iteration{labels} 6"),
            format!("metapolicy_iterations_planned{labels} 40"),
            format!("metapolicy_env_steps_total{labels} 6000"),
            format!("metapolicy_samples_per_second{labels} 2500"),
            format!("metapolicy_average_return{labels} NaN"),
            format!("metapolicy_local_workers{labels} 2"),
            format!("metapolicy_workers_connected{labels} 0"),
            format!("metapolicy_episodes_in_flight{labels} 0"),
            format!("metapolicy_trpo_update_seconds{labels} 0.25"),
            format!("metapolicy_trpo_update_seconds_total{labels} 1.75"),
            "# TYPE metapolicy_episodes_reassigned_total counter".to_string(),
        ] {
            assert!(text.lines().any(|l| l == line), "no `{line}` in\n{text}");
        }
        assert_eq!(text.lines().filter(|l| l.starts_with("# TYPE")).count(), 12);
    }
}
