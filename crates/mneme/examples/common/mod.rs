//! What the measurement examples (`merge_probe`, `gap_probe`, `ensemble_calibration`) read from
//! a run folder: its config, and its memory's episodes grouped by true environment.

// Each example compiles this module on its own and uses a part of it.
#![allow(dead_code)]

use std::path::Path;

use anyhow::{Context, Result, bail};
use mneme::experiment::ExperimentConfig;
use mneme::memory::Memory;
use mneme::model::{Dataset, WorldModel};

/// One episode of a run's memory: its index, the block holding it and its transitions.
pub type Episode = (usize, usize, Dataset);

/// A run folder's config and memory episodes, with each episode's true environment.
pub struct RunEpisodes {
    /// The run's resolved config (`config.toml`).
    pub config: ExperimentConfig,
    /// The environment of every episode of the schedule, by episode index (`summary.json`).
    pub schedule: Vec<String>,
    /// Every episode the memory holds, in episode order.
    pub episodes: Vec<Episode>,
}

impl RunEpisodes {
    /// Reads `dir`'s config, summary and memory.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(mneme::experiment::CONFIG_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
        let config = ExperimentConfig::from_toml(&text, &path.display().to_string())?;
        let summary = mneme::report::read_summary(&dir.join(mneme::report::SUMMARY_FILE))?;
        let episodes = Memory::load(&dir.join(mneme::experiment::MEMORY_DIR))?.episodes()?;
        Ok(Self {
            config,
            schedule: summary.schedule,
            episodes,
        })
    }

    /// The true environment of episode `e`.
    pub fn env_of(&self, e: usize) -> &str {
        &self.schedule[e]
    }

    /// The environments of the memory's episodes, in order of first appearance.
    pub fn envs(&self) -> Vec<String> {
        let mut envs: Vec<String> = Vec::new();
        for (e, _, _) in &self.episodes {
            if !envs.iter().any(|v| v == self.env_of(*e)) {
                envs.push(self.env_of(*e).to_string());
            }
        }
        envs
    }

    /// The episodes of environment `env`, in episode order.
    pub fn of_env(&self, env: &str) -> Vec<&Episode> {
        self.episodes
            .iter()
            .filter(|(e, _, _)| self.env_of(*e) == env)
            .collect()
    }

    /// The candidates a block of `env`'s first `k` episodes is probed with: up to `later` of
    /// its later episodes, then the first `others` of every other environment.
    pub fn candidates(&self, env: &str, k: usize, later: usize, others: usize) -> Vec<&Episode> {
        let mut out: Vec<&Episode> = self.of_env(env).into_iter().skip(k).take(later).collect();
        for other in self.envs().iter().filter(|o| *o != env) {
            out.extend(self.of_env(other).into_iter().take(others));
        }
        out
    }

    /// `env`'s first `k` episodes as one block: their rows and the model the memory fits on
    /// them; `None` when the environment has no episode after them.
    pub fn block(&self, env: &str, k: usize) -> Result<Option<(Dataset, WorldModel)>> {
        let mine = self.of_env(env);
        if mine.len() < k + 1 {
            return Ok(None);
        }
        let parts: Vec<&Dataset> = mine[..k].iter().map(|e| &e.2).collect();
        let data = Dataset::concat(&parts)?.context("empty block")?;
        let lengths: Vec<usize> = parts.iter().map(|d| d.rows()).collect();
        let (model, _, _) = WorldModel::fit_calibrated(&self.config.memory.model, &data, &lengths)?;
        Ok(Some((data, model)))
    }
}

/// A probe's arguments `K RUN_DIR...`: the block size and the run folders, each loaded.
pub fn probe_args(name: &str) -> Result<(usize, Vec<(String, RunEpisodes)>)> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(k) = args.first().and_then(|a| a.parse::<usize>().ok()) else {
        bail!("usage: {name} K RUN_DIR...");
    };
    let runs = args[1..]
        .iter()
        .map(|dir| Ok((dir.clone(), RunEpisodes::load(Path::new(dir))?)))
        .collect::<Result<_>>()?;
    Ok((k, runs))
}
