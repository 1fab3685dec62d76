//! The simulation core of metapolicy, shared by the learner and the rollout workers.
//!
//! - [`domains`]: the RC car rooms (`rccar`, `car-sd`, `car-barrier`), Hybrid Control,
//!   and the sensing-noise wrapper, behind the one [`domains::Domain`] interface.
//! - [`policies`]: basis policies (`rbf-q`, `lqr`, `random`), their trainers, and the
//!   self-describing policy file format.
//! - [`config`]: the TOML experiment config, with errors that name the offending key.
//! - [`math`] and [`seed`]: bit-reproducible arithmetic and seed derivation, so that a
//!   run gives the same bits on every host and with any number of workers.

pub mod allocator;
pub mod composition;
pub mod config;
pub mod cpu;
pub mod domains;
pub mod episode;
pub mod error;
pub mod evaluation;
pub mod files;
pub mod footprint;
pub mod interrupt;
pub mod math;
pub mod networks;
pub mod policies;
pub mod rollout;
pub mod seed;
pub mod simulation;

pub use error::{Error, Result};
