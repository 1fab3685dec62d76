//! The client of the environment protocol (`environment.proto`): what an external
//! domain (`metapolicy_common::domains::external`) opens its sessions with.
//!
//! - [`install`] makes this the client external domains use (the binaries call it);
//! - a session starts the server first when the config gives a `command` (one process
//!   per session, killed when the session ends; the address is read from the line
//!   the server prints once it listens), or connects to the config's `address`;
//! - each session's gRPC stream runs on a thread of its own with a one-thread
//!   runtime, so a rollout thread (async or not) steps it with plain blocking calls;
//! - everything the server says is checked against the protocol and the spec
//!   before the domain sees it: errors name the field ([`messages`]).
//!
//! [`connection`] holds a session's stream and its thread, [`process`] a server the
//! session started.

mod connection;
pub mod messages;
mod process;

use std::sync::mpsc;
use std::time::Duration;

use metapolicy_common::domains::Action;
use metapolicy_common::domains::external::{
    EnvironmentClient, EnvironmentSession, EnvironmentSpec, EnvironmentState, ExternalConfig,
};
use metapolicy_common::{Error, Result};

use self::connection::Connection;
use self::messages::{action_to_message, spec_from_message, state_from_message};
use self::process::ServerProcess;
use crate::environment_v1 as pb;

/// The version of `environment.proto` this client speaks (the hello says it).
pub const PROTOCOL_VERSION: u32 = 1;

/// The line a server prints on stdout once it listens, followed by `host:port`.
pub const READY_PREFIX: &str = "metapolicy-env listening on ";
/// Where a started server is told to listen (any free loopback port).
pub const LISTEN_VARIABLE: &str = "METAPOLICY_ENV_LISTEN";
/// The pid of the process that started the server: it stops when that one is gone.
pub const PARENT_VARIABLE: &str = "METAPOLICY_ENV_PARENT";

/// Largest message either side sends (a large image observation fits).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// Makes this the client external domains open their sessions with.
pub fn install() {
    static CLIENT: GrpcEnvironments = GrpcEnvironments;
    metapolicy_common::domains::external::install_client(&CLIENT);
}

/// The protocol's client.
struct GrpcEnvironments;

impl EnvironmentClient for GrpcEnvironments {
    fn open(&self, config: &ExternalConfig) -> Result<Box<dyn EnvironmentSession>> {
        let timeout = config.timeout();
        let (process, address) = if config.command.is_empty() {
            let address = config.address.clone().unwrap_or_default();
            (None, address)
        } else {
            let (process, address) = ServerProcess::start(&config.command, timeout)?;
            (Some(process), address)
        };
        let mut session = GrpcSession {
            connection: Connection::open(&address, timeout),
            spec: None,
            timeout,
            process,
            address,
        };
        let reply = session.call(pb::environment_request::Body::Hello(pb::Hello {
            protocol_version: PROTOCOL_VERSION,
        }))?;
        let spec = match reply {
            pb::environment_reply::Body::Spec(spec) => {
                spec_from_message(&spec).map_err(|m| protocol_error(&session.address, m))?
            }
            other => {
                return Err(protocol_error(
                    &session.address,
                    format!("answered hello with {}, not a spec", body_name(&other)),
                ));
            }
        };
        session.spec = Some(spec);
        Ok(Box::new(session))
    }
}

/// One session: its stream, and the server process when this session started it.
struct GrpcSession {
    connection: Connection,
    spec: Option<EnvironmentSpec>,
    timeout: Duration,
    /// Dropped after the connection (field order), which kills it.
    process: Option<ServerProcess>,
    address: String,
}

