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
//!   before the domain sees it: errors name the field.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use metapolicy_common::domains::external::{
    EnvironmentClient, EnvironmentSession, EnvironmentSpec, EnvironmentState, ExternalConfig,
};
use metapolicy_common::domains::{Action, ActionSpace};
use metapolicy_common::{Error, Result};
use tokio::sync::{mpsc as async_mpsc, oneshot};
use tokio_stream::wrappers::UnboundedReceiverStream;

use crate::environment_v1 as pb;
use crate::environment_v1::environment_client::EnvironmentClient as GrpcClient;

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
        let what = match &body {
            pb::environment_request::Body::Hello(_) => "hello",
            pb::environment_request::Body::Reset(_) => "reset",
            pb::environment_request::Body::Step(_) => "step",
        };
        let server = self.server();
        let lost = |message: String| Error::Environment {
            message: format!("{server}: {message}"),
            lost: true,
        };
        if self
            .connection
            .requests
            .send(pb::EnvironmentRequest { body: Some(body) })
            .is_err()
        {
            return Err(lost(format!(
                "the session ended before the {what}: {}",
                self.connection.why_closed()
            )));
        }
        match self.connection.replies.recv_timeout(self.timeout) {
            Ok(Ok(pb::EnvironmentReply {
                body: Some(pb::environment_reply::Body::Error(e)),
            })) => Err(lost(format!("the {what} failed on the server: {e}"))),
            Ok(Ok(pb::EnvironmentReply { body: Some(reply) })) => Ok(reply),
            Ok(Ok(pb::EnvironmentReply { body: None })) => Err(protocol_error(
                &self.address,
                format!("answered the {what} with an empty message"),
            )),
            Ok(Err(e)) => Err(lost(format!("the session broke during the {what}: {e}"))),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                // A hung server: killed (if ours), so the next session starts afresh.
                if let Some(p) = self.process.as_mut() {
                    p.kill();
                }
                Err(lost(format!(
                    "no answer to the {what} within {:.1} s",
                    self.timeout.as_secs_f64()
                )))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(lost(format!(
                "the session ended during the {what}: {}",
                self.connection.why_closed()
            ))),
        }
    }

    fn server(&self) -> String {
        match &self.process {
            Some(p) => format!("server {} (pid {})", self.address, p.child.id()),
            None => format!("server {}", self.address),
        }
    }

    fn observation(&mut self, body: pb::environment_request::Body) -> Result<EnvironmentState> {
        let what = match &body {
            pb::environment_request::Body::Reset(_) => "reset",
            _ => "step",
        };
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
        self.observation(pb::environment_request::Body::Reset(pb::Reset { seed }))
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

fn body_name(body: &pb::environment_reply::Body) -> &'static str {
    match body {
        pb::environment_reply::Body::Spec(_) => "a spec",
        pb::environment_reply::Body::Observation(_) => "an observation",
        pb::environment_reply::Body::Error(_) => "an error",
    }
}

/// A session's gRPC stream, driven by a thread of its own.
struct Connection {
    requests: async_mpsc::UnboundedSender<pb::EnvironmentRequest>,
    replies: mpsc::Receiver<std::result::Result<pb::EnvironmentReply, String>>,
    /// Ends the stream's thread when the session is dropped (even if the server hangs).
    _cancel: oneshot::Sender<()>,
}

impl Connection {
    fn open(address: &str, timeout: Duration) -> Connection {
        let (requests, outbound) = async_mpsc::unbounded_channel();
        let (reply_tx, replies) = mpsc::channel();
        let (cancel, cancelled) = oneshot::channel();
        let url = format!("http://{address}");
        let thread = std::thread::Builder::new().name("environment-session".into());
        let spawned = thread.spawn(move || {
            let runtime = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(r) => r,
                Err(e) => {
                    let _ = reply_tx.send(Err(format!("no runtime for the session: {e}")));
                    return;
                }
            };
            runtime.block_on(async move {
                tokio::select! {
                    _ = cancelled => {}
                    _ = drive(url, timeout, outbound, &reply_tx) => {}
                }
            });
        });
        if let Err(e) = spawned {
            // The receiver then reports the session closed, with no reply.
            tracing::warn!(error = %e, "cannot start an environment session's thread");
        }
        Connection {
            requests,
            replies,
            _cancel: cancel,
        }
    }

    fn why_closed(&self) -> String {
        match self.replies.try_recv() {
            Ok(Err(e)) => e,
            _ => "closed".into(),
        }
    }
}

