//! The experiment's configuration: one TOML file (every table optional), validated once.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::agent::AgentConfig;
pub use crate::agent::ExplorationConfig;
use crate::env::arm::reach::ReachConfig;
use crate::env::arm::{ArmConfig, Variant};
use crate::memory::{ChangeDetection, MemoryConfig, WindowLikelihood};
use crate::plan::{MpcSettings, RolloutNoise};
use crate::{Error, Result};

/// How the environment changes from episode to episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleKind {
    /// The seed paper's Fig. 1 sequence extended to all four variants with revisits:
    /// `e1 e1 e1 e2 e2 e2 e1 e3 e3 e3 e1 e4 e4 e4 e2 e3 e4 e1` (episode 0 explores e1; e1 is
    /// learnt in episodes 1-2, the switch to e2 makes a new block in 3-5, e1 returns in 6, then
    /// e3 and e4 the same way, and every variant is revisited at the end).
    #[default]
    Paper,
    /// Stays of `min_stay..=max_stay` episodes in variants drawn uniformly (never the same twice
    /// in a row), `episodes` long, from the experiment seed.
    Random,
    /// Exactly `envs`.
    Explicit,
}

/// `[schedule]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Which schedule.
    pub kind: ScheduleKind,
    /// The episodes' environments when `kind = "explicit"` (episode 0 uses the first).
    pub envs: Vec<Variant>,
    /// Episodes of a random schedule.
    pub episodes: usize,
    /// Shortest stay in one variant of a random schedule.
    pub min_stay: usize,
    /// Longest stay in one variant of a random schedule.
    pub max_stay: usize,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            kind: ScheduleKind::Paper,
            envs: Vec::new(),
            episodes: 20,
            min_stay: 2,
            max_stay: 4,
        }
    }
}

/// The default schedule (see [`ScheduleKind::Paper`]).
pub const PAPER_SCHEDULE: [Variant; 18] = {
    use Variant::{E1, E2, E3, E4};
    [
        E1, E1, E1, E2, E2, E2, E1, E3, E3, E3, E1, E4, E4, E4, E2, E3, E4, E1,
    ]
};

impl ScheduleConfig {
    /// The environment of every episode.
    pub fn resolve(&self, seed: u64) -> Result<Vec<Variant>> {
        let envs = match self.kind {
            ScheduleKind::Paper => PAPER_SCHEDULE.to_vec(),
            ScheduleKind::Explicit => self.envs.clone(),
            ScheduleKind::Random => {
                if self.min_stay == 0 || self.max_stay < self.min_stay {
                    return Err(Error::config(
                        "schedule.min_stay",
                        "need 1 <= min_stay <= max_stay",
                    ));
                }
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5c4e_d01e);
                let mut out: Vec<Variant> = Vec::with_capacity(self.episodes);
                while out.len() < self.episodes {
                    let choices: Vec<Variant> = Variant::ALL
                        .into_iter()
                        .filter(|v| Some(v) != out.last())
                        .collect();
                    let v = choices[rng.random_range(0..choices.len())];
                    let stay = rng.random_range(self.min_stay..=self.max_stay);
                    out.extend(std::iter::repeat_n(v, stay));
                }
                out.truncate(self.episodes);
                out
            }
        };
        if envs.len() < 2 {
            return Err(Error::config(
                "schedule",
                format!(
                    "needs at least 2 episodes (exploration + one MPC episode), got {}",
                    envs.len()
                ),
            ));
        }
        Ok(envs)
    }
}

/// How the end-of-episode memory update decides between merging and inserting.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MergeBy {
    /// The bidirectional chi^2 test (DESIGN.md §4; `memory.merge_test` picks the variant).
    #[default]
    Test,
    /// Baseline: merge into the block of the episode's true environment, insert on a first
    /// visit. It reads the label the agent is never given, so it bounds what memory development
    /// can achieve (every test is still run and recorded, to show what it would have decided).
    KnownEnv,
}

