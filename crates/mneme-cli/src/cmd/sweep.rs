//! `mneme sweep --seeds 0..9 --out DIR`: one run folder per seed (`DIR/seed-N`), resumable.
//!
//! Each run works in `DIR/.seed-N.partial` (with a checkpoint after every episode, as `mneme
//! run` does) and is renamed to `DIR/seed-N` when complete, so a finished folder is never
//! half-written. Run again, a sweep skips the seeds whose folder loads (summary.json, steps.csv
//! and the seed they name), continues those a killed sweep left partial from their last
//! episode, redoes those whose folder was deleted or truncated, and never touches anything
//! else.
//! `mneme table DIR` gathers the folders. On a cluster, one `mneme run --seed N --out
//! DIR/seed-N` per task does the same (README, "Sweeps").

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail, ensure};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use mneme::experiment::{CONFIG_FILE, ExperimentConfig};
use mneme::report::load_run;

use super::run::{Settings, resolve, run_in_work_folder, start_work_folder, work_folder};

/// Arguments of `mneme sweep` (and of `mneme compare`, which adds the agents).
#[derive(Args)]
pub struct SweepArgs {
    /// The seeds: `A..B` (A to B, both included: `0..9` is ten seeds) or a list `0,3,7`.
    #[arg(long)]
    pub(crate) seeds: String,
    /// The experiment's settings, the same for every seed (`mneme compare` replaces the
    /// config's `agent` by each agent in turn).
    #[command(flatten)]
    pub(crate) settings: Settings,
    /// The output folder (created if missing): a `seed-N` run folder per seed (`mneme compare`:
    /// `AGENT/seed-N`, and the tables).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Runs at once. Each run plans on all cores; with more than one job, runs whose config
    /// leaves `mpc.rollout.threads` at 0 get an equal share of the cores each (results never
    /// depend on the threads; the time per control step is measured under the other runs' load).
    #[arg(long, default_value_t = 1)]
    pub(crate) jobs: usize,
}

impl SweepArgs {
    /// The config of `seed` as these arguments make it, with its share of the cores.
    pub(crate) fn config(&self, seed: u64) -> Result<ExperimentConfig> {
        let mut config = resolve(&self.settings, Some(seed))?;
        if self.jobs > 1 && config.mpc.rollout.threads == 0 {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            config.mpc.rollout.threads = (cores / self.jobs).max(1);
        }
        Ok(config)
    }
}

/// The seeds `spec` names, in order, without repeats.
pub(crate) fn parse_seeds(spec: &str) -> Result<Vec<u64>> {
    let bad = || format!("--seeds {spec:?}: expected A..B (both included) or a list like 0,3,7");
    let mut seeds: Vec<u64> = if let Some((a, b)) = spec.split_once("..") {
        let (a, b): (u64, u64) = (
            a.trim().parse().with_context(bad)?,
            b.trim().parse().with_context(bad)?,
        );
        ensure!(a <= b, "--seeds {spec:?}: the first seed is above the last");
        (a..=b).collect()
    } else {
        spec.split(',')
            .map(|s| s.trim().parse().with_context(bad))
            .collect::<Result<_>>()?
    };
    let mut seen = std::collections::BTreeSet::new();
    seeds.retain(|s| seen.insert(*s));
    Ok(seeds)
}

/// Why the folder of `seed` must be (re)done, or `None` when it holds that seed's finished run.
fn unfinished(dir: &Path, seed: u64) -> Option<String> {
    if !dir.exists() {
        return Some("not run yet".into());
    }
    match load_run(dir) {
        Ok(run) if run.summary.seed == seed => None,
        Ok(run) => Some(format!("its summary names seed {}", run.summary.seed)),
        Err(e) => Some(format!("it does not load ({e})")),
    }
}

/// One run of a sweep: its config (seed included) and its folder.
pub(crate) struct Job {
    /// What progress lines call it (`seed 3`, `memory seed 3`).
    pub label: String,
    /// The run's settings.
    pub config: ExperimentConfig,
    /// Its folder; the run works in `.NAME.partial` beside it until complete.
    pub dir: PathBuf,
}

