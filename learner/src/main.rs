//! `learner`: trains the basis policies and meta-policies of an experiment.
//!
//! `learner train-basis --config FILE --out DIR` trains an experiment's basis policies
//! and writes their policy files and a summary of how well each does.

use learner::train_basis;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "learner",
    version,
    about = "Learns meta-policies that compose basis policies"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train the basis policies of an experiment; writes policy files and summary.json.
    TrainBasis {
        /// The experiment config (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Directory for the policy files and the summary.
        #[arg(long)]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::TrainBasis { config, out } => train_basis::run(&config, &out),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn init_tracing() {
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}
