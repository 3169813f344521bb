//! What the CLI tests share: running the `mneme` binary, and a cheap experiment config.

use std::process::{Command, Output};

/// Runs the `mneme` binary with `args` and returns what it did.
pub fn mneme(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(args)
        .output()
        .expect("the mneme binary runs")
}

/// A cheap experiment: 20-step episodes, a small planner and short training.
#[allow(dead_code)] // not every test file runs an experiment
pub const CHEAP: &str = r#"
[task]
episode_steps = 20
[exploration]
steps = 20
[mpc.planner.icem]
population_size = 16
num_elites = 4
horizon = 8
[mpc.rollout]
num_particles = 2
[memory.model.train]
max_epochs = 15
"#;
