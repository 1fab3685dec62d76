//! The metapolicy learner: basis-policy training, and the pieces of TRPO meta-policy
//! learning, one file per algorithm piece.
//!
//! - [`baseline`]: rllab's linear feature baseline.
//! - [`advantages`]: discounted returns and GAE.
//! - [`trpo`]: the TRPO update (surrogate, exact Fisher-vector product, conjugate
//!   gradient, line search).
//! - [`train_basis`]: `learner train-basis`.

pub mod advantages;
pub mod baseline;
pub mod baselines;
pub mod experiment;
pub mod plots;
pub mod report;
pub mod scheduler;
pub mod server;
pub mod train_basis;
pub mod trpo;
