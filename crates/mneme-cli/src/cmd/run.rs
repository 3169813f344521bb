//! `mneme run`: the main job. Until the memory and planner land, it runs the arm demo: the
//! Jacobian-transpose PD baseline reaching seeded targets in every variant.

use anyhow::Result;
use clap::Args;
use mneme::env::arm::Variant;

/// Arguments of `mneme run`.
#[derive(Args)]
pub struct RunArgs {
    /// Seed of the targets and initial postures.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Targets per variant.
    #[arg(long, default_value_t = 200)]
    targets: usize,
}

/// Runs the arm demo.
pub fn run(args: RunArgs) -> Result<()> {
    eprintln!(
        "mneme run: the memory experiment is not built yet; running the arm demo \
         (Jacobian-transpose PD baseline, 1 s episodes, every variant)"
    );
    let time = 1.0;
    let reports = super::env::calibrate(&Variant::ALL, args.targets, time, args.seed)?;
    super::env::print_reports(&reports, time);
    Ok(())
}
