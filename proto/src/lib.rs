//! The learner <-> worker rollout protocol, generated from `proto/metapolicy.proto`.
//!
//! The message and service definitions live in the `.proto` file so that workers in
//! other languages can speak the protocol; this crate only re-exports the generated
//! Rust types.

#![allow(clippy::all, missing_docs)]

tonic::include_proto!("metapolicy.v1");
