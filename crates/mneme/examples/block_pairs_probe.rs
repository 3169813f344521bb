//! The Gaussian-process Bayes factor between the blocks a run's memory ends with
//! (docs/EXPERIMENTS.md, "Which outputs differ"): what a consolidation by that factor would
//! weigh. For each pair of blocks, the one of fewer episodes (of as many, the newer) is the
//! candidate against the other, at the run's `[memory.same_function]` settings; each block is
//! labelled by the true environment of most of its episodes.
//!
//! `cargo run --release -p mneme --example block_pairs_probe -- RUN_DIR...` prints one line per
//! pair in `gp_probe`'s columns (so `tools/gp_output_rules.py` tallies them): the folder, the
//! larger block's environment, its episodes, the candidate's environment, whether they are the
//! same, the rows compared, and per candidate row log BF, each output's and the log odds
//! against "some outputs two".

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use mneme::memory::{Block, log_bayes_factor};

/// The environment most of `block`'s episodes ran in (ties: the first in name order).
fn majority<'a>(block: &Block, schedule: &'a [String]) -> &'a str {
    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
    for e in &block.history {
        *count.entry(schedule[e.episode].as_str()).or_default() += 1;
    }
    let top = count.values().copied().max().unwrap_or(0);
    count
        .into_iter()
        .find(|&(_, n)| n == top)
        .map_or("", |(env, _)| env)
}

fn main() -> Result<()> {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(!dirs.is_empty(), "usage: block_pairs_probe RUN_DIR...");
    println!("dir env k cand same n_b n_c log_bf_per_row per_output some_outputs_per_row");
    for dir in &dirs {
        let (config, schedule, memory) = common::run_folder(Path::new(dir))?;
        let settings = &config.memory.same_function;
        let blocks = memory.blocks();
        for (i, a) in blocks.iter().enumerate() {
            for b in &blocks[i + 1..] {
                let (big, small) = if b.history.len() > a.history.len() {
                    (b, a)
                } else {
                    (a, b)
                };
                let same = log_bayes_factor(&big.data, &small.data, settings)?;
                let (env, cand) = (majority(big, &schedule), majority(small, &schedule));
                println!(
                    "{dir} {env} {} {cand} {} {}",
                    big.history.len(),
                    env == cand,
                    common::factor_columns(&same)
                );
            }
        }
    }
    Ok(())
}
