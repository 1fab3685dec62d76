//! `external`: a domain that lives in another process, stepped over the environment
//! protocol (`proto/environment.proto`): a Gymnasium environment served by
//! `python/metapolicy_env`, or anything else that speaks it.
//!
//! The config names the server: `command = [...]` (each domain instance, one per
//! rollout thread, starts its own process, as Gymnasium's `SubprocVecEnv` does, and
//! starts it again when it dies) or `address = "host:port"` (a server already
//! running, one session per thread). The spec the server gives (observation bounds,
//! action space, its basis policies, the horizon) is the domain's, and every
//! observation it sends is held to it before a policy sees it.
//!
//! This crate knows nothing of gRPC: the binaries install the protocol's client
//! ([`install_client`], from `metapolicy-proto`) before they build a domain.

use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::{Action, ActionSpace, Domain, MAX_REWARD, ObservationBounds, StepOutcome, ValueRanges};
use crate::{Error, Result};

/// `[domain] kind = "external"`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExternalConfig {
    /// The server's command line (program and arguments), started once per rollout
    /// thread. Words beginning with `./` or `../` are paths beside the config file
    /// (made absolute when it is loaded); a bare program name is looked up on the
    /// PATH. Only the learner's own local workers run it: see `environment`.
    pub command: Vec<String>,
    /// The address (`host:port`) of a server already running.
    pub address: Option<String>,
    /// Longest wait for the server to start, say hello or answer a reset or step; a
    /// server that takes longer is taken for hung (and, if it was started, killed).
    pub timeout_seconds: f64,
    /// Steps after which an episode is truncated (at most the server's horizon;
    /// absent: the server's).
    pub horizon: Option<i64>,
    /// The environment's name for remote workers. A worker never runs the `command`
    /// or reaches the `address` a learner sends: its operator names the server for
    /// each environment it will run (`worker --environment NAME=COMMAND` or
    /// `--environment-address NAME=HOST:PORT`).
    pub environment: Option<String>,
}

/// Why `name` cannot name an environment (learner and worker hold it to one rule):
/// 1 to 64 letters, digits, `-`, `_` or `.`.
pub fn check_environment_name(name: &str) -> std::result::Result<(), &'static str> {
    if name.is_empty() || name.len() > 64 {
        Err("must be 1 to 64 characters")
    } else if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        Err("may hold only letters, digits, '-', '_' and '.'")
    } else {
        Ok(())
    }
}

/// The default for `timeout_seconds`: a Python server importing its simulator takes
/// a few seconds to start.
const DEFAULT_TIMEOUT_SECONDS: f64 = 60.0;

impl ExternalConfig {
    pub fn validate(&self, key: &str) -> Result<()> {
        match (self.command.is_empty(), &self.address) {
            (true, None) => Err(Error::invalid(
                key,
                "an external domain needs `command = [...]` (a server to start) or \
                 `address = \"host:port\"` (a server already running)",
            )),
            (false, Some(_)) => Err(Error::invalid(key, "give `command` or `address`, not both")),
            (true, Some(a)) if a.contains("://") => Err(Error::invalid(
                format!("{key}.address"),
                format!("must be host:port, without a scheme such as http://, got {a:?}"),
            )),
            (true, Some(a))
                if a.rsplit_once(':').is_none_or(|(host, port)| {
                    host.trim().is_empty() || port.parse::<u16>().is_err()
                }) =>
            {
                Err(Error::invalid(
                    format!("{key}.address"),
                    format!("must be host:port with a port number, got {a:?}"),
                ))
            }
            (false, None) if self.command[0].trim().is_empty() => Err(Error::invalid(
                format!("{key}.command"),
                "the program (its first element) is empty",
            )),
            _ => Ok(()),
        }?;
        if self.timeout_seconds != 0.0 {
            super::check::within(key, "timeout_seconds", self.timeout_seconds, 0.1, 86_400.0)?;
        }
        if let Some(h) = self.horizon {
            super::check::horizon(key, h)?;
        }
        if let Some(name) = &self.environment {
            check_environment_name(name).map_err(|why| {
                Error::invalid(format!("{key}.environment"), format!("{name:?} {why}"))
            })?;
        }
        Ok(())
    }

    /// How long to wait for the server.
    pub fn timeout(&self) -> Duration {
        let s = if self.timeout_seconds == 0.0 {
            DEFAULT_TIMEOUT_SECONDS
        } else {
            self.timeout_seconds
        };
        Duration::from_secs_f64(s)
    }

    /// Connects (starting the server if the config says to) and reads its spec;
    /// the session ends there, so a domain that is only a template for its clones
    /// (one per rollout thread) holds no server: each opens its own at its first
    /// reset.
    pub fn build(&self) -> Result<ExternalDomain> {
        self.validate("domain")?;
        let spec = client()?.open(self)?.spec().clone();
        let horizon = match self.horizon {
            Some(h) if h as usize > spec.horizon => {
                return Err(Error::invalid(
                    "domain.horizon",
                    format!(
                        "{h} steps is beyond the server's horizon of {} steps",
                        spec.horizon
                    ),
                ));
            }
            Some(h) => h as usize,
            None => spec.horizon,
        };
        Ok(ExternalDomain::unopened(
            Arc::new(self.clone()),
            Arc::new(spec),
            horizon,
        ))
    }
}

