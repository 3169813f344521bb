//! The run record: what an experiment run writes (`summary.json`, `steps.csv`) and the report
//! reads back.
//!
//! The types are plain serde structs with public fields; the experiment runner fills them, the
//! report renders them. Unknown JSON keys are ignored when reading, so a newer writer's extra
//! fields do not break an older report.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::steps::{StepRecord, StepsCsv, read_steps_csv, write_steps_csv};
use crate::io::atomic_write;
use crate::{Error, Result};

/// File name of the run summary inside a run folder.
pub const SUMMARY_FILE: &str = "summary.json";
/// File name of the per-step table inside a run folder.
pub const STEPS_FILE: &str = "steps.csv";
/// File name of the run's wall-clock timing inside a run folder (kept out of `summary.json`,
/// so that the same seed gives a byte-identical summary).
pub const TIMING_FILE: &str = "timing.json";

/// `summary.json`: the whole run at episode granularity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The run's seed.
    pub seed: u64,
    /// Environment name of every episode, in order (episode 0 first), e.g. `["e1", "e1", "e2"]`.
    pub schedule: Vec<String>,
    /// The arm's link lengths in metres, for drawing its postures; absent for other systems.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_lengths: Option<Vec<f64>>,
    /// Control period in seconds (one step of `steps.csv`); 0.01 when absent from the file.
    #[serde(default = "default_dt_s")]
    pub dt_s: f64,
    /// One entry per episode, in order.
    pub episodes: Vec<EpisodeSummary>,
    /// The memory at the end of the run.
    pub memory: MemorySummary,
    /// Headline metrics.
    pub metrics: Metrics,
}

/// `timing.json`: how long the run took (varies from run to run, unlike everything else).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunTiming {
    /// Wall-clock time of the whole run in seconds.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub runtime_s: f64,
    /// The episodes this process ran, in order (a resumed run lists only those after the
    /// resume; absent when none was recorded).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episodes: Vec<EpisodeTiming>,
}

/// How long one episode took and the process's memory after it (`timing.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeTiming {
    /// 0-based episode index.
    pub episode: usize,
    /// Wall-clock seconds of the whole episode: control, the memory update, the checkpoint.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub episode_s: f64,
    /// Wall-clock seconds of the end-of-episode memory update (training, tests, merge).
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub update_s: f64,
    /// Resident memory of the process after the episode, MiB (`VmRSS` of `/proc/self/status`;
    /// absent where the system has no such file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rss_mib: Option<f64>,
    /// The allocator's bytes in use after the episode, MiB (glibc's `mallinfo`): what the run
    /// holds, without the freed pages that `rss_mib` also counts; absent off glibc.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heap_mib: Option<f64>,
}

/// The resident memory of this process in MiB, from `/proc/self/status` (Linux); `None`
/// where that file or its `VmRSS` line is missing.
pub fn resident_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// What kind of control an episode used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeKind {
    /// Random exploration (episode 0): no model exists yet.
    Explore,
    /// MPC over the model selected at each step.
    Mpc,
}

impl EpisodeKind {
    /// `explore` or `mpc`, as in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            EpisodeKind::Explore => "explore",
            EpisodeKind::Mpc => "mpc",
        }
    }
}

/// One episode of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Episode index (0 = exploration).
    pub index: usize,
    /// The true environment (never shown to the agent), e.g. `e2`.
    pub env: String,
    /// Exploration or MPC.
    pub kind: EpisodeKind,
    /// The episode's target in the task's units (the arm's end-effector position in metres).
    pub target: Vec<f64>,
    /// Whether the end effector came within the success radius of the target.
    pub success: bool,
    /// Time from the episode's start until the target was first reached; `None` if never.
    pub time_to_target_s: Option<f64>,
    /// Distance from end effector to target at the end of the episode, in metres.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub final_distance_m: f64,
    /// The block id that chose each step's action (for exploration: the block being created).
    pub blocks_used: Vec<usize>,
    /// What the memory did with this episode's data.
    pub memory_decision: MemoryDecision,
    /// The numerical faults met in the episode (`step N: block B skipped the step: why`);
    /// absent when none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<String>,
}

/// Merge or insert.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MemoryAction {
    /// The episode's data joined an existing block, which was retrained.
    Merged,
    /// The episode's candidate model became a new block.
    Inserted,
}

impl MemoryAction {
    /// `merged` or `inserted`, as in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            MemoryAction::Merged => "merged",
            MemoryAction::Inserted => "inserted",
        }
    }
}

