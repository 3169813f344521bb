//! Measures how a world model's training time grows with its data (docs/EXPERIMENTS.md, "Long
//! runs"): the first 3 and the first 20 episodes of a run folder's memory, repeated 1, 4, 16
//! and 64 times (at most 400 episodes), each trained as the memory trains a block
//! (`WorldModel::fit_calibrated` with the run's model config).
//!
//! `cargo run --release -p mneme --example fit_cost -- RUN_DIR` prints rows, seconds and epochs.

use anyhow::{Context, Result};
use mneme::experiment::ExperimentConfig;
use mneme::memory::Memory;
use mneme::model::{Dataset, WorldModel};

fn main() -> Result<()> {
    let dir = std::env::args().nth(1).context("usage: fit_cost RUN_DIR")?;
    let dir = std::path::Path::new(&dir);
    let path = dir.join(mneme::experiment::CONFIG_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let config = ExperimentConfig::from_toml(&text, &path.display().to_string())?;
    let episodes = Memory::load(&dir.join(mneme::experiment::MEMORY_DIR))?.episodes()?;
    let all: Vec<&Dataset> = episodes.iter().map(|e| &e.2).collect();
    for repeats in [1usize, 4, 16, 64] {
        for first in [3usize, 20] {
            let parts: Vec<&Dataset> = (0..repeats)
                .flat_map(|_| all.iter().take(first).copied())
                .collect();
            if parts.len() > 400 {
                continue;
            }
            let data = Dataset::concat(&parts)?.context("no episodes")?;
            let lengths: Vec<usize> = parts.iter().map(|p| p.rows()).collect();
            let clock = std::time::Instant::now();
            let (_, report, _) = WorldModel::fit_calibrated(&config.memory.model, &data, &lengths)?;
            println!(
                "rows {} seconds {:.2} epochs {}",
                data.rows(),
                clock.elapsed().as_secs_f64(),
                report.history.len()
            );
        }
    }
    Ok(())
}
