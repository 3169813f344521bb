//! The `mneme` command-line tool.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Model-based control that remembers.
#[derive(Parser)]
#[command(name = "mneme", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's experiment: memory development on the arm with switching polarities.
    Run(cmd::run::RunArgs),
    /// Inspect the simulated arm.
    #[command(subcommand)]
    Env(cmd::env::EnvCommand),
    /// Simulate an action sequence on the arm and write the trajectory as CSV.
    Rollout(cmd::rollout::RolloutArgs),
    /// Train the world model (network + Bayesian last layer) on a transitions CSV (`x1..xD,y1..yp`).
    Train(cmd::train::TrainArgs),
    /// Evaluate a trained world model on a labelled CSV: NLL, RMSE, coverage, variance parts.
    Eval(cmd::eval::EvalArgs),
    /// Run a benchmark suite.
    Bench(cmd::BenchArgs),
    /// Calibration of a run's world models on held-out episodes: coverage, NLL, reliability.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Re-render figure.svg, figure.png and report.html from a run folder.
    Report(cmd::report::ReportArgs),
    /// Inspect a saved memory of world models.
    #[command(subcommand)]
    Memory(cmd::memory::MemoryCommand),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => cmd::run::run(args),
        Command::Env(command) => cmd::env::run(command),
        Command::Rollout(args) => cmd::rollout::run(args),
        Command::Train(args) => cmd::train::run(&args),
        Command::Eval(args) => cmd::eval::run(&args),
        Command::Bench(args) => cmd::bench(&args),
        Command::Report(args) => cmd::report::run(args),
        Command::Calibrate(args) => cmd::calibrate::run(args),
        Command::Memory(command) => cmd::memory::run(&command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
