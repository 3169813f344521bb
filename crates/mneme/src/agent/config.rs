//! The agent's settings, one struct (the experiment's TOML holds the same keys at its top level).

use serde::{Deserialize, Serialize};

use super::ExplorationConfig;
use crate::memory::MemoryConfig;
use crate::plan::{MpcSettings, RolloutNoise};
use crate::{Error, Result};

/// Settings of an [`Agent`](super::Agent).
///
/// ```
/// let cfg = mneme::agent::AgentConfig::default();
/// assert!(cfg.validate().is_ok());
/// assert!(cfg.adapt_in_episode);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    /// The one seed of the agent's planning and exploration streams and of its models' training
    /// (any value; default 0). Same seed, same actions.
    pub seed: u64,
    /// Actions while the memory is empty.
    pub exploration: ExplorationConfig,
    /// iCEM and rollouts.
    pub mpc: MpcSettings,
    /// What the world model samples in rollouts (default `full`: a weight sample per particle and
    /// aleatoric noise every step).
    pub rollout_noise: RolloutNoise,
    /// Offset-free MPC: transitions of the episode whose mean residual under the driving
    /// block is added to every predicted step (see [`crate::model::OffsetEstimator`]); a count
    /// of transitions, 0 = off, default 5 (docs/EXPERIMENTS.md, "Offset-free MPC").
    pub offset_window: usize,
    /// Adapt within each episode: every block's Bayesian last layer is conditioned, in closed
    /// form, on the episode's transitions so far ([`crate::model::WorldModel::condition`]), and
    /// the selected block plans with its conditioned model; selection and the memory use the
    /// blocks as stored. Default on (docs/EXPERIMENTS.md, "In-episode adaptation"); must be
    /// off for an ensemble memory (`memory.ensemble` > 1), which has no last layer to condition.
    pub adapt_in_episode: bool,
    /// Memory development and the models' architecture and training.
    pub memory: MemoryConfig,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            exploration: ExplorationConfig::default(),
            mpc: MpcSettings::default(),
            rollout_noise: RolloutNoise::default(),
            offset_window: 5,
            adapt_in_episode: true,
            memory: MemoryConfig::default(),
        }
    }
}

impl AgentConfig {
    /// Parses TOML text (the keys of this struct; every table optional, unknown keys are
    /// errors; `source_name` labels errors) and validates it.
    ///
    /// ```
    /// let cfg = mneme::agent::AgentConfig::from_toml("seed = 3\n[memory]\nwindow = 4\n", "agent.toml")?;
    /// assert_eq!((cfg.seed, cfg.memory.window), (3, 4));
    /// let err = mneme::agent::AgentConfig::from_toml("sed = 3", "agent.toml").unwrap_err();
    /// assert!(err.to_string().starts_with("agent.toml:1: `sed = 3`: unknown field `sed`"));
    /// # Ok::<(), mneme::Error>(())
    /// ```
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self> {
        crate::io::parse_config(text, source_name, Self::validate)
    }

    /// Checks the exploration and memory settings (the planner's are checked against the
    /// system's action bounds when the agent is made).
    pub fn validate(&self) -> Result<()> {
        self.exploration.validate()?;
        self.memory.validate()?;
        if self.adapt_in_episode && self.memory.ensemble > 1 {
            return Err(Error::config(
                "adapt_in_episode",
                format!(
                    "conditions each block's Bayesian last layer, which an ensemble memory \
                     (memory.ensemble = {}) does not use: set adapt_in_episode = false",
                    self.memory.ensemble
                ),
            ));
        }
        Ok(())
    }
}
