//! Measures whether the held-out merge test's tolerance can come from the episode itself
//! (docs/EXPERIMENTS.md, "The episode's own generalisation gap as the tolerance"): per
//! environment of each run folder, a block of its first `K` episodes against up to 3 later
//! episodes of the environment and the first 2 of every other environment. For each candidate
//! episode, with the two half-models of its cross-fit (each trained on one half):
//!
//! - `short_f`: per fold, the mean per-row log-density of the held-out half under the block
//!   minus under the other half's model (what `merge_test = "held_out"` compares; forward is
//!   the second half);
//! - `gap_f`: per fold, the same half's mean log-density under its own half-model (in sample)
//!   minus under the other half's model: how much a model of the same dynamics loses on the
//!   part of the episode it has not seen.
//!
//! - `pbf_f`: per fold, the partial Bayes factor of merging on the block's features: log p(held
//!   half | the block's last layer conditioned on the block and the other half) - log p(held
//!   half | its prior conditioned on the other half alone), from the joint predictive, per row.
//!
//! `cargo run --release -p mneme --example gap_probe -- K RUN_DIR...` prints one line per pair:
//! the folder, the block's environment, K, the candidate's environment, whether they are the
//! same, and short_fwd gap_fwd short_bwd gap_bwd pbf_fwd pbf_bwd (nats per transition).

mod common;

use anyhow::Result;
use common::{Halves, mean_ll, probe_args};
use mneme::model::{Dataset, WorldModel};

/// log p(`held` | `block`'s posterior conditioned on `other`) - log p(`held` | its prior
/// conditioned on `other`), per row of `held`.
fn partial_bf(block: &WorldModel, other: &Dataset, held: &Dataset) -> Result<f64> {
    let mut merged = block.clone();
    merged.condition(other.inputs(), other.targets())?;
    let mut split = block.with_prior_last_layer()?;
    split.condition(other.inputs(), other.targets())?;
    let lm = merged.log_likelihood(held.inputs(), held.targets())?;
    let ls = split.log_likelihood(held.inputs(), held.targets())?;
    Ok((lm - ls) / held.rows() as f64)
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("gap_probe")?;
    println!("dir env k cand same short_fwd gap_fwd short_bwd gap_bwd pbf_fwd pbf_bwd");
    for (dir, run) in &runs {
        let cfg = &run.config.memory.model;
        for env in &run.envs() {
            let Some((_, bmodel)) = run.block(env, k)? else {
                continue;
            };
            let cands = run.candidates(env, k, 3, 2);
            for (e, _, c) in cands {
                let Halves {
                    data: [first, second],
                    models: [m_first, m_second],
                } = Halves::fit(cfg, c)?;
                // Forward: the second half held out, the first half's model as reference.
                let fwd_ref = mean_ll(&m_first, &second)?;
                let bwd_ref = mean_ll(&m_second, &first)?;
                println!(
                    "{dir} {env} {k} {} {} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2}",
                    run.env_of(*e),
                    run.env_of(*e) == env.as_str(),
                    mean_ll(&bmodel, &second)? - fwd_ref,
                    mean_ll(&m_second, &second)? - fwd_ref,
                    mean_ll(&bmodel, &first)? - bwd_ref,
                    mean_ll(&m_first, &first)? - bwd_ref,
                    partial_bf(&bmodel, &first, &second)?,
                    partial_bf(&bmodel, &second, &first)?,
                );
            }
        }
    }
    Ok(())
}
