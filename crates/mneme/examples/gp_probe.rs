//! Measures the Gaussian-process Bayes factor of the merge test `gp_bayes_factor`
//! (`mneme::memory::log_bayes_factor`; docs/EXPERIMENTS.md, "One smooth function or two") off
//! line: per environment of each run folder, a block of its first `K` episodes against up to 3
//! later episodes of the environment and the first 2 of every other environment (`OTHERS` in
//! the environment: how many), at the default `[memory.same_function]` settings (`ITERS` in the
//! environment: the Adam steps).
//!
//! `cargo run --release -p mneme --example gp_probe -- K RUN_DIR...` prints one line per pair:
//! the folder, the block's environment, K, the candidate's environment, whether they are the
//! same, the rows compared of the block and of the candidate, per candidate row log BF, each
//! output's (comma-separated) and the log odds against "some outputs two"
//! (`Alternative::SomeOutputs`), then the block's episodes and the candidate's (episode
//! indices; the block's joined by `+`).

mod common;

use anyhow::{Context, Result};
use common::probe_args;
use mneme::memory::{SameFunctionSettings, log_bayes_factor};

fn main() -> Result<()> {
    let (k, runs) = probe_args("gp_probe")?;
    let mut settings = SameFunctionSettings::default();
    if let Ok(v) = std::env::var("ITERS") {
        settings.iterations = v.parse().context("ITERS must be a count")?;
    }
    let others = common::others(2)?;
    println!(
        "dir env k cand same n_b n_c log_bf_per_row per_output some_outputs_per_row block_episodes episode"
    );
    for (dir, run) in &runs {
        for env in &run.envs() {
            if run.of_env(env).len() < k + 1 {
                continue;
            }
            let block = run.first_rows(env, k)?;
            let block_episodes: Vec<String> = run
                .of_env(env)
                .iter()
                .take(k)
                .map(|e| e.0.to_string())
                .collect();
            for (e, _, c) in run.candidates(env, k, 3, others) {
                let same = log_bayes_factor(&block, c, &settings)?;
                println!(
                    "{dir} {env} {k} {} {} {} {} {e}",
                    run.env_of(*e),
                    run.env_of(*e) == env.as_str(),
                    common::factor_columns(&same),
                    block_episodes.join("+")
                );
            }
        }
    }
    Ok(())
}