/// The end-of-episode memory update.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemoryDecision {
    /// Merged into an existing block or inserted as a new one.
    pub action: MemoryAction,
    /// The block merged into, or the id of the inserted block.
    pub block: usize,
    /// Forward p-value (candidate's means vs the block's joint predictive, on the block's
    /// inputs) against the chosen block: the one merged into or, for an insert, the block that
    /// came closest to passing. `None` when inserted into an empty memory (no test was run).
    pub p_forward: Option<f64>,
    /// Backward p-value (roles swapped) against the same block; `None` as for `p_forward`.
    pub p_backward: Option<f64>,
    /// The merge test against every block that existed, in block order.
    pub tests: Vec<ChiSquareTest>,
    /// Why, naming the rule that decided and its numbers, e.g. "block 1 passes: both p-values
    /// 0.412 (forward) and 0.873 (backward) exceed 0.05".
    pub reason: String,
    /// The blocks absorbed into others after the decision (`memory.consolidate`), in order;
    /// absent when none was.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub absorbed: Vec<crate::memory::Absorption>,
}

/// One merge test of the candidate against one block, as recorded: the memory's own type.
pub use crate::memory::ChiSquareTest;

/// The memory at the end of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemorySummary {
    /// Number of blocks.
    pub blocks: usize,
    /// Per block: the majority environment of its data and that majority's share.
    pub block_envs: Vec<BlockEnv>,
    /// Blocks absorbed into others during the run (`memory.consolidate`): absorbed id -> the
    /// id it joined. Absent when none was.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub absorbed: BTreeMap<usize, usize>,
}

impl MemorySummary {
    /// The block at the end of the run that holds block `block`'s data: `block` itself, or
    /// the block it was absorbed into (followed to the end).
    pub fn final_block(&self, block: usize) -> usize {
        resolve(&self.absorbed, block)
    }

    /// The majority environment of the data of block `block` (or of the block it was
    /// absorbed into) at the end of the run; `None` for an id without a block.
    pub fn env_of(&self, block: usize) -> Option<&str> {
        let block = self.final_block(block);
        self.block_envs
            .iter()
            .find(|b| b.block == block)
            .map(|b| b.env.as_str())
    }
}

/// `block` followed through `absorbed` (absorbed id -> the id it joined) to a block that was
/// not absorbed.
pub fn resolve(absorbed: &BTreeMap<usize, usize>, mut block: usize) -> usize {
    // An absorbed block is gone, so a chain has no cycle; the bound guards bad files.
    for _ in 0..=absorbed.len() {
        match absorbed.get(&block) {
            Some(&into) => block = into,
            None => break,
        }
    }
    block
}

/// Which environment a block's data came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockEnv {
    /// Block id.
    pub block: usize,
    /// Majority environment of the block's transitions.
    pub env: String,
    /// Fraction of the block's transitions from `env`, in [0, 1].
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub purity: f64,
}

/// Headline metrics of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Fraction of MPC episodes that reached the target (NaN, written `null`, when there are none).
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub success_rate: f64,
    /// Blocks minus distinct environments seen (0 is ideal; negative means environments share
    /// a block).
    pub redundant_blocks: i64,
    /// How fast a remembered environment's block is re-engaged.
    pub switch_detection_steps: SwitchDetection,
}

/// Switch detection over the episodes that follow a change into a remembered environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SwitchDetection {
    /// One entry per such episode.
    pub episodes: Vec<SwitchEpisode>,
    /// Median of the detected steps; `None` when no episode qualifies or none detected.
    pub median: Option<f64>,
}

/// One episode after an environment change into a remembered environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SwitchEpisode {
    /// Episode index.
    pub episode: usize,
    /// Its environment.
    pub env: String,
    /// The block of that environment (majority env), if any.
    pub block: Option<usize>,
    /// First step from which that block is selected (for the rest of the episode); `None` if
    /// never.
    pub step: Option<usize>,
    /// First step at which that block is selected at all (it may hand over again later);
    /// `None` if never. Step 0 is chosen before any transition of the episode is seen.
    pub first_selected: Option<usize>,
}

/// A whole run folder in memory: the summary and every step.
#[derive(Clone, Debug, PartialEq)]
pub struct RunData {
    /// `summary.json`.
    pub summary: Summary,
    /// Names of the state's columns in `steps.csv` (the arm's `q1..qd3`).
    pub state_names: Vec<String>,
    /// `steps.csv`, in file order.
    pub steps: Vec<StepRecord>,
    /// `timing.json`, when the folder has one.
    pub timing: Option<RunTiming>,
    /// `calibration.json`, when the folder has one.
    pub calibration: Option<super::CalibrationStudy>,
}

