//! One module per subcommand.

pub mod bench_agent;
pub mod bench_blr;
pub mod bench_control;
pub mod bench_memory;
pub mod bench_network;
pub mod calibrate;
pub mod compare;
pub mod env;
pub mod eval;
pub mod memory;
pub mod report;
pub mod rollout;
pub mod run;
pub mod sweep;
pub mod table;
pub mod train;

use clap::{Args, ValueEnum};
use serde::Serialize;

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
    /// The whole control step of the arm's agent (memory and planning) with 4-64 blocks.
    Agent,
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

/// Which kernels a benchmark ran: the [`mneme::simd`] level the hot loops were dispatched to,
/// and whether the binary itself was built with AVX2 and FMA (this repository's builds are; a
/// crate depending on mneme gets plain x86-64 unless it asks). Part of every suite's JSON.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Kernels {
    /// `avx512`, `avx2` or `baseline` (see `mneme::simd::Level`).
    pub level: &'static str,
    /// Whether the build's own target has AVX2 and FMA (`-C target-cpu=x86-64-v3` or higher).
    pub built_with_avx2_fma: bool,
}

impl Kernels {
    /// The kernels of this process.
    pub fn current() -> Self {
        Self {
            level: mneme::simd::level().name(),
            built_with_avx2_fma: cfg!(all(target_feature = "avx2", target_feature = "fma")),
        }
    }
}

/// Runs `mneme bench`.
pub fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    if !args.json {
        let k = Kernels::current();
        outln!(
            "kernels: {} (run-time dispatch; MNEME_KERNEL=avx512|avx2|baseline caps it), binary built {} AVX2+FMA",
            k.level,
            if k.built_with_avx2_fma {
                "with"
            } else {
                "without"
            }
        )?;
    }
    match args.suite {
        Suite::Control => bench_control::run(&args.control, args.json),
        Suite::Network => bench_network::run(args.json),
        Suite::Blr => bench_blr::run(args.json),
        Suite::Memory => bench_memory::run(args.json),
        Suite::Agent => bench_agent::run(args.json),
    }
}