/// Which agent drives the MPC episodes (`agent = "..."`): the method, or a baseline run on the
/// identical episodes (the same environments, targets, start states and exploration, all from
/// the run's seed) for comparison.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    /// The method: the memory of blocks, per-step selection, merging by `merge_by`.
    #[default]
    Memory,
    /// MPC over the true simulator of the episode's environment: an upper bound for control.
    /// The memory still develops from the transitions (its decisions are recorded), but plans
    /// never use it.
    OracleDynamics,
    /// One model, refitted on all transitions so far after every episode: no memory.
    SingleModel,
    /// One model, fitted on the last episode's transitions only.
    LatestModel,
    /// The method, selecting by the product of per-step predictives instead of the joint
    /// window (`memory.window_likelihood = "independent"`).
    IndependentWindow,
    /// The method, selecting by the aleatoric term alone
    /// (`memory.window_likelihood = "aleatoric_only"`).
    AleatoricOnly,
    /// The method, selecting by the epistemic term alone
    /// (`memory.window_likelihood = "epistemic_only"`).
    EpistemicOnly,
    /// The memory with MBCD's CUSUM change detection instead of the window argmax and the
    /// merge test (`memory.change_detection = "cusum"`).
    Cusum,
    /// The memory with a PETS-style probabilistic ensemble of [`ENSEMBLE_MEMBERS`] networks per
    /// block in place of the Bayesian last layer (`memory.ensemble = 5`, and no in-episode
    /// adaptation, which conditions that layer): windows scored by the members'
    /// moment-matched Gaussian, plans by trajectory sampling over the members.
    EnsembleMemory,
}

/// Networks per block of the `ensemble_memory` agent: PETS' ensemble size (Chua et al. 2018).
pub const ENSEMBLE_MEMBERS: usize = 5;

impl AgentKind {
    /// Every agent, the method first.
    pub const ALL: [AgentKind; 9] = [
        Self::Memory,
        Self::OracleDynamics,
        Self::SingleModel,
        Self::LatestModel,
        Self::IndependentWindow,
        Self::AleatoricOnly,
        Self::EpistemicOnly,
        Self::Cusum,
        Self::EnsembleMemory,
    ];

    /// The name `agent = "..."` takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Memory => "memory",
            Self::OracleDynamics => "oracle_dynamics",
            Self::SingleModel => "single_model",
            Self::LatestModel => "latest_model",
            Self::IndependentWindow => "independent_window",
            Self::AleatoricOnly => "aleatoric_only",
            Self::EpistemicOnly => "epistemic_only",
            Self::Cusum => "cusum",
            Self::EnsembleMemory => "ensemble_memory",
        }
    }

    /// The memory settings this agent runs with: `configured`, with the ablations' window
    /// likelihood, CUSUM's change detection or the ensemble's size in place of the configured
    /// one.
    fn memory(self, configured: &MemoryConfig) -> MemoryConfig {
        let mut m = configured.clone();
        match self {
            Self::IndependentWindow => m.window_likelihood = WindowLikelihood::Independent,
            Self::AleatoricOnly => m.window_likelihood = WindowLikelihood::AleatoricOnly,
            Self::EpistemicOnly => m.window_likelihood = WindowLikelihood::EpistemicOnly,
            Self::Cusum => m.change_detection = ChangeDetection::Cusum,
            Self::EnsembleMemory => m.ensemble = ENSEMBLE_MEMBERS,
            _ => {}
        }
        m
    }
}

impl std::str::FromStr for AgentKind {
    type Err = Error;

    /// The agent named `name` (as in `agent = "..."`).
    fn from_str(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
                Error::config(
                    "agent",
                    format!(
                        "unknown agent {name:?}; expected one of {}",
                        names.join(", ")
                    ),
                )
            })
    }
}

