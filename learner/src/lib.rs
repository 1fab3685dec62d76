//! The metapolicy learner: it trains meta-policies that compose basis policies with
//! TRPO, on rollouts from local and remote workers.
//!
//! - [`experiment`]: an experiment ready to run (its config resolved once, at the edge).
//! - [`basis`]: the basis policies (given files, another experiment's, or the cache,
//!   made by the domain's recipe on a miss): `learner train-basis`.
//! - [`run`]: one experiment trained to the end (`learner --config`): the training
//!   loop, progress.csv, checkpoints, the final evaluation and figures.
//! - [`trpo`], [`advantages`], [`linear_baseline`]: the algorithm, one file each;
//!   [`distill`]: behaviour cloning of a composite, fine-tuning's first step.
//! - [`scheduler`]: which worker simulates which episode; batches in index order.
//! - [`service`]: the gRPC rollout service for remote workers.
//! - [`metrics`]: the run's Prometheus metrics at `/metrics`.
//! - [`compare`]: the fixed composition baselines a meta-policy is compared with.
//! - [`report`]: the paper's experiments over seeds, with verdicts (`learner report`).
//! - [`plots`]: self-contained SVG figures.
//! - [`record`]: the JSON records beside a run's files (summary.json and others).
//! - [`stop`] and [`error`]: the one shutdown flag, and the error type.
//! - [`terminal`]: stderr shared by the progress bars and the log.

pub mod advantages;
pub mod basis;
pub mod compare;
pub mod compute_pool;
pub mod distill;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod linear_baseline;
pub mod listen;
pub mod metrics;
pub mod plots;
pub mod probe;
pub mod record;
pub mod report;
pub mod run;
pub mod scheduler;
pub mod service;
pub mod shards;
pub mod stop;
pub mod terminal;
pub mod trpo;

pub use error::{Error, Result};
