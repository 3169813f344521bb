//! The agent loop (DESIGN.md §1) as a library: a memory of world models, per-step selection of
//! the remembered dynamics, MPC over the selected model and the end-of-episode memory update,
//! driven from outside by any system that reports its state.
//!
//! The crate documentation opens with the loop on a system of one's own.

mod config;
mod exploration;
#[cfg(test)]
mod tests;

pub use config::AgentConfig;
pub use exploration::{ExplorationConfig, exploration_actions};

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use std::sync::Arc;

use crate::env::{Cost, EnvSpec, ModelInput};
use crate::error::{check_finite, check_len};
use crate::memory::{Decision, DecisionKind, Memory, Selector};
use crate::model::{Dataset, OffsetEstimator, Predictive};
use crate::plan::{EnsembleDynamics, Mpc, WorldDynamics};
use crate::{Error, Result};

/// Random stream `k` of the agent's seed (1 and 2 are left to the caller's environment and
/// goals, as the experiment uses them).
pub(crate) fn stream(seed: u64, k: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(k);
    rng
}

/// Training seed of the models made at the end of `episode`.
pub(crate) fn training_seed(seed: u64, episode: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (episode as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9)
}

/// Model input `x` and target `y = next - state` of one transition (original units).
fn transition(
    transform: &dyn ModelInput,
    state: &[f64],
    action: &[f64],
    next: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let sf: Vec<f32> = state.iter().map(|&v| v as f32).collect();
    let uf: Vec<f32> = action.iter().map(|&v| v as f32).collect();
    let mut x = vec![0.0f32; transform.input_dim()];
    transform.apply_batch(&sf, &uf, &mut x);
    (
        x.iter().map(|&v| f64::from(v)).collect(),
        next.iter().zip(state).map(|(a, b)| a - b).collect(),
    )
}

/// What the agent keeps within one episode.
struct EpisodeState {
    /// The blocks' windows; `None` while the memory is empty (the agent explores).
    selector: Option<Selector>,
    offset: OffsetEstimator,
    inputs: Vec<f64>,
    targets: Vec<f64>,
    /// The exploration actions of an episode that began with an empty memory, one per step.
    exploration: Vec<Vec<f64>>,
    /// Actions returned so far.
    acted: usize,
    /// Each block's window log-likelihood after the last observed transition, by block id.
    scores: Vec<Option<f64>>,
    /// The numerical faults met in the episode so far (`step N: block B skipped the step: ...`).
    faults: Vec<String>,
}

/// Logs a numerical fault as a warning and keeps it with the episode's `faults`.
fn record_fault(faults: &mut Vec<String>, fault: String) {
    tracing::warn!("{fault}");
    faults.push(fault);
}

/// The agent: a memory of world models, the per-step selector and the MPC planner, driven from
/// outside by [`Agent::act`], [`Agent::observe`] and [`Agent::end_episode`].
///
/// An episode begins with the first `act` or `observe` after [`Agent::new`] or
/// [`Agent::end_episode`]. While the memory is empty the agent explores (colored noise, see
/// [`ExplorationConfig`]); afterwards every step plans over the block whose window likelihood
/// is highest. Transitions may also be observed without asking for an action (demonstrations,
/// or exploration the caller drives).
pub struct Agent {
    config: AgentConfig,
    spec: EnvSpec,
    transform: Arc<dyn ModelInput>,
    cost: Box<dyn Cost + Send + Sync>,
    memory: Memory,
    mpc: Mpc,
    plan_rng: ChaCha8Rng,
    explore_rng: ChaCha8Rng,
    episode: usize,
    current: Option<EpisodeState>,
}

impl Agent {
    /// An agent with an empty memory for a system of `spec`'s dimensions and action bounds,
    /// seeing `(state, action)` through `transform` (an [`crate::env::InputTransform`] or any
    /// [`ModelInput`]) and planning to minimise `cost` (a
    /// [`crate::env::Task`], a [`crate::env::GoalCost`], a [`crate::env::FnCost`] or any
    /// [`Cost`]).
    pub fn new(
        config: AgentConfig,
        spec: &EnvSpec,
        transform: impl ModelInput + 'static,
        cost: impl Cost + Send + Sync + 'static,
    ) -> Result<Self> {
        let memory = Memory::new(config.memory.clone())?;
        Self::with_memory(config, spec, transform, cost, memory)
    }

