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

/// A string a peer supplied (a worker's name or failure, a learner's goodbye, an
/// environment server's error) as it may enter a log line or an error: at most `max`
/// characters, control characters (newlines, ANSI escapes) escaped and nothing else, so a peer can
/// neither forge log lines nor flood the log. Every such string goes through here.
pub fn peer_text(s: &str, max: usize) -> String {
    let mut out = String::new();
    for c in s.chars().take(max) {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    if s.chars().nth(max).is_some() {
        out.push_str(&format!("… ({} bytes in all)", s.len()));
    }
    out
}

/// The binaries' `--version`: the crate version and the commit they were built from.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("METAPOLICY_COMMIT"),
    ")"
);

#[cfg(test)]
mod tests {
    use super::peer_text;

    #[test]
    fn peer_text_is_capped_and_escaped() {
        assert_eq!(peer_text("worker-3", 64), "worker-3");
        let forged = "w\n2026-01-01T00:00:00Z  INFO forged line\u{1b}[31m";
        let shown = peer_text(forged, 64);
        assert!(
            !shown.contains('\n') && !shown.contains('\u{1b}'),
            "{shown}"
        );
        assert!(shown.contains("\\n"), "{shown}");
        let long = "x".repeat(1 << 20);
        let shown = peer_text(&long, 64);
        assert!(shown.starts_with(&"x".repeat(64)), "{shown}");
        assert!(shown.ends_with("(1048576 bytes in all)"), "{shown}");
    }
}
