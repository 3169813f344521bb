//! `mneme run`: the paper's experiment with a progress bar, a summary table and a run folder.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use mneme::env::arm::Variant;
use mneme::experiment::{
    ExperimentConfig, ScheduleKind, default_run_dir, run as run_experiment, write_run_folder,
};
use mneme::report::{RunTiming, Summary};

/// Arguments of `mneme run`.
#[derive(Args)]
pub struct RunArgs {
    /// The experiment's settings.
    #[command(flatten)]
    pub(crate) settings: Settings,
    /// Seed (overrides the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Run folder (must not exist); default `runs/<UTC time>-seed<seed>`.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The settings `mneme run` and `mneme sweep` share.
#[derive(Args, Clone)]
pub struct Settings {
    /// Experiment configuration (TOML); defaults need no file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Explicit schedule, e.g. `e1,e1,e2,e2,e3` (episode 0 explores the first).
    #[arg(long, value_delimiter = ',')]
    schedule: Option<Vec<Variant>>,
    /// Number of episodes: truncates the schedule, or sets a random schedule's length.
    #[arg(long)]
    episodes: Option<usize>,
}

/// Builds the configuration from the file and the flags, with `seed` overriding the config's.
pub(crate) fn resolve(args: &Settings, seed: Option<u64>) -> Result<ExperimentConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            ExperimentConfig::from_toml(&text, &path.display().to_string())?
        }
        None => ExperimentConfig::default(),
    };
    if let Some(seed) = seed {
        config.seed = seed;
    }
    if let Some(envs) = &args.schedule {
        config.schedule.kind = ScheduleKind::Explicit;
        config.schedule.envs = envs.clone();
    }
    if let Some(n) = args.episodes {
        if config.schedule.kind == ScheduleKind::Random {
            config.schedule.episodes = n;
        } else {
            let envs = config.schedule.resolve(config.seed)?;
            anyhow::ensure!(
                n <= envs.len(),
                "--episodes {n}: the schedule has only {} episodes",
                envs.len()
            );
            config.schedule.kind = ScheduleKind::Explicit;
            config.schedule.envs = envs[..n].to_vec();
        }
    }
    config.validate()?;
    Ok(config)
}

/// Prints the per-episode table and the headline metrics.
fn print_summary(s: &Summary, timing: Option<&RunTiming>) -> std::io::Result<()> {
    outln!("episode  env  kind     reached   final dist  blocks used            memory")?;
    for e in &s.episodes {
        let mut used: Vec<usize> = e.blocks_used.clone();
        used.dedup();
        let used: Vec<String> = used.iter().map(ToString::to_string).collect();
        outln!(
            "{:>7}  {:<3}  {:<7}  {:>7}  {:>8.3} m  {:<21}  {} {}",
            e.index,
            e.env,
            e.kind.name(),
            e.time_to_target_s
                .map_or("-".into(), |t| format!("{t:.2} s")),
            e.final_distance_m,
            used.join(">"),
            e.memory_decision.action.name(),
            e.memory_decision.block
        )?;
    }
    let m = &s.metrics;
    outln!(
        "success rate {:.0}% | blocks {} (redundant {}) | switch detection median {} | {}",
        100.0 * m.success_rate,
        s.memory.blocks,
        m.redundant_blocks,
        m.switch_detection_steps
            .median
            .map_or("-".into(), |v| format!("{v} steps")),
        timing.map_or("-".into(), |t| format!("{:.1} s", t.runtime_s))
    )?;
    for b in &s.memory.block_envs {
        outln!(
            "  block {}: {} ({:.0}% pure)",
            b.block,
            b.env,
            100.0 * b.purity
        )?;
    }
    Ok(())
}

/// Runs `mneme run`.
pub fn run(args: RunArgs) -> Result<()> {
    let config = resolve(&args.settings, args.seed)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_run_dir(std::path::Path::new("runs"), config.seed));
    anyhow::ensure!(
        !dir.exists(),
        "{} exists already: runs are never overwritten",
        dir.display()
    );
    let total = config.schedule.resolve(config.seed)?.len();
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} episodes  {msg}")?
            .progress_chars("=> "),
    );
    let output = run_experiment(&config, &mut |p| {
        bar.set_position(p.done as u64);
        bar.println(p.message);
    })?;
    bar.finish_and_clear();
    write_run_folder(&dir, &config, &output)?;
    print_summary(&output.record.summary, output.record.timing.as_ref())?;
    outln!("run folder: {}", dir.display())?;
    Ok(())
}
