//! Measures two Bayes factors for the merge decision (docs/EXPERIMENTS.md, "One last layer
//! against two"): per environment of each run folder, a block of its first `K` episodes against
//! up to 3 later episodes of the environment and the first 2 of every other environment,
//!
//! - `bf_merged`: on the features of a model trained on the block and the candidate together,
//!   log p(candidate | last layer conditioned on the block) - log p(candidate | prior), the
//!   Bayes factor of one last layer for both against one each (`bf_merged_rev`, the same
//!   computed the other way round, checks the identity p(c | b) / p(c) = p(b | c) / p(b));
//! - `bf_block`: the same on the block's own model.
//!
//! All per transition of the candidate, in nats, from the joint predictive (seed eq. 3).
//!
//! `cargo run --release -p mneme --example merge_probe -- K RUN_DIR...` prints one line per
//! pair: the folder, the block's environment, K, the candidate's environment, whether they
//! are the same, the candidate's rows and the three statistics.

mod common;

use anyhow::{Context, Result};
use common::probe_args;
use mneme::model::{Dataset, WorldModel};

/// log p(c | `model`'s last layer conditioned on b alone) - log p(c | its prior), per row of c.
fn bayes_factor(model: &WorldModel, b: &Dataset, c: &Dataset) -> Result<f64> {
    let mut post = model.with_prior_last_layer()?;
    post.condition(b.inputs(), b.targets())?;
    let prior = model.with_prior_last_layer()?;
    let lp = post.log_likelihood(c.inputs(), c.targets())?;
    let l0 = prior.log_likelihood(c.inputs(), c.targets())?;
    Ok((lp - l0) / c.rows() as f64)
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("merge_probe")?;
    println!("dir env k cand same n_c bf_merged bf_merged_rev bf_block");
    for (dir, run) in &runs {
        let cfg = &run.config.memory.model;
        for env in &run.envs() {
            let Some((block, bmodel)) = run.block(env, k)? else {
                continue;
            };
            let cands = run.candidates(env, k, 3, 2);
            for (e, _, c) in cands {
                let union = Dataset::concat(&[&block, c])?.context("empty")?;
                let mut lengths: Vec<usize> =
                    run.of_env(env)[..k].iter().map(|e| e.2.rows()).collect();
                lengths.push(c.rows());
                let (m, _, _) = WorldModel::fit_calibrated(cfg, &union, &lengths)?;
                let bf = bayes_factor(&m, &block, c)?;
                let bf_rev = bayes_factor(&m, c, &block)? * block.rows() as f64 / c.rows() as f64;
                let bf_b = bayes_factor(&bmodel, &block, c)?;
                println!(
                    "{dir} {env} {k} {} {} {} {bf:.2} {bf_rev:.2} {bf_b:.2}",
                    run.env_of(*e),
                    run.env_of(*e) == env.as_str(),
                    c.rows()
                );
            }
        }
    }
    Ok(())
}
