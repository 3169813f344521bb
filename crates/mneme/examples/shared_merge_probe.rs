//! The held-out merge test on features shared by the blocks, the candidate a block of its own
//! (docs/EXPERIMENTS.md, "The held-out test on shared features"). Per run folder, a memory of
//! blocks of the first `K` episodes of environments; for a candidate episode c and each fold
//! (one half of c held out, the other half given), one network is trained on every block's rows
//! and the given half, each row's input extended by the one-hot code of its block (the given
//! half has a code of its own); each block's Bayesian last layer is fitted on its rows and the
//! candidate's on the given half, all on those features. Per block j,
//!
//!   d_j = mean over the held-out half of log p(y | block j) - log p(y | the candidate's),
//!
//! each with its own code: does the block predict the rest of the episode at least as well as
//! the episode's own half does, on the same features? The smaller of the two folds' d_j decides
//! (threshold 0, no constant in the system's units).
//!
//! Cases as in `shared_bf_probe`: `known` (the memory holds every environment, c one of A's later
//! episodes: should merge into A's block, its d positive and the largest) and `new` (the memory
//! lacks A, c one of A's first 2 episodes: should be inserted, every d negative).
//!
//! `cargo run --release -p mneme --example shared_merge_probe -- K RUN_DIR...` prints one line
//! per candidate: folder, case, A, the candidate, every block's min-fold d (A's first). With
//! `OTHERS=N` in the environment the blocks of the other environments hold their first N
//! episodes (a young block A in a grown memory); by default K.

mod common;

use anyhow::{Context, Result};
use common::{RunEpisodes, mean_ll, probe_args};
use mneme::model::{Dataset, WorldModel};

/// Per block of `blocks` (rows per block), the smaller over the two folds of c of d_j.
fn test(run: &RunEpisodes, blocks: &[Dataset], c: &Dataset) -> Result<Vec<f64>> {
    let n = blocks.len() + 1;
    let halves = mneme::memory::halves(c)?;
    let mut out = vec![f64::INFINITY; blocks.len()];
    for (given, held) in [(&halves[0], &halves[1]), (&halves[1], &halves[0])] {
        let mut rows: Vec<Dataset> = blocks
            .iter()
            .enumerate()
            .map(|(j, b)| b.with_one_hot(j, n))
            .collect::<mneme::Result<_>>()?;
        rows.push(given.with_one_hot(n - 1, n)?);
        let all = Dataset::concat(&rows.iter().collect::<Vec<_>>())?.context("no rows")?;
        let (net, _) = WorldModel::fit(&run.config.memory.model, &all)?;
        let model =
            |r: &Dataset| WorldModel::from_network(net.network().clone(), r, net.blr_config());
        let own = mean_ll(&model(&rows[n - 1])?, &held.with_one_hot(n - 1, n)?)?;
        for (j, o) in out.iter_mut().enumerate() {
            let d = mean_ll(&model(&rows[j])?, &held.with_one_hot(j, n)?)? - own;
            *o = o.min(d);
        }
    }
    Ok(out)
}

/// The blocks of `envs`: the first `k` episodes of `a`'s, the first `others` of every other's.
fn block_rows(
    run: &RunEpisodes,
    envs: &[String],
    a: &str,
    k: usize,
    others: usize,
) -> Result<Vec<Dataset>> {
    envs.iter()
        .map(|e| run.first_rows(e, if e == a { k } else { others }))
        .collect()
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("shared_merge_probe")?;
    let others = common::others(k)?;
    for (dir, run) in &runs {
        let line = |case: &str, a: &str, names: &[String], candidates: Vec<&common::Episode>| {
            let blocks = block_rows(run, names, a, k, others)?;
            for (e, _, c) in candidates {
                let d = test(run, &blocks, c)?;
                let cols: Vec<String> = names
                    .iter()
                    .zip(&d)
                    .map(|(n, v)| format!("{n}:{v:+.2}"))
                    .collect();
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
