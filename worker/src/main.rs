//! `worker`: runs rollouts for a learner, and `worker simulate` for scripting a domain.
//!
//! `worker simulate --domain FILE.toml [--seed S] [--actions 0,4,8]` resets the
//! config's domain with seed S, applies the actions (from `--actions`, else one per
//! line of standard input) and prints one JSON object per step.

mod simulate;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "worker", version, about = "metapolicy rollout worker")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate {
            domain,
            seed,
            actions,
        } => simulate::run(&domain, seed, actions.as_deref()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