impl Job {
    /// Runs it into its folder through its work folder (`.NAME.partial`: continued when it
    /// holds this config's checkpoint, started afresh otherwise); returns a line about it.
    fn run(&self) -> Result<String> {
        let work = work_folder(&self.dir);
        let same_config = std::fs::read_to_string(work.join(CONFIG_FILE))
            .ok()
            .zip(self.config.to_toml().ok())
            .is_some_and(|(saved, ours)| saved == ours);
        if !same_config {
            if work.exists() {
                std::fs::remove_dir_all(&work)
                    .with_context(|| format!("removing the partial run {}", work.display()))?;
            }
            start_work_folder(&self.dir, &self.config)?;
        }
        let output = run_in_work_folder(&self.dir, &self.config, &mut |_| {})
            .with_context(|| self.label.clone())?;
        let s = &output.record.summary;
        Ok(format!(
            "{}: success {:.0}%, {} blocks (redundant {}), {}",
            self.label,
            100.0 * s.metrics.success_rate,
            s.memory.blocks,
            s.metrics.redundant_blocks,
            self.dir.display()
        ))
    }
}

/// Runs the jobs whose folder does not hold their finished run, `parallel` at once, with a
/// progress bar; the others are skipped (and a partial copy a killed redo left is removed).
/// Returns how many ran; an error names the jobs that failed, after all have been tried.
pub(crate) fn run_jobs(jobs: &[Job], parallel: usize) -> Result<usize> {
    ensure!(parallel >= 1, "--jobs must be at least 1");
    let mut todo = Vec::new();
    for job in jobs {
        let seed = job.config.seed;
        match unfinished(&job.dir, seed) {
            Some(why) => todo.push((job, why)),
            None => {
                // A sweep killed while redoing a finished seed's folder (only a truncated one is
                // redone) may leave its partial copy.
                let partial = work_folder(&job.dir);
                if partial.exists() {
                    std::fs::remove_dir_all(&partial)
                        .with_context(|| format!("removing {}", partial.display()))?;
                }
                outln!("{}: done already, skipped", job.label)?;
            }
        }
    }
    let bar = ProgressBar::new(todo.len() as u64).with_style(
        ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} runs  {msg}")?
            .progress_chars("=> "),
    );
    // Progress lines go above the bar, or to stderr when there is no terminal to draw it on
    // (a cluster job's log).
    let say = |line: String| {
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    };
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..parallel.min(todo.len()) {
            scope.spawn(|| {
                while let Some((job, why)) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                    say(format!("{}: running ({why})", job.label));
                    match job.run() {
                        Ok(line) => say(line),
                        Err(e) => {
                            say(format!("{}: failed: {e:#}", job.label));
                            if let Ok(mut f) = failures.lock() {
                                f.push(job.label.clone());
                            }
                        }
                    }
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let failures = failures.into_inner().unwrap_or_default();
    if !failures.is_empty() {
        bail!(
            "{} of {} runs failed ({}); run again to retry them",
            failures.len(),
            todo.len(),
            failures.join(", ")
        );
    }
    Ok(todo.len())
}

/// Runs `mneme sweep`.
pub fn run(args: SweepArgs) -> Result<()> {
    let seeds = parse_seeds(&args.seeds)?;
    // Every seed's configuration is checked before the first run starts.
    let jobs = seeds
        .iter()
        .map(|&seed| {
            Ok(Job {
                label: format!("seed {seed}"),
                config: args.config(seed)?,
                dir: args.out.join(format!("seed-{seed}")),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the sweep folder {}", args.out.display()))?;
    let ran = run_jobs(&jobs, args.jobs)?;
    outln!(
        "sweep folder: {} ({} runs, {ran} new); `mneme table {}` gathers them",
        args.out.display(),
        seeds.len(),
        args.out.display()
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_ranges_or_lists() -> Result<()> {
        assert_eq!(parse_seeds("0..3")?, vec![0, 1, 2, 3]);
        assert_eq!(parse_seeds("7")?, vec![7]);
        assert_eq!(parse_seeds("5, 2,5,9")?, vec![5, 2, 9]);
        for bad in ["", "a..3", "3..1", "1,,2", "-1"] {
            assert!(parse_seeds(bad).is_err(), "{bad}");
        }
        Ok(())
    }
}
