//! One module per subcommand.

pub mod bench_network;
pub mod env;
pub mod eval;
pub mod report;
pub mod rollout;
pub mod run;
pub mod train;

use clap::{Args, ValueEnum};

/// Which benchmark suite `mneme bench` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Suite {
    /// The probabilistic network: training time and batched inference rate vs GEMM peak.
    Network,
}

/// `mneme bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Suite to run.
    #[arg(long, value_enum, default_value = "network")]
    pub suite: Suite,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `mneme bench`.
pub fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    match args.suite {
        Suite::Network => bench_network::run(args.json),
    }
}
