//! The error type of the simulation core: every variant says what was wrong and where.

use std::path::PathBuf;

/// Errors from configs, policy files, and domain or policy calls.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config file that could not be read or parsed, or that holds a bad value.
    #[error("config {path}: {message}")]
    Config { path: PathBuf, message: String },
    /// A config value out of its allowed range; `key` is the dotted TOML path.
    #[error("invalid value for `{key}`: {message}")]
    InvalidValue { key: String, message: String },
    /// A policy file that is unreadable, truncated, of another format or inconsistent.
    #[error("policy file {path}: {message}")]
    PolicyFile { path: PathBuf, message: String },
    /// A basis policy that does not fit the domain it is used with; `misfit` says how.
    #[error("basis policy `{policy}` ({kind} policy) does not fit domain `{domain}`")]
    PolicyMismatch {
        policy: String,
        kind: &'static str,
        domain: String,
        #[source]
        misfit: crate::policies::Misfit,
    },
    /// Work stopped because a stop was asked for (a signal), before it was done.
    #[error("{what} was stopped by a signal before it finished")]
    Interrupted { what: &'static str },
    /// Network parameters of the wrong length for the experiment's network.
    #[error("{got} network parameters, the experiment's network has {expected}")]
    ParameterCount { got: usize, expected: usize },
    /// An action outside the domain's action space, or a call out of order.
    #[error("domain `{domain}`: {message}")]
    Domain {
        domain: &'static str,
        message: String,
    },
    /// An external domain's server failed: it could not be started or reached, said
    /// something the protocol does not allow, or did not answer in time. `lost`: the
    /// session is gone (the process died or hung) and the next reset opens a new
    /// one, so the episode may be run again.
    #[error("environment server: {message}")]
    Environment { message: String, lost: bool },
    /// A file operation; its cause is the `source` (printed by the caller's chain).
    #[error("{context}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
}

/// Result alias for the simulation core.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A value that is not allowed, named by its config key.
    pub fn invalid(key: impl Into<String>, message: impl Into<String>) -> Self {
        Error::InvalidValue {
            key: key.into(),
            message: message.into(),
        }
    }

    pub(crate) fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io {
            context: context.into(),
            source,
        }
    }
}
