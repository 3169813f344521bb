//! The Gaussian-process Bayes factor between the blocks a run's memory ends with
//! (docs/EXPERIMENTS.md, "Which outputs differ"): what a consolidation by that factor would
//! weigh. For each pair of blocks, the one of fewer episodes (of as many, the newer) is the
//! candidate against the other, at the run's `[memory.same_function]` settings; each block is
//! labelled by the true environment of most of its episodes.
//!
//! `cargo run --release -p mneme --example block_pairs_probe -- RUN_DIR...` prints one line per
//! pair in `gp_probe`'s columns (so `tools/gp_output_rules.py` tallies them): the folder, the
//! larger block's environment, its episodes, the candidate's environment, whether they are the
//! same, the rows compared, log BF per candidate row and each output's.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use mneme::experiment::{CONFIG_FILE, ExperimentConfig, MEMORY_DIR};
use mneme::memory::{Block, Memory, log_bayes_factor};
use mneme::report::{SUMMARY_FILE, read_summary};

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
    println!("dir env k cand same n_b n_c log_bf_per_row per_output");
    for dir in &dirs {
        let dir_path = Path::new(dir);
        let path = dir_path.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
        let config = ExperimentConfig::from_toml(&text, &path.display().to_string())?;
        let settings = &config.memory.same_function;
        let schedule = read_summary(&dir_path.join(SUMMARY_FILE))?.schedule;
        let memory = Memory::load(&dir_path.join(MEMORY_DIR))?;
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
