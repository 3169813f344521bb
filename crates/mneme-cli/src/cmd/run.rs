//! `mneme run`: the paper's experiment with a progress bar, a summary table and a run folder.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use mneme::env::arm::Variant;
use mneme::experiment::{
    CONFIG_FILE, ExperimentConfig, Progress, RunOutput, ScheduleKind, default_run_dir,
    run_checkpointed, write_run_folder,
};
use mneme::io::atomic_write;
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
    /// Continue the killed run of this folder (its config and its checkpoint after the last
    /// finished episode are in `.NAME.partial` beside it): it ends as the uninterrupted run would.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["seed", "out", "config", "schedule", "episodes"])]
    resume: Option<PathBuf>,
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

/// The folder a run of `dir` works in until it is complete: `.NAME.partial` beside it.
pub(crate) fn work_folder(dir: &Path) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.with_file_name(format!(".{name}.partial"))
}

/// A progress bar over the episodes of `config`'s schedule.
fn episode_bar(config: &ExperimentConfig) -> Result<ProgressBar> {
    let total = config.schedule.resolve(config.seed)?.len();
    Ok(ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} episodes  {msg}")?
            .progress_chars("=> "),
    ))
}

/// Runs `config` into the run folder `dir` through its work folder (which holds `config`
/// already): continues from the checkpoint there, if any; the finished run's files are
/// written into the work folder, which then becomes `dir` by a rename.
pub(crate) fn run_in_work_folder(
    dir: &Path,
    config: &ExperimentConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunOutput> {
    let work = work_folder(dir);
    let output = run_checkpointed(config, Some(&work.join("checkpoint")), progress)?;
    let out = work.join("run");
    if out.exists() {
        std::fs::remove_dir_all(&out).with_context(|| format!("removing {}", out.display()))?;
    }
    write_run_folder(&out, config, &output)?;
    if dir.exists() {
        // A folder that did not load (a sweep redoes those): replaced only now.
        std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    std::fs::rename(&out, dir)
        .with_context(|| format!("moving {} to {}", out.display(), dir.display()))?;
    std::fs::remove_dir_all(&work).with_context(|| format!("removing {}", work.display()))?;
    Ok(output)
}

/// Starts the work folder of a run of `config` into `dir`: `config.toml` in `.NAME.partial`.
pub(crate) fn start_work_folder(dir: &Path, config: &ExperimentConfig) -> Result<()> {
    let work = work_folder(dir);
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    atomic_write(&work.join(CONFIG_FILE), config.to_toml()?.as_bytes())?;
    Ok(())
}

/// Runs `mneme run`.
pub fn run(args: RunArgs) -> Result<()> {
    let (dir, config) = match &args.resume {
        Some(dir) => {
            let work = work_folder(dir);
            if dir.exists() && work.exists() {
                // Killed after the finished run was moved into place, before its work folder
                // was removed: only that removal is left to do.
                std::fs::remove_dir_all(&work)
                    .with_context(|| format!("removing {}", work.display()))?;
                outln!(
                    "{} had finished before it was killed: removed its work folder {}",
                    dir.display(),
                    work.display()
                )?;
                return Ok(());
            }
            anyhow::ensure!(
                !dir.exists(),
                "{} is a finished run already: nothing to resume",
                dir.display()
            );
            let path = work.join(CONFIG_FILE);
            let text = std::fs::read_to_string(&path).with_context(|| {
                format!(
                    "no run of {} to resume: cannot read {}",
                    dir.display(),
                    path.display()
                )
            })?;
            let config = ExperimentConfig::from_toml(&text, &path.display().to_string())?;
            (dir.clone(), config)
        }
        None => {
            let config = resolve(&args.settings, args.seed)?;
            let dir = args
                .out
                .clone()
                .unwrap_or_else(|| default_run_dir(Path::new("runs"), config.seed));
            anyhow::ensure!(
                !dir.exists(),
                "{} exists already: runs are never overwritten",
                dir.display()
            );
            let work = work_folder(&dir);
            anyhow::ensure!(
                !work.exists(),
                "a killed run of {} is in {}: `mneme run --resume {}` continues it (or delete it)",
                dir.display(),
                work.display(),
                dir.display()
            );
            start_work_folder(&dir, &config)?;
            (dir, config)
        }
    };
    let bar = episode_bar(&config)?;
    let output = run_in_work_folder(&dir, &config, &mut |p| {
        bar.set_position(p.done as u64);
        bar.println(p.message);
    })?;
    bar.finish_and_clear();
    print_summary(&output.record.summary, output.record.timing.as_ref())?;
    outln!("run folder: {}", dir.display())?;
    Ok(())
}
