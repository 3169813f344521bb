//! The `mneme` command-line tool.

/// `println!` that returns the write's error instead of panicking, so that output into a
/// closed pipe (`mneme ... | head`) ends the command quietly (see `main`).
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)
    }};
}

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
    /// Gather run folders into one row of the multi-seed table (Markdown or JSON).
    Table(cmd::table::TableArgs),
    /// Run the experiment for many seeds, one run folder each; resumable.
    Sweep(cmd::sweep::SweepArgs),
    /// Run several agents on the identical episodes of many seeds and tabulate them; resumable.
    Compare(cmd::compare::CompareArgs),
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
        Command::Table(args) => cmd::table::run(args),
        Command::Sweep(args) => cmd::sweep::run(args),
        Command::Compare(args) => cmd::compare::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader went away (`| head`): what it read was complete; nothing to report.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", describe(&e));
            ExitCode::FAILURE
        }
    }
}

/// Whether `e` comes from writing into a closed pipe.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The error and its causes joined by ": ", each cause once: a message that already quotes its
/// cause (mneme's I/O errors do) does not repeat it.
fn describe(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::describe;

    /// A missing file is named once with its cause, not "(os error 2): ... (os error 2)".
    #[test]
    fn causes_are_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory");
        let e = anyhow::Error::new(mneme::Error::io("runs/x/summary.json", io))
            .context("loading the run");
        let text = describe(&e);
        assert_eq!(
            text.matches("No such file or directory").count(),
            1,
            "{text}"
        );
        assert!(text.starts_with("loading the run: ") && text.contains("runs/x/summary.json"));
    }
}