/// What the server says the environment is (checked by the client before it gets
/// here: bounds ordered, lengths matching, the action space non-empty).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentSpec {
    pub name: String,
    /// Observation bounds, flattened; where the server's space is unbounded, the
    /// largest observation the learner's statistics take (`MAX_OBSERVATION`).
    pub observation_low: Vec<f64>,
    pub observation_high: Vec<f64>,
    pub action: ActionSpace,
    /// A continuous action space's box (empty for a discrete one).
    pub action_low: Vec<f64>,
    pub action_high: Vec<f64>,
    /// The server's basis policies, in the order of every observation's
    /// `basis_actions`.
    pub basis_policies: Vec<String>,
    pub horizon: usize,
    /// The largest |reward| of one step; `None` when the server does not say.
    pub reward_bound: Option<f64>,
    /// The names of the measures every observation carries.
    pub measures: Vec<String>,
}

impl EnvironmentSpec {
    /// Whether `action` lies in the action space (a continuous one within its box).
    pub fn admits(&self, action: &Action) -> std::result::Result<(), String> {
        self.action.check(action).map_err(|e| e.to_string())?;
        if let Action::Continuous(u) = action {
            for (i, ((x, lo), hi)) in u
                .iter()
                .zip(&self.action_low)
                .zip(&self.action_high)
                .enumerate()
            {
                if x < lo || x > hi {
                    return Err(format!("component {i} = {x} is outside [{lo}, {hi}]"));
                }
            }
        }
        Ok(())
    }
}

/// The environment after a reset or a step, as the server sent it (checked against
/// the spec by the client).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnvironmentState {
    pub observation: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub success: bool,
    /// What each of the spec's basis policies would do now (empty after the end).
    pub basis_actions: Vec<Action>,
    pub measures: Vec<f64>,
    /// (x, y), when the server says where the agent is.
    pub position: Option<[f64; 2]>,
}

/// One session with a server: one environment instance.
pub trait EnvironmentSession: Send {
    /// The spec the server answered the session's hello with.
    fn spec(&self) -> &EnvironmentSpec;
    fn reset(&mut self, seed: u64) -> Result<EnvironmentState>;
    fn step(&mut self, action: &Action) -> Result<EnvironmentState>;
}

/// Opens sessions: the protocol's client, installed by the binaries.
pub trait EnvironmentClient: Send + Sync {
    /// A new session with the server `config` names (starting it if need be).
    fn open(&self, config: &ExternalConfig) -> Result<Box<dyn EnvironmentSession>>;
}

static CLIENT: OnceLock<&'static dyn EnvironmentClient> = OnceLock::new();

/// Installs the client that external domains open their sessions with (once per
/// process; later calls are ignored).
pub fn install_client(client: &'static dyn EnvironmentClient) {
    let _ = CLIENT.set(client);
}

fn client() -> Result<&'static dyn EnvironmentClient> {
    CLIENT.get().copied().ok_or_else(|| Error::Environment {
        message: "no environment client is installed in this program (a program that \
                  builds external domains calls metapolicy_proto::environment::install() first)"
            .into(),
        lost: false,
    })
}

/// A domain served by another process.
pub struct ExternalDomain {
    config: Arc<ExternalConfig>,
    spec: Arc<EnvironmentSpec>,
    horizon: usize,
    /// Opened on the first reset of a clone; dropped when it fails, and opened again
    /// (a new process, for `command`) at the next reset. (In a mutex only to make
    /// the domain `Sync`; reached through `&mut self`, it is never locked.)
    session: Option<Mutex<Box<dyn EnvironmentSession>>>,
    now: Option<EnvironmentState>,
    elapsed: usize,
    ended: bool,
    /// Why the last reset failed: its episode fails at its first step (a reset
    /// cannot fail in the [`Domain`] interface).
    broken: Option<Error>,
}

impl ExternalDomain {
    /// A domain with no session yet: it opens its own at its first reset.
    fn unopened(config: Arc<ExternalConfig>, spec: Arc<EnvironmentSpec>, horizon: usize) -> Self {
        ExternalDomain {
            config,
            spec,
            horizon,
            session: None,
            now: None,
            elapsed: 0,
            ended: true,
            broken: None,
        }
    }

    pub fn spec(&self) -> &EnvironmentSpec {
        &self.spec
    }

