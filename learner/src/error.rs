//! The learner's errors: each variant says what failed and keeps its cause as the
//! `source`, so `main` prints the whole chain ("experiment hybrid-4 seed 2: reading
//! .../summary.json: No such file or directory").

use std::path::PathBuf;

/// An error of the learner library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config, a policy file or a domain of the simulation core.
    #[error(transparent)]
    Core(#[from] metapolicy_common::Error),
    /// A file or socket operation; `context` says which and on what.
    #[error("{context}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    /// A JSON or TOML document that does not parse as what it should be.
    #[error("{context}")]
    Parse {
        context: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file the learner reads back (progress.csv, a checkpoint, a summary) that is
    /// not what the run wrote.
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    /// A value the learner checks itself (a suite, a command-line option).
    #[error("{what}: {message}")]
    Invalid { what: String, message: String },
    /// The rollouts cannot produce a batch (e.g. no worker can simulate an episode).
    #[error("rollouts failed")]
    Rollouts(#[from] crate::scheduler::BatchFailed),
    /// `train-basis` on a domain that has no basis-policy recipe.
    #[error(
        "train-basis has no basis-policy recipe for `{kind}` (it is RLPy's room for cross-checks); use car-sd, car-barrier or hybrid"
    )]
    NoBasisRecipe { kind: &'static str },
    /// The rollout service could not start.
    #[error("serving workers on {addr}")]
    Serve {
        addr: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A signal arrived before enough workers connected: nothing ran, nothing to save.
    #[error("stopped by a signal while waiting for workers")]
    StoppedWhileWaiting,
    /// A stop was requested before `what` was done (a report's remaining runs).
    #[error("stopped by a signal before {what}")]
    Stopped { what: String },
    /// What was being done when `source` failed.
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: Box<Error>,
    },
}

/// Result alias of the learner library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io {
            context: context.into(),
            source,
        }
    }

    pub fn parse(
        context: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        Error::Parse {
            context: context.into(),
            source: Box::new(source),
        }
    }

    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            message: message.into(),
        }
    }

    /// Whether this is (or wraps) a requested stop before anything of a run was
    /// left half-done: waiting for workers, or making basis policies.
    pub fn is_requested_stop(&self) -> bool {
        match self {
            Error::StoppedWhileWaiting | Error::Stopped { .. } => true,
            Error::Core(metapolicy_common::Error::Interrupted { .. }) => true,
            Error::Context { source, .. } => source.is_requested_stop(),
            _ => false,
        }
    }
}

/// Adds what was being done to an error.
pub trait Context<T> {
    fn context(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: Into<Error>> Context<T> for std::result::Result<T, E> {
    fn context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: what(),
            source: Box::new(e.into()),
        })
    }
}
