//! The merge decision as a Bayes factor on features shared by the memory's blocks
//! (docs/EXPERIMENTS.md, "A Bayes factor on shared features"). Per run folder and environment
//! A, a memory of blocks of the first `K` episodes of environments, one network trained on all
//! of the memory's rows (no block code), and per block j the Bayesian last layer fitted on j's
//! rows alone on those features. A candidate episode c is scored against each block by
//!
//!   BF_j = (log p(c | block j's last layer) - log p(c | its prior)) / rows of c,
//!
//! both the joint predictive over the whole episode (rows coupled through the weights): does
//! the block's experience explain c better than a last layer that has seen nothing, on the same
//! features? Threshold 0 is prior odds of one; no constant in the system's units.
//!
//! - `known`: the memory holds every environment; c is one of A's later episodes (up to 3): it
//!   should merge into A's block (BF_A > 0 and the largest).
//! - `new`: the memory holds every environment but A (the network trained without A's rows);
//!   c is one of A's first 2 episodes: it should be inserted (every BF_j <= 0).
//!
//! `cargo run --release -p mneme --example shared_bf_probe -- K RUN_DIR...` prints one line per
//! candidate: folder, case, A, the candidate, and every block's `BF/PBF` (its environment
//! first), PBF the partial Bayes factor: the same comparison for each half of c with the other
//! half conditioned on first (both last layers), the mean of the two folds.

mod common;

use anyhow::{Context, Result};
use common::{RunEpisodes, probe_args};
use mneme::model::{Dataset, WorldModel};

/// The blocks of `envs` (each its first `k` episodes of `run`): rows per block, and the network
/// trained on all of them with each block's last layer on its own rows.
fn memory(run: &RunEpisodes, envs: &[String], k: usize) -> Result<Vec<(String, WorldModel)>> {
    let rows: Vec<Dataset> = envs
        .iter()
        .map(|e| run.first_rows(e, k))
        .collect::<Result<_>>()?;
    let cfg = &run.config.memory.model;
    let all = Dataset::concat(&rows.iter().collect::<Vec<_>>())?.context("no rows")?;
    let (shared, _) = WorldModel::fit(cfg, &all)?;
    envs.iter()
        .zip(&rows)
        .map(|(e, r)| {
            Ok((
                e.clone(),
                WorldModel::from_network(shared.network().clone(), r, shared.blr_config())?,
            ))
        })
        .collect()
}

fn bf(block: &WorldModel, c: &Dataset) -> Result<f64> {
    let prior = block.with_prior_last_layer()?;
    let post = block.log_likelihood(c.inputs(), c.targets())?;
    let none = prior.log_likelihood(c.inputs(), c.targets())?;
    Ok((post - none) / c.rows() as f64)
}

/// The partial Bayes factor: per fold (each half of `c` held out, the other half conditioned
/// on), log p(held half | block j's last layer and the other half) - log p(held half | its prior
/// and the other half), per row; the mean of the two folds.
fn partial_bf(block: &WorldModel, c: &Dataset) -> Result<f64> {
    let [first, second] = mneme::memory::halves(c)?;
    let mut total = 0.0;
    for (given, held) in [(&first, &second), (&second, &first)] {
        let (mut post, mut prior) = (block.clone(), block.with_prior_last_layer()?);
        post.condition(given.inputs(), given.targets())?;
        prior.condition(given.inputs(), given.targets())?;
        let d = post.log_likelihood(held.inputs(), held.targets())?
            - prior.log_likelihood(held.inputs(), held.targets())?;
        total += 0.5 * d / held.rows() as f64;
    }
    Ok(total)
}

fn line(
    dir: &str,
    case: &str,
    env: &str,
    e: usize,
    blocks: &[(String, WorldModel)],
    c: &Dataset,
) -> Result<()> {
    let mut out = format!("{dir} {case} {env} ep{e}");
    for (name, m) in blocks {
        out += &format!(" {name}:{:+.2}/{:+.2}", bf(m, c)?, partial_bf(m, c)?);
    }
    println!("{out}");
    Ok(())
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("shared_bf_probe")?;
    for (dir, run) in &runs {
        let envs = run.envs();
        let enough: Vec<String> = envs
            .iter()
            .filter(|e| run.of_env(e).len() > k)
            .cloned()
            .collect();
        let full = memory(run, &enough, k)?;
        for a in &enough {
            let mut ordered: Vec<(String, WorldModel)> =
                full.iter().filter(|(n, _)| n == a).cloned().collect();
            ordered.extend(full.iter().filter(|(n, _)| n != a).cloned());
            for (e, _, c) in run.of_env(a).into_iter().skip(k).take(3) {
                line(dir, "known", a, *e, &ordered, c)?;
            }
        }
        for a in &enough {
            let rest: Vec<String> = enough.iter().filter(|e| *e != a).cloned().collect();
            let blocks = memory(run, &rest, k)?;
            for (e, _, c) in run.of_env(a).into_iter().take(2) {
                line(dir, "new", a, *e, &blocks, c)?;
            }
        }
    }
    Ok(())
}