    /// An agent that starts from `memory` (its own settings are the memory's; the config's
    /// `memory` table is replaced by them). The next episode is numbered after the memory's
    /// last.
    pub fn with_memory(
        mut config: AgentConfig,
        spec: &EnvSpec,
        transform: impl ModelInput + 'static,
        cost: impl Cost + Send + Sync + 'static,
        memory: Memory,
    ) -> Result<Self> {
        config.memory = memory.config().clone();
        config.validate()?;
        if transform.state_dim() != spec.state_dim || transform.action_dim() != spec.action_dim {
            return Err(Error::config(
                "agent",
                format!(
                    "the input transform is for {} state and {} action dimensions, the system \
                     has {} and {}",
                    transform.state_dim(),
                    transform.action_dim(),
                    spec.state_dim,
                    spec.action_dim
                ),
            ));
        }
        let mpc = Mpc::new(&config.mpc, spec)?;
        let episode = memory
            .blocks()
            .iter()
            .flat_map(|b| &b.history)
            .map(|e| e.episode + 1)
            .max()
            .unwrap_or(0);
        Ok(Self {
            plan_rng: stream(config.seed, 3),
            explore_rng: stream(config.seed, 4),
            config,
            spec: spec.clone(),
            transform: Arc::new(transform),
            cost: Box::new(cost),
            memory,
            mpc,
            episode,
            current: None,
        })
    }

    /// Loads the memory saved by [`Agent::save`] (or `mneme run`) from `dir`.
    pub fn load(
        config: AgentConfig,
        spec: &EnvSpec,
        transform: impl ModelInput + 'static,
        cost: impl Cost + Send + Sync + 'static,
        dir: &Path,
    ) -> Result<Self> {
        Self::with_memory(config, spec, transform, cost, Memory::load(dir)?)
    }