/// The whole experiment: the arm, its targets and the schedule, and the agent's settings
/// ([`AgentConfig`], the same keys at the top level; [`ExperimentConfig::agent`] gathers them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The one seed; every random stream of the run is derived from it.
    pub seed: u64,
    /// Episode schedule.
    pub schedule: ScheduleConfig,
    /// The arm (its `variant` is ignored: the schedule sets it each episode).
    pub arm: ArmConfig,
    /// The reaching task (targets, cost, success radius, episode length).
    pub task: ReachConfig,
    /// Episode 0 ([`AgentConfig::exploration`]).
    pub exploration: ExplorationConfig,
    /// [`AgentConfig::mpc`].
    pub mpc: MpcSettings,
    /// [`AgentConfig::rollout_noise`].
    pub rollout_noise: RolloutNoise,
    /// [`AgentConfig::offset_window`].
    pub offset_window: usize,
    /// [`AgentConfig::adapt_in_episode`].
    pub adapt_in_episode: bool,
    /// [`AgentConfig::memory`].
    pub memory: MemoryConfig,
    /// Merge decisions by the test (the method) or by the true environment (a baseline).
    pub merge_by: MergeBy,
    /// The agent: the method (`memory`, default), a baseline (`oracle_dynamics`,
    /// `single_model`, `latest_model`; they ignore `merge_by`) or an ablation of the
    /// selection (`independent_window`, `aleatoric_only`, `epistemic_only`: they override
    /// `memory.window_likelihood`; `cusum` overrides `memory.change_detection`), or the
    /// PETS-style ensemble memory (`ensemble_memory`: overrides `memory.ensemble` and turns
    /// `adapt_in_episode` off).
    #[serde(rename = "agent")]
    pub agent_kind: AgentKind,
}

// The agent's defaults are AgentConfig's: the experiment holds the same keys at its top level.
impl Default for ExperimentConfig {
    fn default() -> Self {
        let agent = AgentConfig::default();
        Self {
            seed: agent.seed,
            schedule: ScheduleConfig::default(),
            arm: ArmConfig::default(),
            task: ReachConfig::default(),
            exploration: agent.exploration,
            mpc: agent.mpc,
            rollout_noise: agent.rollout_noise,
            offset_window: agent.offset_window,
            adapt_in_episode: agent.adapt_in_episode,
            memory: agent.memory,
            merge_by: MergeBy::default(),
            agent_kind: AgentKind::default(),
        }
    }
}

impl ExperimentConfig {
    /// Parses TOML (unknown keys are errors naming them) and validates.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self> {
        crate::io::parse_config(text, source_name, Self::validate)
    }

    /// The resolved configuration as TOML (what a run folder keeps to rerun it exactly).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self)
            .map_err(|e| Error::config("experiment", format!("cannot write TOML: {e}")))
    }

    /// The agent's settings: the seed, exploration, planner, rollout noise, offset window,
    /// adaptation and memory of this experiment, as the agent kind overrides them.
    pub fn agent(&self) -> AgentConfig {
        AgentConfig {
            seed: self.seed,
            exploration: self.exploration.clone(),
            mpc: self.mpc.clone(),
            rollout_noise: self.rollout_noise,
            offset_window: self.offset_window,
            adapt_in_episode: self.adapt_in_episode && self.agent_kind != AgentKind::EnsembleMemory,
            memory: self.agent_kind.memory(&self.memory),
        }
    }

    /// Validates every part.
    pub fn validate(&self) -> Result<()> {
        self.arm.validate()?;
        crate::env::arm::reach::ReachingTask::new(self.task.clone(), &self.arm.effective_params())?;
        let arm = crate::env::arm::Arm3::new(self.arm.clone())?;
        crate::plan::Mpc::new(&self.mpc, crate::env::Env::spec(&arm))?;
        self.agent().validate()?;
        self.schedule.resolve(self.seed).map(|_| ())
    }
}
