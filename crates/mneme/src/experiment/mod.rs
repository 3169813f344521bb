//! The paper's experiment end to end (DESIGN.md §1, §6): the agent meets the arm in a sequence
//! of episodes whose environment changes without notice, develops its memory and controls the
//! arm with MPC over the selected model.

mod calibrate;
mod checkpoint;
mod config;
mod folder;
mod metrics;
mod runner;

pub use calibrate::calibration_study;
pub use config::{
    AgentKind, ENSEMBLE_MEMBERS, ExperimentConfig, ExplorationConfig, MergeBy, PAPER_SCHEDULE,
    ScheduleConfig, ScheduleKind,
};
pub use folder::{CONFIG_FILE, MEMORY_DIR, default_run_dir, write_run_folder};
pub use metrics::{EpisodeRecord, RunInfo, summarise};
pub use runner::{CALIBRATION_FIT_EPISODES, Progress, RunOutput, run, run_checkpointed};
#[cfg(test)]
mod tests;