    /// Saves the memory to `dir` (the on-disk format of `mneme memory`).
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.memory.save(dir)
    }

    /// The memory.
    pub fn memory(&self) -> &Memory {
        &self.memory
    }

    /// The memory, giving up the agent.
    pub fn into_memory(self) -> Memory {
        self.memory
    }

    /// The settings.
    pub fn config(&self) -> &AgentConfig {
        &self.config
    }

    /// The index of the current (or next) episode.
    pub fn episode(&self) -> usize {
        self.episode
    }

    /// The block that drives the next action; `None` while the memory is empty (or while the
    /// `cusum` detector's new-dynamics hypothesis drives).
    pub fn selected_block(&self) -> Option<usize> {
        match &self.current {
            Some(EpisodeState {
                selector: Some(s), ..
            }) => s.selected(),
            Some(_) => None,
            None => self.memory.last_used(),
        }
    }

    /// The agent's planning and exploration streams, for a checkpoint between episodes.
    pub(crate) fn streams_mut(&mut self) -> [&mut ChaCha8Rng; 2] {
        [&mut self.plan_rng, &mut self.explore_rng]
    }

    /// The numerical faults met in the episode in progress (`step N: block B skipped the step:
    /// why`), each also logged as a warning; empty before it begins.
    pub fn faults(&self) -> &[String] {
        self.current.as_ref().map_or(&[], |c| &c.faults)
    }

    /// Whether the episode in progress explores (the memory was empty when it began); before
    /// an episode begins, whether the next one would.
    pub fn exploring(&self) -> bool {
        match &self.current {
            Some(cur) => cur.selector.is_none(),
            None => self.memory.blocks().is_empty(),
        }
    }

    /// Each block's window log-likelihood (nats, original units) after the last observed
    /// transition, indexed by block id (`None` for ids without a block); empty before the
    /// episode's first transition and while exploring.
    pub fn scores(&self) -> &[Option<f64>] {
        self.current.as_ref().map_or(&[], |c| &c.scores)
    }

    /// Transitions observed in the current episode.
    pub fn transitions(&self) -> usize {
        self.current
            .as_ref()
            .map_or(0, |c| c.targets.len() / self.spec.state_dim.max(1))
    }

    /// The episode in progress, begun now when there is none (its selector over `memory`'s
    /// blocks, the planner's warm start forgotten). Takes the agent's fields apart so that the
    /// caller keeps the others.
    fn episode_state<'a>(
        current: &'a mut Option<EpisodeState>,
        memory: &Memory,
        config: &AgentConfig,
        mpc: &mut Mpc,
    ) -> Result<&'a mut EpisodeState> {
        match current {
            Some(cur) => Ok(cur),
            None => {
                let selector = if memory.blocks().is_empty() {
                    None
                } else {
                    let threads = config.mpc.rollout.resolved_threads();
                    let mut s = Selector::new(memory)?.with_threads(threads);
                    if config.adapt_in_episode {
                        s = s.with_adaptation(memory)?;
                    }
                    Some(s)
                };
                mpc.reset();
                Ok(current.insert(EpisodeState {
                    selector,
                    offset: OffsetEstimator::new(config.offset_window),
                    inputs: Vec::new(),
                    targets: Vec::new(),
                    exploration: Vec::new(),
                    acted: 0,
                    scores: Vec::new(),
                    faults: Vec::new(),
                }))
            }
        }
    }

    /// The action to apply in `state` (length `state_dim`) towards `goal` (the cost's goal
    /// vector; empty for a cost without one): an exploration action while the memory is empty,
    /// else the first action of the plan over the selected block's model.
    pub fn act(&mut self, state: &[f64], goal: &[f64]) -> Result<Vec<f64>> {
        check_len("agent state", self.spec.state_dim, state.len())?;
        check_finite("agent state", state)?;
        check_len("agent goal", self.cost.goal_dim(), goal.len())?;
        check_finite("agent goal", goal)?;
        let Self {
            current,
            memory,
            mpc,
            config,
            transform,
            cost,
            plan_rng,
            explore_rng,
            spec,
            episode,
        } = self;
        let cur = Self::episode_state(current, memory, config, mpc)?;
        let Some(selector) = &mut cur.selector else {
            if cur.acted >= cur.exploration.len() {
                cur.exploration.extend(exploration_actions(
                    &config.exploration,
                    spec,
                    explore_rng,
                )?);
            }
            cur.acted += 1;
            return Ok(cur.exploration[cur.acted - 1].clone());
        };
        if let Some(block) = selector.selected() {
            memory.mark_used(block, *episode)?;
        }
        let (block, predictive) = selector.planning(memory)?;
        let planned = (|| {
            let offset = if config.offset_window > 0 {
                Some(cur.offset.offset_under(&predictive)?)
            } else {
                None
            };
            let transform = Arc::clone(transform);
            let noise = config.rollout_noise;
            let u = match &predictive {
                Predictive::Bayesian(model) => {
                    let mut dynamics = WorldDynamics::with_shared(model, transform, noise)?;
                    if let Some(offset) = &offset {
                        dynamics.set_output_offset(offset)?;
                    }
                    mpc.act(&mut dynamics, &**cost, state, goal, plan_rng)?
                }
                Predictive::Ensemble(members) => {
                    let mut dynamics = EnsembleDynamics::new(members, transform, noise)?;
                    if let Some(offset) = &offset {
                        dynamics.set_output_offset(offset)?;
                    }
                    mpc.act(&mut dynamics, &**cost, state, goal, plan_rng)?
                }
            }
            .to_vec();
            if mpc.planner().cost() >= crate::plan::NON_FINITE_COST {
                return Err(Error::non_finite("the cost of every planned sample"));
            }
            Ok(u)
        })();
        let u = match planned {
            Ok(u) => u,
            // A model whose predictions are not finite here: the centre of the action bounds
            // is sent, the planner's warm start is dropped, and the fault is recorded.
            Err(e) if e.is_numerical() => {
                record_fault(
                    &mut cur.faults,
                    format!(
                        "step {}: planning over {} failed ({e}); the centre of the action bounds \
                     was sent",
                        cur.acted + 1,
                        block.map_or("new dynamics".to_string(), |b| format!("block {b}"))
                    ),
                );
                mpc.reset();
                spec.action_low
                    .iter()
                    .zip(&spec.action_high)
                    .map(|(lo, hi)| 0.5 * (lo + hi))
                    .collect()
            }
            Err(e) => return Err(e),
        };
        cur.acted += 1;
        Ok(u)
    }

    /// Records the transition `state --action--> next_state`: every block's window (and, when
    /// adapting, its conditioned last layer) takes it, the selection is revised, and it joins
    /// the episode's data.
    pub fn observe(&mut self, state: &[f64], action: &[f64], next_state: &[f64]) -> Result<()> {
        let (p, a) = (self.spec.state_dim, self.spec.action_dim);
        check_len("observed state", p, state.len())?;
        check_len("observed action", a, action.len())?;
        check_len("observed next state", p, next_state.len())?;
        check_finite("observed state", state)?;
        check_finite("observed action", action)?;
        check_finite("observed next state", next_state)?;
        let (x, y) = transition(&*self.transform, state, action, next_state);
        let Self {
            current,
            memory,
            config,
            mpc,
            ..
        } = self;
        let cur = Self::episode_state(current, memory, config, mpc)?;
        if let Some(selector) = &mut cur.selector {
            let scores = selector.observe(memory, &x, &y)?;
            cur.offset.push(&x, &y);
            cur.scores = vec![None; memory.next_id()];
            for (id, score) in selector.block_ids().zip(scores) {
                match score {
                    Ok(ll) => cur.scores[id] = Some(ll),
                    Err(fault) => {
                        let step = cur.targets.len() / p + 1;
                        record_fault(&mut cur.faults, format!("step {step}: {fault}"));
                    }
                }
            }
        }
        cur.inputs.extend(x);
        cur.targets.extend(y);
        Ok(())
    }

    /// Ends the episode: the memory merges its transitions into the block the merge test
    /// accepts, or inserts them as a new block (always, while the memory is empty). With
    /// `memory.change_detection = "cusum"` the hypothesis CUSUM holds active decides instead.
    pub fn end_episode(&mut self) -> Result<Decision> {
        let verdict = self
            .current
            .as_ref()
            .and_then(|c| c.selector.as_ref())
            .and_then(Selector::verdict);
        match verdict {
            Some((block, reason)) => self.finish(|memory, data, episode, seed| {
                memory.end_episode_chosen(data, episode, seed, block, reason)
            }),
            None => {
                self.finish(|memory, data, episode, seed| memory.end_episode(data, episode, seed))
            }
        }
    }

    /// [`Agent::end_episode`] told the episode's dynamics: merge into block `same_as`, or
    /// insert when `None` (the known-environment baseline; every test is still run and
    /// recorded).
    pub fn end_episode_known(&mut self, same_as: Option<usize>) -> Result<Decision> {
        self.finish(|memory, data, episode, seed| {
            memory.end_episode_known(data, episode, seed, same_as)
        })
    }

    /// [`Agent::end_episode`] as the latest-model baseline: block `block`'s data and model are
    /// replaced by this episode's (every test still run and recorded); `None` inserts.
    pub fn end_episode_replacing(&mut self, block: Option<usize>) -> Result<Decision> {
        self.finish(|memory, data, episode, seed| {
            memory.end_episode_replacing(data, episode, seed, block)
        })
    }

    fn finish(
        &mut self,
        update: impl FnOnce(&mut Memory, Dataset, usize, u64) -> Result<Decision>,
    ) -> Result<Decision> {
        let cur = self
            .current
            .take()
            .filter(|c| !c.targets.is_empty())
            .ok_or_else(|| Error::OutOfOrder {
                what: "end_episode with no transition observed in the episode".into(),
            })?;
        let data = Dataset::new(
            cur.inputs,
            cur.targets,
            self.transform.input_dim(),
            self.spec.state_dim,
        )?;
        let (episode, seed) = (self.episode, training_seed(self.config.seed, self.episode));
        let decision = if self.memory.blocks().is_empty() {
            let id = self.memory.insert(data, episode, seed)?;
            Decision {
                action: DecisionKind::Inserted,
                block: id,
                tests: Vec::new(),
                reason: "the memory was empty".into(),
                absorbed: Vec::new(),
            }
        } else {
            update(&mut self.memory, data, episode, seed)?
        };
        self.episode += 1;
        Ok(decision)
    }
}