    fn session(&mut self) -> Result<&mut dyn EnvironmentSession> {
        if self.session.is_none() {
            let session = client()?.open(&self.config)?;
            if session.spec() != self.spec.as_ref() {
                return Err(Error::Environment {
                    message: format!(
                        "the server's spec changed since the run began (now {:?})",
                        session.spec()
                    ),
                    lost: false,
                });
            }
            self.session = Some(Mutex::new(session));
        }
        let session = self.session.as_mut().expect("opened above");
        Ok(session
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .as_mut())
    }

    fn try_reset(&mut self, seed: u64) -> Result<EnvironmentState> {
        let result = self.session()?.reset(seed);
        if result.is_err() {
            self.session = None;
        }
        result
    }
}

impl Domain for ExternalDomain {
    fn name(&self) -> &'static str {
        "external"
    }

    fn obs_dim(&self) -> usize {
        self.spec.observation_low.len()
    }

    fn action_space(&self) -> &ActionSpace {
        &self.spec.action
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn observation_bounds(&self) -> ObservationBounds {
        ObservationBounds {
            low: self.spec.observation_low.clone(),
            high: self.spec.observation_high.clone(),
            angular: vec![false; self.obs_dim()],
        }
    }

    fn value_ranges(&self) -> ValueRanges {
        let bounds = self.observation_bounds();
        ValueRanges {
            observation_low: bounds.low,
            observation_high: bounds.high,
            reward: self.spec.reward_bound.unwrap_or(MAX_REWARD),
        }
    }

    fn reset(&mut self, seed: u64) -> &[f64] {
        self.elapsed = 0;
        self.ended = false;
        match self.try_reset(seed) {
            Ok(state) => {
                self.broken = None;
                self.now = Some(state);
            }
            Err(e) => {
                self.broken = Some(e);
                self.now = Some(EnvironmentState {
                    observation: vec![0.0; self.obs_dim()],
                    ..Default::default()
                });
            }
        }
        self.observation()
    }

    fn reset_anywhere(&mut self, seed: u64) -> &[f64] {
        // The protocol has no exploring starts: the server's own reset.
        self.reset(seed)
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        if let Some(e) = self.broken.take() {
            self.ended = true;
            return Err(e);
        }
        if self.ended {
            return Err(super::domain_error(
                "external",
                "step after the end of an episode",
            ));
        }
        self.spec
            .admits(action)
            .map_err(|m| super::domain_error("external", format!("invalid action: {m}")))?;
        let result = self
            .session
            .as_mut()
            .ok_or_else(|| super::domain_error("external", "step before reset"))?
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .step(action);
        let state = match result {
            Ok(state) => state,
            Err(e) => {
                self.session = None;
                self.ended = true;
                return Err(e);
            }
        };
        self.elapsed += 1;
        let truncated = state.truncated || (!state.terminated && self.elapsed >= self.horizon);
        let outcome = StepOutcome {
            reward: state.reward,
            terminated: state.terminated,
            truncated,
        };
        self.ended = outcome.done();
        self.now = Some(state);
        Ok(outcome)
    }

    fn observation(&self) -> &[f64] {
        self.now.as_ref().map_or(&[], |s| &s.observation)
    }

    fn state(&self) -> &[f64] {
        match self.now.as_ref().and_then(|s| s.position.as_ref()) {
            Some(p) => p,
            None => &[0.0, 0.0],
        }
    }

    fn elapsed(&self) -> usize {
        self.elapsed
    }

    fn succeeded(&self) -> bool {
        self.ended && self.now.as_ref().is_some_and(|s| s.success)
    }

    fn region(&self) -> usize {
        0
    }

    fn region_count(&self) -> usize {
        1
    }

    fn offered_actions(&self) -> &[Action] {
        match &self.now {
            Some(s) if !self.ended => &s.basis_actions,
            _ => &[],
        }
    }

    fn offered_policies(&self) -> &[String] {
        &self.spec.basis_policies
    }

    fn measure_names(&self) -> &[String] {
        &self.spec.measures
    }

    fn measures(&self) -> &[f64] {
        self.now.as_ref().map_or(&[], |s| &s.measures)
    }

    fn box_clone(&self) -> Box<dyn Domain> {
        // A clone opens its own session at its first reset (one per thread).
        Box::new(ExternalDomain::unopened(
            self.config.clone(),
            self.spec.clone(),
            self.horizon,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::ExternalConfig;

    /// A URL where an address goes is named (it once failed later with "dns error").
    #[test]
    fn an_address_is_host_and_port() {
        let at = |a: &str| ExternalConfig {
            address: Some(a.into()),
            ..Default::default()
        };
        let e = at("http://127.0.0.1:1")
            .validate("domain")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("domain.address") && e.contains("without a scheme"),
            "{e}"
        );
        for bad in ["127.0.0.1", "host:", ":80", "host:http"] {
            let e = at(bad).validate("domain").unwrap_err().to_string();
            assert!(e.contains("host:port"), "{bad}: {e}");
        }
        at("127.0.0.1:7000").validate("domain").unwrap();
        at("[::1]:7000").validate("domain").unwrap();
    }
}
