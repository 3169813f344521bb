//! The `mneme` command-line tool.

use clap::{Parser, Subcommand};

mod cmd;

/// Model-based control that remembers.
#[derive(Parser)]
#[command(name = "mneme", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train the probabilistic network on a transitions CSV (`x1..xD,y1..yp`).
    Train(cmd::train::TrainArgs),
    /// Evaluate a trained model on a labelled CSV: NLL, RMSE, coverage (original units).
    Eval(cmd::eval::EvalArgs),
    /// Run a benchmark suite.
    Bench(cmd::BenchArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match &cli.command {
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Bench(a) => cmd::bench(a),
    }
}
