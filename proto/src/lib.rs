//! The learner <-> worker rollout protocol, and the client of the environment
//! protocol ([`environment`]).
//!
//! The message and service definitions live in `proto/metapolicy.proto` (so that
//! workers in other languages can speak the protocol) and are generated into this
//! crate's root; [`wire`] holds everything else both sides must agree on: the
//! protocol version, the message size limit, heartbeats, and the conversions between
//! the simulation's trajectories and their messages; [`token`] reads the shared token
//! from the environment, for both.

#[allow(clippy::all, missing_docs)]
mod generated {
    tonic::include_proto!("metapolicy.v1");
}

pub use generated::*;

pub mod token;
pub mod wire;

pub mod environment;

/// The environment protocol's messages (`proto/environment.proto`).
#[allow(clippy::all, missing_docs)]
pub mod environment_v1 {
    tonic::include_proto!("metapolicy.environment.v1");
}

/// `metapolicy.proto` compiled (a `FileDescriptorSet`), for the learner's gRPC
/// reflection service: `grpcurl` and other clients list and call it without the file.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/metapolicy_descriptor.bin"));

/// An error and its causes on one line ("cannot read x: No such file"): for a message
/// sent on, where no reporter walks the chain.
pub(crate) fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

/// The binaries' `--version`: the crate version and the commit they were built from.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("METAPOLICY_COMMIT"),
    ")"
);