impl RunData {
    /// The steps of episode `episode`, in file order.
    pub fn episode_steps(&self, episode: usize) -> impl Iterator<Item = &StepRecord> {
        self.steps.iter().filter(move |s| s.episode == episode)
    }

    /// Number of block columns: the most log-likelihood entries in any step, or the memory's
    /// block count if larger.
    pub fn num_blocks(&self) -> usize {
        let from_steps = self
            .steps
            .iter()
            .map(|s| s.log_likelihoods.len().max(s.block + 1))
            .max()
            .unwrap_or(0);
        from_steps.max(self.summary.memory.blocks)
    }
}

fn default_dt_s() -> f64 {
    0.01
}

/// Writes `value` as pretty-printed JSON atomically; `what` names it in errors.
fn write_json<T: Serialize>(path: &Path, value: &T, what: &str) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| Error::Corrupt {
        path: path.to_path_buf(),
        reason: format!("cannot serialise the {what}: {e}"),
    })?;
    text.push('\n');
    atomic_write(path, text.as_bytes())
}

/// Reads JSON; a missing file is an I/O error naming it, bad JSON an [`Error::Corrupt`] naming
/// the file, line and column and `what` was expected.
fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Corrupt {
        path: path.to_path_buf(),
        reason: format!("not a mneme {what}: {e}"),
    })
}

/// Writes `summary.json` (pretty-printed) atomically.
pub fn write_summary(path: &Path, summary: &Summary) -> Result<()> {
    write_json(path, summary, "summary")
}

/// Reads `summary.json`; a missing file is an I/O error naming it, bad JSON a
/// [`Error::Corrupt`] naming the file, line and column.
pub fn read_summary(path: &Path) -> Result<Summary> {
    read_json(path, "run summary")
}

/// Writes `summary.json`, `steps.csv` and (when known) `calibration.json` and `timing.json`
/// into `dir` (which must exist).
pub fn save_run(dir: &Path, run: &RunData) -> Result<()> {
    write_summary(&dir.join(SUMMARY_FILE), &run.summary)?;
    write_steps_csv(&dir.join(STEPS_FILE), &run.state_names, &run.steps)?;
    if let Some(study) = &run.calibration {
        write_json(
            &dir.join(super::CALIBRATION_FILE),
            study,
            "calibration study",
        )?;
    }
    match &run.timing {
        Some(timing) => write_json(&dir.join(TIMING_FILE), timing, "timing"),
        None => Ok(()),
    }
}

/// Loads a run folder: `summary.json` and `steps.csv`, checked against each other.
pub fn load_run(dir: &Path) -> Result<RunData> {
    if !dir.is_dir() {
        return Err(Error::io(
            dir,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "not a run folder (no such directory)",
            ),
        ));
    }
    let summary_path = dir.join(SUMMARY_FILE);
    let steps_path = dir.join(STEPS_FILE);
    let summary = read_summary(&summary_path)?;
    let StepsCsv { state_names, steps } = read_steps_csv(&steps_path)?;
    check_consistent(&summary, &steps, &summary_path, &steps_path)?;
    let timing_path = dir.join(TIMING_FILE);
    let timing = if timing_path.exists() {
        Some(read_json(&timing_path, "run timing")?)
    } else {
        None
    };
    let calibration_path = dir.join(super::CALIBRATION_FILE);
    let calibration = if calibration_path.exists() {
        Some(read_json(&calibration_path, "calibration study")?)
    } else {
        None
    };
    Ok(RunData {
        summary,
        state_names,
        steps,
        timing,
        calibration,
    })
}

/// The checks the report relies on: episodes numbered 0..n in order, every step's episode
/// present in the summary.
fn check_consistent(
    summary: &Summary,
    steps: &[StepRecord],
    summary_path: &Path,
    steps_path: &Path,
) -> Result<()> {
    if let Some((i, e)) = summary
        .episodes
        .iter()
        .enumerate()
        .find(|(i, e)| e.index != *i)
    {
        return Err(Error::Corrupt {
            path: summary_path.to_path_buf(),
            reason: format!("episodes[{i}] has index {}, expected {i}", e.index),
        });
    }
    if let Some(s) = steps.iter().find(|s| s.episode >= summary.episodes.len()) {
        return Err(Error::Corrupt {
            path: steps_path.to_path_buf(),
            reason: format!(
                "step {} of episode {} but the summary has {} episodes",
                s.step,
                s.episode,
                summary.episodes.len()
            ),
        });
    }
    Ok(())
}
