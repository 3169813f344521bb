//! The held-out test with the reference on the block's own features (docs/EXPERIMENTS.md,
//! "The reference on the block's features"). Per run folder, a memory of blocks of each
//! environment's first `K` episodes (`OTHERS=N`: the others' first N) on one network shared by
//! them, as `memory.shared_features` builds it. Per candidate, block j and fold (one half
//! given, the other held out):
//!
//!   d_j = mean over the held-out half of log p(y | block j) - log p(y | j's features, a last
//!         layer fitted on the given half),
//!
//! so the block and its reference differ only in the rows of the last layer, not in the
//! features; the smaller fold decides. Beside it the memory's statistic (the reference the
//! episode's own half-models, their own features).
//!
//! With `RETEST=1` the network also holds the candidate as a block of its own (a block
//! tested again after its insert).
//!
//! `cargo run --release -p mneme --example same_features_probe -- K RUN_DIR...` prints one line
//! per candidate: folder, case, A, the episode, then per block `env:same/own` (A's first in
//! `known`).

mod common;

use anyhow::Result;
use common::{Halves, RunEpisodes, mean_ll, probe_args, shared_blocks};
use mneme::model::{Dataset, WorldModel};

/// The blocks of `envs` (the first `k` episodes of `a`'s, the first `others` of every other's)
/// on one network shared by them.
fn blocks(
    run: &RunEpisodes,
    envs: &[String],
    a: &str,
    k: usize,
    others: usize,
    extra: Option<&Dataset>,
) -> Result<Vec<WorldModel>> {
    let mut rows: Vec<Dataset> = envs
        .iter()
        .map(|e| run.first_rows(e, if e == a { k } else { others }))
        .collect::<Result<_>>()?;
    rows.extend(extra.cloned());
    shared_blocks(&run.config.memory.model, &rows)
}

/// The smaller fold's statistic with the reference on `block`'s features, and with the
/// episode's own half-models.
fn statistics(run: &RunEpisodes, block: &WorldModel, halves: &Halves) -> Result<(f64, f64)> {
    let [first, second] = &halves.data;
    let [m_first, m_second] = &halves.models;
    let blr = &run.config.memory.model.blr;
    let same = |given: &Dataset, held: &Dataset| -> Result<f64> {
        let reference = WorldModel::from_network(block.network().clone(), given, blr)?;
        Ok(mean_ll(block, held)? - mean_ll(&reference, held)?)
    };
    let own = (mean_ll(block, second)? - mean_ll(m_first, second)?)
        .min(mean_ll(block, first)? - mean_ll(m_second, first)?);
    Ok((same(first, second)?.min(same(second, first)?), own))
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("same_features_probe")?;
    let others = common::others(k)?;
    for (dir, run) in &runs {
        for (case, a, names, candidates) in run.merge_cases(k, others) {
            let shared = blocks(run, &names, &a, k, others, None)?;
            for (e, _, c) in candidates {
                // RETEST=1: the candidate is a block of its own in the network, as when a
                // block is tested again after its insert.
                let retest;
                let memory = if std::env::var("RETEST").is_ok() {
                    retest = blocks(run, &names, &a, k, others, Some(c))?;
                    &retest
                } else {
                    &shared
                };
                let halves = Halves::fit(&run.config.memory.model, c)?;
                let mut cols = Vec::new();
                for (name, b) in names.iter().zip(memory) {
                    let (same, own) = statistics(run, b, &halves)?;
                    cols.push(format!("{name}:{same:+.2}/{own:+.2}"));
                }
                println!("{dir} {case} {a} ep{e} {}", cols.join(" "));
            }
        }
    }
    Ok(())
}