async fn drive(
    url: String,
    timeout: Duration,
    outbound: async_mpsc::UnboundedReceiver<pb::EnvironmentRequest>,
    replies: &mpsc::Sender<std::result::Result<pb::EnvironmentReply, String>>,
) {
    let endpoint = match tonic::transport::Endpoint::from_shared(url.clone()) {
        Ok(e) => e.connect_timeout(timeout).tcp_nodelay(true),
        Err(e) => {
            let _ = replies.send(Err(format!("{url} is not an address: {e}")));
            return;
        }
    };
    let channel = match endpoint.connect().await {
        Ok(c) => c,
        Err(e) => {
            let _ = replies.send(Err(format!("cannot connect: {}", error_chain(&e))));
            return;
        }
    };
    let mut client = GrpcClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut inbound = match client.session(UnboundedReceiverStream::new(outbound)).await {
        Ok(r) => r.into_inner(),
        Err(status) => {
            let _ = replies.send(Err(format!(
                "the server refused the session: {}",
                status.message()
            )));
            return;
        }
    };
    loop {
        let next = match inbound.message().await {
            Ok(Some(m)) => Ok(m),
            Ok(None) => Err("the server ended the session".to_string()),
            Err(status) => Err(format!("the stream failed: {}", status.message())),
        };
        let end = next.is_err();
        if replies.send(next).is_err() || end {
            return;
        }
    }
}

fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

/// A server this session started; killed (and reaped) when dropped.
struct ServerProcess {
    child: Child,
}

impl ServerProcess {
    /// Starts `command` and waits for its ready line: the process and its address.
    fn start(command: &[String], timeout: Duration) -> Result<(ServerProcess, String)> {
        let failed = |message: String| Error::Environment {
            message: format!("server command {command:?}: {message}"),
            lost: true,
        };
        let mut child = Command::new(&command[0])
            .args(&command[1..])
            .env(LISTEN_VARIABLE, "127.0.0.1:0")
            .env(PARENT_VARIABLE, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| failed(format!("cannot start it: {e}")))?;
        let stdout = child.stdout.take().expect("stdout is piped");
        let mut process = ServerProcess { child };
        // The ready line comes through a thread that then keeps reading, so a server
        // that prints more never blocks on a full pipe.
        let (ready_tx, ready) = mpsc::channel();
        let reader = std::thread::Builder::new().name("environment-stdout".into());
        let _ = reader.spawn(move || {
            let mut announced = false;
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                match line.strip_prefix(READY_PREFIX) {
                    Some(address) if !announced => {
                        announced = true;
                        let _ = ready_tx.send(address.trim().to_string());
                    }
                    _ => tracing::debug!(target: "environment", "{line}"),
                }
            }
        });
        match ready.recv_timeout(timeout) {
            Ok(address) => Ok((process, address)),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                process.kill();
                Err(failed(format!(
                    "printed no '{READY_PREFIX}HOST:PORT' line within {:.1} s",
                    timeout.as_secs_f64()
                )))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let status = process
                    .child
                    .wait()
                    .map_or("unknown".into(), |s| s.to_string());
                Err(failed(format!(
                    "exited ({status}) before it listened (its stderr is above)"
                )))
            }
        }
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

// ---- conversions and checks ----

pub fn action_to_message(action: &Action) -> pb::Action {
    pb::Action {
        kind: Some(match action {
            Action::Discrete(a) => pb::action::Kind::Discrete(*a as u32),
            Action::Continuous(u) => pb::action::Kind::Continuous(pb::Vector { values: u.clone() }),
        }),
    }
}

fn action_from_message(action: &pb::Action) -> std::result::Result<Action, String> {
    match &action.kind {
        Some(pb::action::Kind::Discrete(a)) => Ok(Action::Discrete(*a as usize)),
        Some(pb::action::Kind::Continuous(v)) => Ok(Action::Continuous(v.values.clone())),
        None => Err("an action with neither a discrete nor a continuous value".into()),
    }
}

fn check_bounds(field: &str, low: &[f64], high: &[f64]) -> std::result::Result<(), String> {
    if low.is_empty() {
        return Err(format!("{field} has no dimensions"));
    }
    if low.len() != high.len() {
        return Err(format!(
            "{field}.low has {} values, {field}.high {}",
            low.len(),
            high.len()
        ));
    }
    for (i, (lo, hi)) in low.iter().zip(high).enumerate() {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(format!(
                "{field} dimension {i}: [{lo}, {hi}] is not a range"
            ));
        }
    }
    Ok(())
}

