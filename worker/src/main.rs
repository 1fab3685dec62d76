//! `worker`: runs rollouts for a learner, and `worker simulate` for scripting a domain.
//!
//! `worker --connect URL [--threads N] [--name NAME] [--token T] [--ca-cert PEM]
//! [--environment NAME=COMMAND] [--insecure]` works for a learner (see `connect`). `worker simulate --domain FILE.toml [--seed S] [--actions 0,4,8]` resets the
//! config's domain with seed S, applies the actions (from `--actions`, else one per
//! line of standard input) and prints one JSON object per step. `worker health
//! --connect URL` exits 0 when the learner's rollout service is SERVING.

mod connect;
mod endpoint;
mod environments;
mod health;
mod rollouts;
mod simulate;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "worker",
    version = metapolicy_proto::VERSION,
    about = "metapolicy rollout worker"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The learner to work for, e.g. http://127.0.0.1:50051.
    #[arg(long)]
    connect: Option<String>,
    /// Episodes simulated at once.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// The learner's shared token. Prefer the METAPOLICY_TOKEN environment variable,
    /// or METAPOLICY_TOKEN_FILE naming a file that holds it (the default): a
    /// command-line argument is visible to every user in `ps`.
    #[arg(long)]
    token: Option<String>,
    /// A name for the learner's logs (default: the host name).
    #[arg(long)]
    name: Option<String>,
    /// Touch this file at every heartbeat while connected to a learner (for health
    /// checks: a stale file means no learner).
    #[arg(long)]
    status_file: Option<PathBuf>,
    /// For an https:// learner: trust this CA certificate (PEM) instead of the
    /// public roots.
    #[arg(long)]
    ca_cert: Option<PathBuf>,
    /// For a learner that asks for client certificates: this worker's (PEM).
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Check the learner's certificate against this name instead of the URL's host.
    #[arg(long)]
    tls_domain: Option<String>,
    /// Exit 0 when the learner's run is finished, instead of waiting for the next.
    #[arg(long)]
    once: bool,
    /// Allow the external environment NAME (a learner config's `domain.environment`)
    /// and start COMMAND, once per thread, as its server: words split on whitespace,
    /// or a JSON array of strings. A worker never runs a command a learner sends.
    #[arg(long = "environment", value_name = "NAME=COMMAND")]
    environments: Vec<String>,
    /// Allow the external environment NAME, served at HOST:PORT.
    #[arg(long = "environment-address", value_name = "NAME=HOST:PORT")]
    environment_addresses: Vec<String>,
    /// Send the token over plaintext (http://) to a learner beyond this machine's
    /// loopback: only on a private network you trust (anyone on the path reads it).
    #[arg(long)]
    insecure: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Ask a learner's grpc.health.v1 service whether it is serving workers (exit 0)
    /// or not (exit 1): for container health checks.
    Health {
        /// The learner, e.g. http://127.0.0.1:50051.
        #[arg(long)]
        connect: String,
        /// For an https:// learner: trust this CA certificate (PEM).
        #[arg(long)]
        ca_cert: Option<PathBuf>,
        /// Check the learner's certificate against this name instead of the URL's.
        #[arg(long)]
        tls_domain: Option<String>,
    },
    /// Step a domain by hand: prints state, observation, reward and flags per step.
    Simulate {
        /// A config file with a [domain] section (any experiment config works).
        #[arg(long)]
        domain: PathBuf,
        /// The episode seed (start jitter, process and sensing noise).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Actions, comma-separated for discrete domains ("0,4,8"); for continuous
        /// domains actions are separated by ';' and components by ',' ("0.1,0;0,0.2").
        /// Without it, actions are read from standard input, one per line.
        #[arg(long, allow_hyphen_values = true)]
        actions: Option<String>,
    },
}

fn main() -> ExitCode {
    metapolicy_common::allocator::keep_large_blocks_on_heap();
    metapolicy_proto::environment::install();
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colours only on a terminal: logs in files and containers stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let result = match (cli.command, cli.connect) {
        (
            Some(Command::Simulate {
                domain,
                seed,
                actions,
            }),
            _,
        ) => simulate::run(&domain, seed, actions.as_deref()),
        (
            Some(Command::Health {
                connect,
                ca_cert,
                tls_domain,
            }),
            _,
        ) => health::run(
            &connect,
            &connect::ClientTls {
                ca_cert,
                identity: None,
                domain: tls_domain,
            },
        ),
        (None, Some(url)) => {
            let token = match cli.token {
                Some(t) => Ok(Some(t)),
                None => metapolicy_proto::token::token_from_env().map_err(anyhow::Error::msg),
            };
            let environments = environments::AllowedEnvironments::from_flags(
                &cli.environments,
                &cli.environment_addresses,
            );
            token.and_then(|token| {
                connect::run(&connect::ConnectOptions {
                    environments: environments?,
                    insecure: cli.insecure,
                    url,
                    threads: cli.threads.clamp(1, 64),
                    name: cli.name.unwrap_or_else(host_name),
                    status_file: cli.status_file,
                    token: token.filter(|t| !t.is_empty()),
                    tls: connect::ClientTls {
                        ca_cert: cli.ca_cert,
                        identity: cli.tls_cert.zip(cli.tls_key),
                        domain: cli.tls_domain,
                    },
                    once: cli.once,
                })
            })
        }
        (None, None) => Err(anyhow::anyhow!(
            "nothing to do: give --connect URL or a subcommand (see --help)"
        )),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The machine's (or container's) name, for the learner's logs.
fn host_name() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/etc/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".to_string())
}