impl GrpcSession {
    fn call(&mut self, body: pb::environment_request::Body) -> Result<pb::environment_reply::Body> {
        let what = request_name(&body);
        // Named only on an error: this is every step's path.
        let lost = |session: &Self, message: String| Error::Environment {
            message: format!("{}: {message}", session.server()),
            lost: true,
        };
        if self
            .connection
            .requests
            .send(pb::EnvironmentRequest { body: Some(body) })
            .is_err()
        {
            return Err(lost(
                self,
                format!(
                    "the session ended before the {what}: {}",
                    self.connection.why_closed()
                ),
            ));
        }
        match metapolicy_common::interrupt::recv_timeout(
            &self.connection.replies,
            self.timeout,
            "waiting for an environment server",
        )? {
            // The environment itself raised: a new server would raise again, so the
            // episode fails (not `lost`: no rerun).
            Ok(Ok(pb::EnvironmentReply {
                body: Some(pb::environment_reply::Body::Error(e)),
            })) => Err(Error::Environment {
                message: format!(
                    "{}: the {what} failed on the server: {}",
                    self.server(),
                    crate::peer_text(&e, 2000)
                ),
                lost: false,
            }),
            Ok(Ok(pb::EnvironmentReply { body: Some(reply) })) => Ok(reply),
            Ok(Ok(pb::EnvironmentReply { body: None })) => Err(protocol_error(
                &self.address,
                format!("answered the {what} with an empty message"),
            )),
            Ok(Err(e)) => Err(lost(
                self,
                format!("the session broke during the {what}: {e}"),
            )),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                // A hung server: killed (if ours), so the next session starts afresh.
                let error = lost(
                    self,
                    format!(
                        "no answer to the {what} within {:.1} s",
                        self.timeout.as_secs_f64()
                    ),
                );
                if let Some(p) = self.process.as_mut() {
                    p.kill();
                }
                Err(error)
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(lost(
                self,
                format!(
                    "the session ended during the {what}: {}",
                    self.connection.why_closed()
                ),
            )),
        }
    }

    fn server(&self) -> String {
        match &self.process {
            Some(p) => format!("server {} (pid {})", self.address, p.child.id()),
            None => format!("server {}", self.address),
        }
    }

    fn observation(&mut self, body: pb::environment_request::Body) -> Result<EnvironmentState> {
        let what = request_name(&body);
        match self.call(body)? {
            pb::environment_reply::Body::Observation(o) => {
                let spec = self
                    .spec
                    .as_ref()
                    .expect("a session has its spec from hello");
                state_from_message(spec, o).map_err(|m| protocol_error(&self.address, m))
            }
            other => Err(protocol_error(
                &self.address,
                format!(
                    "answered the {what} with {}, not an observation",
                    body_name(&other)
                ),
            )),
        }
    }
}

impl EnvironmentSession for GrpcSession {
    fn spec(&self) -> &EnvironmentSpec {
        self.spec
            .as_ref()
            .expect("a session has its spec from hello")
    }

    fn reset(&mut self, seed: u64) -> Result<EnvironmentState> {
        let state = self.observation(pb::environment_request::Body::Reset(pb::Reset { seed }))?;
        // An episode that ends at its reset has no step to act on (it once read as
        // "action 18446744073709551615 is out of range").
        if state.terminated || state.truncated {
            return Err(protocol_error(
                &self.address,
                format!(
                    "answered the reset with an observation that ends the episode \
                     (terminated: {}, truncated: {}); a reset starts one",
                    state.terminated, state.truncated
                ),
            ));
        }
        Ok(state)
    }

    fn step(&mut self, action: &Action) -> Result<EnvironmentState> {
        self.observation(pb::environment_request::Body::Step(pb::Step {
            action: Some(action_to_message(action)),
        }))
    }
}

fn protocol_error(address: &str, message: String) -> Error {
    Error::Environment {
        message: format!("server {address}: {message}"),
        lost: false,
    }
}

fn request_name(body: &pb::environment_request::Body) -> &'static str {
    match body {
        pb::environment_request::Body::Hello(_) => "hello",
        pb::environment_request::Body::Reset(_) => "reset",
        pb::environment_request::Body::Step(_) => "step",
    }
}

fn body_name(body: &pb::environment_reply::Body) -> &'static str {
    match body {
        pb::environment_reply::Body::Spec(_) => "a spec",
        pb::environment_reply::Body::Observation(_) => "an observation",
        pb::environment_reply::Body::Error(_) => "an error",
    }
}
