//! `mneme memory inspect DIR [--json]`: what a saved memory holds, after verifying every file.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};
use mneme::memory::{BlockEvent, EventKind, Memory, MemoryConfig, read_manifest};
use serde::Serialize;

/// `mneme memory ...`.
#[derive(Subcommand, Debug)]
pub enum MemoryCommand {
    /// List a memory directory's blocks (id, transitions, created/merged events, training loss,
    /// last used) and its format and settings. Every file is checked against the manifest.
    Inspect(InspectArgs),
}

/// `mneme memory inspect DIR [--json]`.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Directory written by `Memory::save`.
    pub dir: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct BlockRow {
    id: usize,
    transitions: usize,
    /// Episodes it took in, and those whose transitions it still keeps.
    episodes: usize,
    kept_episodes: usize,
    created_episode: Option<usize>,
    merged_episodes: Vec<usize>,
    history: Vec<BlockEvent>,
    train_loss: f64,
    last_used_episode: Option<usize>,
}

#[derive(Serialize)]
struct Inspection {
    dir: String,
    format: String,
    format_version: u32,
    generation: u64,
    input_dim: usize,
    output_dim: usize,
    next_id: usize,
    last_used: Option<usize>,
    config: MemoryConfig,
    blocks: Vec<BlockRow>,
}

/// Runs `mneme memory`.
pub fn run(command: &MemoryCommand) -> anyhow::Result<()> {
    match command {
        MemoryCommand::Inspect(args) => inspect(args),
    }
}

fn inspect(args: &InspectArgs) -> anyhow::Result<()> {
    let manifest = read_manifest(&args.dir)?;
    // Loading checks every checksum, model and array: a damaged memory fails here, naming the file.
    let memory = Memory::load(&args.dir)?;
    let blocks: Vec<BlockRow> = manifest
        .blocks
        .iter()
        .map(|b| BlockRow {
            id: b.id,
            transitions: b.transitions,
            episodes: b.history.len(),
            kept_episodes: b.history.iter().filter(|e| !e.forgotten).count(),
            created_episode: b
                .history
                .iter()
                .find(|e| e.kind == EventKind::Created)
                .map(|e| e.episode),
            merged_episodes: b
                .history
                .iter()
                .filter(|e| e.kind == EventKind::Merged)
                .map(|e| e.episode)
                .collect(),
            history: b.history.clone(),
            train_loss: b.train_loss,
            last_used_episode: b.last_used_episode,
        })
        .collect();
    let report = Inspection {
        dir: args.dir.display().to_string(),
        format: manifest.format,
        format_version: manifest.format_version,
        generation: manifest.generation,
        input_dim: manifest.input_dim,
        output_dim: manifest.output_dim,
        next_id: manifest.next_id,
        last_used: memory.last_used(),
        config: manifest.config,
        blocks,
    };
    if args.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&report).context("serialising the inspection")?
        )?;
        return Ok(());
    }
    let c = &report.config;
    outln!(
        "{}: {} version {}, generation {}; D = {}, p = {}; {} blocks, last used {}",
        report.dir,
        report.format,
        report.format_version,
        report.generation,
        report.input_dim,
        report.output_dim,
        report.blocks.len(),
        report
            .last_used
            .map_or_else(|| "none".to_string(), |b| b.to_string())
    )?;
    outln!(
        "settings: window {}, min_window {}, merge_test {:?} at p {}, consolidate {}, a block keeps {} episodes; candidates {}x{} network, max {} epochs",
        c.window,
        c.min_window,
        c.merge_test,
        c.threshold(),
        c.consolidate,
        c.keep_episodes,
        c.model.network.hidden_layers,
        c.model.network.hidden_width,
        c.model.train.max_epochs
    )?;
    outln!(
        "block  transitions  episodes (kept)  created  merged (episodes)   train loss  last used"
    )?;
    let ep = |e: Option<usize>| e.map_or_else(|| "-".to_string(), |v| v.to_string());
    for b in &report.blocks {
        let merged = if b.merged_episodes.is_empty() {
            "-".to_string()
        } else {
            b.merged_episodes
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(",")
        };
        outln!(
            "{:>5} {:>12} {:>16} {:>8}  {:<18} {:>10.4} {:>10}",
            b.id,
            b.transitions,
            format!("{} ({})", b.episodes, b.kept_episodes),
            ep(b.created_episode),
            merged,
            b.train_loss,
            ep(b.last_used_episode)
        )?;
    }
    Ok(())
}