/// The spec a server sent, checked.
pub fn spec_from_message(spec: &pb::Spec) -> std::result::Result<EnvironmentSpec, String> {
    if spec.protocol_version != PROTOCOL_VERSION {
        return Err(format!(
            "spec.protocol_version is {}, this worker speaks {PROTOCOL_VERSION}",
            spec.protocol_version
        ));
    }
    let observation = spec
        .observation
        .as_ref()
        .ok_or("spec.observation is missing")?;
    check_bounds("spec.observation", &observation.low, &observation.high)?;
    let (action, action_low, action_high) = match spec.action.as_ref().and_then(|a| a.kind.as_ref())
    {
        Some(pb::action_space::Kind::Discrete(n)) if *n >= 1 => {
            (ActionSpace::Discrete { n: *n as usize }, vec![], vec![])
        }
        Some(pb::action_space::Kind::Discrete(n)) => {
            return Err(format!("spec.action.discrete is {n}: at least 1 action"));
        }
        Some(pb::action_space::Kind::Continuous(b)) => {
            check_bounds("spec.action.continuous", &b.low, &b.high)?;
            if b.low.iter().chain(&b.high).any(|x| !x.is_finite()) {
                return Err("spec.action.continuous: the bounds must be finite".into());
            }
            let max_norm = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(l, h)| l.abs().max(h.abs()).powi(2))
                .sum::<f64>()
                .sqrt();
            (
                ActionSpace::Continuous {
                    dim: b.low.len(),
                    max_norm,
                },
                b.low.clone(),
                b.high.clone(),
            )
        }
        None => return Err("spec.action is missing".into()),
    };
    if spec.horizon == 0 {
        return Err("spec.horizon is 0: at least 1 step".into());
    }
    if !(spec.reward_bound.is_finite() && spec.reward_bound >= 0.0) {
        return Err(format!(
            "spec.reward_bound is {}: a finite number >= 0",
            spec.reward_bound
        ));
    }
    if let Some(i) = spec.basis_policies.iter().position(|n| n.trim().is_empty()) {
        return Err(format!("spec.basis_policies[{i}] has no name"));
    }
    Ok(EnvironmentSpec {
        name: spec.name.clone(),
        observation_low: observation.low.clone(),
        observation_high: observation.high.clone(),
        action,
        action_low,
        action_high,
        basis_policies: spec.basis_policies.clone(),
        horizon: spec.horizon as usize,
        reward_bound: (spec.reward_bound > 0.0).then_some(spec.reward_bound),
        measures: spec.measures.clone(),
    })
}

/// An observation a server sent, checked against its spec.
pub fn state_from_message(
    spec: &EnvironmentSpec,
    o: pb::Observation,
) -> std::result::Result<EnvironmentState, String> {
    let dim = spec.observation_low.len();
    if o.values.len() != dim {
        return Err(format!(
            "observation.values has {} values, the spec's observation {dim}",
            o.values.len()
        ));
    }
    for (i, x) in o.values.iter().enumerate() {
        let (lo, hi) = (spec.observation_low[i], spec.observation_high[i]);
        let slack = 1e-9 * (1.0 + lo.abs().max(hi.abs()).min(1e300));
        if !x.is_finite() || *x < lo - slack || *x > hi + slack {
            return Err(format!(
                "observation.values[{i}] = {x} is outside the spec's bounds [{lo}, {hi}]"
            ));
        }
    }
    let bound = spec
        .reward_bound
        .unwrap_or(metapolicy_common::domains::MAX_REWARD);
    if !o.reward.is_finite() || o.reward.abs() > bound {
        return Err(format!(
            "observation.reward = {} is beyond the largest reward of a step ({bound})",
            o.reward
        ));
    }
    let ended = o.terminated || o.truncated;
    if !ended && o.basis_actions.len() != spec.basis_policies.len() {
        return Err(format!(
            "observation.basis_actions has {} actions, the spec has {} basis policies",
            o.basis_actions.len(),
            spec.basis_policies.len()
        ));
    }
    let mut basis_actions = Vec::with_capacity(o.basis_actions.len());
    if !ended {
        for (i, a) in o.basis_actions.iter().enumerate() {
            let name = &spec.basis_policies[i];
            let action = action_from_message(a)
                .map_err(|m| format!("observation.basis_actions[{i}] ({name}): {m}"))?;
            spec.admits(&action)
                .map_err(|m| format!("observation.basis_actions[{i}] ({name}): {m}"))?;
            basis_actions.push(action);
        }
    }
    if o.measures.len() != spec.measures.len() {
        return Err(format!(
            "observation.measures has {} values, the spec names {}",
            o.measures.len(),
            spec.measures.len()
        ));
    }
    if let Some(i) = o.measures.iter().position(|x| !x.is_finite()) {
        return Err(format!(
            "observation.measures[{i}] ({}) = {} is not finite",
            spec.measures[i], o.measures[i]
        ));
    }
    let position = match o.position.as_slice() {
        [] => None,
        [x, y] if x.is_finite() && y.is_finite() => Some([*x, *y]),
        other => {
            return Err(format!(
                "observation.position is {other:?}: two finite numbers or none"
            ));
        }
    };
    Ok(EnvironmentState {
        observation: o.values,
        reward: o.reward,
        terminated: o.terminated,
        truncated: o.truncated,
        success: o.success,
        basis_actions,
        measures: o.measures,
        position,
    })
}
