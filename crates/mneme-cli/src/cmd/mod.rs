//! One module per subcommand.

pub mod bench_blr;
pub mod bench_control;
pub mod bench_memory;
pub mod bench_network;
pub mod calibrate;
pub mod env;
pub mod eval;
pub mod memory;
pub mod report;
pub mod rollout;
pub mod run;
pub mod train;

use clap::{Args, ValueEnum};

/// Which benchmark suite `mneme bench` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Suite {
    /// Control: MPC step latency over the world model, rollout rate vs GEMM, oracle success.
    Control,
    /// The probabilistic network: training time and batched inference rate vs GEMM peak.
    Network,
    /// The Bayesian last layer: posterior build, window log-likelihood, batched sampling step.
    Blr,
    /// The memory: per-step selection cost and the end-of-episode chi^2 test.
    Memory,
}

/// `mneme bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Suite to run.
    #[arg(long, value_enum, default_value = "control")]
    pub suite: Suite,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Flags of the control suite.
    #[command(flatten)]
    pub control: bench_control::ControlArgs,
}

/// Runs `mneme bench`.
pub fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    match args.suite {
        Suite::Control => bench_control::run(&args.control, args.json),
        Suite::Network => bench_network::run(args.json),
        Suite::Blr => bench_blr::run(args.json),
        Suite::Memory => bench_memory::run(args.json),
    }
}
