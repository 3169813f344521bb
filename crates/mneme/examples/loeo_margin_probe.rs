//! Can the held-out test's margin come from a block's own episodes once the blocks share
//! features (docs/EXPERIMENTS.md, "A block's own episodes as its margin, on shared features")?
//! Per run folder, a memory of blocks of each environment's first `K` episodes (`OTHERS=N`: the
//! other environments' blocks hold their first N), one network trained on every block's rows
//! with the block's one-hot code, each block that network with its code fixed and a Bayesian
//! last layer on its rows, as `memory.shared_features` builds them. The held-out statistic of an
//! episode against a block is the memory's: per fold, the held-out half's mean log-density under
//! the block minus under the model of the episode's other half (its own features), the smaller
//! fold. A block's margin is the largest shortfall of its own episodes, each against the block's
//! last layer refitted without it (its features unchanged): `m = max(0, -min_e d_e)`, 0 for a
//! block of one episode.
//!
//! Cases: `known` (A's next 3 episodes against every block of the memory holding A) and `new`
//! (A's first 2 episodes against the blocks of a memory without A, its network trained without
//! A's rows). A candidate passes a block when its statistic is at least minus the block's margin.
//!
//! `cargo run --release -p mneme --example loeo_margin_probe -- K RUN_DIR...` prints one line per
//! candidate: folder, case, A, the episode, then per block `env:d/m` (A's block first in `known`).

mod common;

use anyhow::{Context, Result};
use common::{Halves, RunEpisodes, mean_ll, probe_args, shared_blocks};
use mneme::model::{Dataset, WorldModel};

/// A block on shared features: its episodes, its model and its margin.
struct Block {
    env: String,
    model: WorldModel,
    margin: f64,
}

/// The held-out statistic of `halves` against `block` (the smaller fold).
fn statistic(block: &WorldModel, halves: &Halves) -> Result<f64> {
    let [first, second] = &halves.data;
    let [m_first, m_second] = &halves.models;
    let forward = mean_ll(block, second)? - mean_ll(m_first, second)?;
    let backward = mean_ll(block, first)? - mean_ll(m_second, first)?;
    Ok(forward.min(backward))
}

/// The blocks of `envs` (the first `k` episodes of `a`'s, the first `others` of every other's)
/// on one network shared by them, each with its margin.
fn blocks(
    run: &RunEpisodes,
    envs: &[String],
    a: &str,
    k: usize,
    others: usize,
) -> Result<Vec<Block>> {
    let episodes: Vec<Vec<&Dataset>> = envs
        .iter()
        .map(|e| {
            let take = if e == a { k } else { others };
            run.of_env(e).into_iter().take(take).map(|x| &x.2).collect()
        })
        .collect();
    let rows: Vec<Dataset> = episodes
        .iter()
        .map(|eps| Dataset::concat(eps)?.context("empty block"))
        .collect::<Result<_>>()?;
    let cfg = &run.config.memory.model;
    let models = shared_blocks(cfg, &rows)?;
    let mut out = Vec::new();
    for ((j, eps), model) in episodes.iter().enumerate().zip(models) {
        let own = model.network();
        let mut worst = f64::INFINITY;
        if eps.len() > 1 {
            for e in 0..eps.len() {
                let rest: Vec<&Dataset> = eps
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != e)
                    .map(|x| *x.1)
                    .collect();
                let without = WorldModel::from_network(
                    own.clone(),
                    &Dataset::concat(&rest)?.context("empty")?,
                    &cfg.blr,
                )?;
                worst = worst.min(statistic(&without, &Halves::fit(cfg, eps[e])?)?);
            }
        }
        let margin = if worst.is_finite() {
            (-worst).max(0.0)
        } else {
            0.0
        };
        out.push(Block {
            env: envs[j].clone(),
            model,
            margin,
        });
    }
    Ok(out)
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("loeo_margin_probe")?;
    let others = common::others(k)?;
    for (dir, run) in &runs {
        let line = |case: &str, a: &str, names: &[String], candidates: Vec<&common::Episode>| {
            let memory = blocks(run, names, a, k, others)?;
            for (e, _, c) in candidates {
                let halves = Halves::fit(&run.config.memory.model, c)?;
                let mut cols = Vec::new();
                for b in &memory {
                    let d = statistic(&b.model, &halves)?;
                    cols.push(format!("{}:{d:+.2}/{:.2}", b.env, b.margin));
                }
                println!("{dir} {case} {a} ep{e} {}", cols.join(" "));
            }
            anyhow::Ok(())
        };
        for (case, a, names, candidates) in run.merge_cases(k, others) {
            line(case, &a, &names, candidates)?;
        }
    }
    Ok(())
}
