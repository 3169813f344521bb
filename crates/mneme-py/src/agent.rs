//! `mneme.Agent`: the agent loop of `mneme::agent::Agent` driven from a Python loop.

use mneme::agent::AgentConfig;
use mneme::env::{EnvSpec, InputTransform};
use mneme::memory::Decision;
use numpy::{AllowTypeChange, PyArray1, PyArrayLike1};
use pyo3::prelude::*;

use crate::array::{out1, vector};
use crate::config::parse_config;
use crate::cost::{ErrorSlot, Goal, planner_cost, take_error};
use crate::memory::Memory;
use crate::{MnemeError, to_py, to_python};

/// A new agent, or one that starts from `memory`.
fn build(
    config: AgentConfig,
    spec: &EnvSpec,
    transform: InputTransform,
    cost: impl mneme::env::Cost + Send + Sync + 'static,
    memory: Option<mneme::memory::Memory>,
) -> mneme::Result<mneme::agent::Agent> {
    match memory {
        Some(m) => mneme::agent::Agent::with_memory(config, spec, transform, cost, m),
        None => mneme::agent::Agent::new(config, spec, transform, cost),
    }
}

/// The spec of a system driven from Python, checked: `what` names the caller in errors.
pub(crate) fn python_spec(
    what: &str,
    observation_dim: usize,
    action_dim: usize,
    action_low: PyArrayLike1<'_, f64, AllowTypeChange>,
    action_high: PyArrayLike1<'_, f64, AllowTypeChange>,
    angle_dims: Vec<usize>,
) -> PyResult<EnvSpec> {
    if observation_dim == 0 || action_dim == 0 {
        return Err(MnemeError::new_err(format!(
            "{what}: observation_dim and action_dim must be >= 1, got {observation_dim} and {action_dim}"
        )));
    }
    if let Some(&d) = angle_dims.iter().find(|&&d| d >= observation_dim) {
        return Err(MnemeError::new_err(format!(
            "{what}: angle dimension {d} is outside the observation's {observation_dim}"
        )));
    }
    Ok(EnvSpec {
        name: "python".into(),
        state_dim: observation_dim,
        action_dim,
        action_low: vector("action_low", action_low, Some(action_dim))?,
        action_high: vector("action_high", action_high, Some(action_dim))?,
        // Nothing the planner or the agent computes reads the control period (only run
        // records do).
        dt: 1.0,
        angle_dims,
    })
}

/// The default settings as a dict (the keys `config` accepts).
#[pyfunction]
pub fn default_config(py: Python<'_>) -> PyResult<Py<PyAny>> {
    to_python(py, &AgentConfig::default())
}

/// The agent: a memory of world models, per-step selection of the remembered dynamics, MPC
/// over the selected model, and the end-of-episode memory update.
///
/// Drive it with `act(obs)`, `observe(obs, action, next_obs)` after every step, and
/// `end_episode()` at the end of each episode. While the memory is empty it explores.
#[pyclass(module = "mneme._mneme")]
pub struct Agent {
    inner: mneme::agent::Agent,
    goal: Goal,
    /// The callable cost's first error in the current `act`, if the cost is a callable.
    cost_error: Option<ErrorSlot>,
    last_decision: Option<Decision>,
    /// The numerical faults of the last finished episode.
    last_faults: Vec<String>,
    observation_dim: usize,
    /// Seconds the library spent in the last `act` (planning only, no binding overhead).
    last_act_s: f64,
}

#[pymethods]
impl Agent {
    #[new]
    #[pyo3(signature = (observation_dim, action_dim, action_low, action_high, cost, *, config = None, seed = None, angle_dims = None, memory = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        observation_dim: usize,
        action_dim: usize,
        action_low: PyArrayLike1<'_, f64, AllowTypeChange>,
        action_high: PyArrayLike1<'_, f64, AllowTypeChange>,
        cost: &Bound<'_, PyAny>,
        config: Option<&Bound<'_, PyAny>>,
        seed: Option<u64>,
        angle_dims: Option<Vec<usize>>,
        memory: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let mut config: AgentConfig = parse_config(
            py,
            config,
            "agent config",
            AgentConfig::from_toml,
            AgentConfig::validate,
        )?;
        if let Some(seed) = seed {
            config.seed = seed;
        }
        let spec = python_spec(
            "agent",
            observation_dim,
            action_dim,
            action_low,
            action_high,
            angle_dims.unwrap_or_default(),
        )?;
        let transform = InputTransform::new(&spec);
        let memory = match memory.filter(|m| !m.is_none()) {
            None => None,
            Some(m) => Some(match m.cast::<Memory>() {
                Ok(m) => m.borrow().inner.clone(),
                Err(_) => {
                    let path: std::path::PathBuf = m.extract().map_err(|_| {
                        MnemeError::new_err("agent: memory must be a mneme.Memory or a folder path")
                    })?;
                    mneme::memory::Memory::load(&path).map_err(to_py)?
                }
            }),
        };
        let (cost, goal) = planner_cost("agent", cost, observation_dim, action_dim)?;
        let cost_error = cost.error_slot();
        if cost.needs_one_chunk() {
            config.mpc.rollout.num_chunks = 1;
        }
        let inner = build(config, &spec, transform, cost, memory).map_err(to_py)?;
        Ok(Self {
            inner,
            goal,
            cost_error,
            last_decision: None,
            last_faults: Vec::new(),
            observation_dim,
            last_act_s: 0.0,
        })
    }

    /// The action for observation `obs` (`observation_dim` values): an exploration action
    /// while the memory is empty, else the first action of the plan over the selected
    /// block's model. `goal` overrides the cost's goal for this step.
    #[pyo3(signature = (obs, goal = None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyArrayLike1<'py, f64, AllowTypeChange>,
        goal: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let obs = vector("observation", obs, Some(self.observation_dim))?;
        let goal = self.goal.resolve(&obs, goal)?;
        let inner = &mut self.inner;
        let (result, seconds) = py.detach(|| {
            let clock = std::time::Instant::now();
            let result = inner.act(&obs, &goal);
            (result, clock.elapsed().as_secs_f64())
        });
        self.last_act_s = seconds;
        if let Some(e) = self.cost_error.as_ref().and_then(take_error) {
            return Err(e);
        }
        Ok(out1(py, result.map_err(to_py)?))
    }

    /// Records the transition `obs --action--> next_obs` (call after every step, also for
    /// actions the agent did not choose).
    fn observe(
        &mut self,
        py: Python<'_>,
        obs: PyArrayLike1<'_, f64, AllowTypeChange>,
        action: PyArrayLike1<'_, f64, AllowTypeChange>,
        next_obs: PyArrayLike1<'_, f64, AllowTypeChange>,
    ) -> PyResult<()> {
        let p = Some(self.observation_dim);
        let (s, u, n) = (
            vector("observation", obs, p)?,
            vector("action", action, None)?,
            vector("next observation", next_obs, p)?,
        );
        let inner = &mut self.inner;
        py.detach(|| inner.observe(&s, &u, &n)).map_err(to_py)
    }

    /// Ends the episode and returns the memory's decision: a dict with `action` (`"merged"`
    /// or `"inserted"`), `block`, `reason`, `tests` (the test against every block),
    /// `faults` (the numerical faults met in the episode: blocks that skipped a step) and,
    /// when `memory.consolidate` absorbed a block after the decision, `absorbed` (`block`,
    /// `into`, `reason`).
    fn end_episode(&mut self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let inner = &mut self.inner;
        let faults = inner.faults().to_vec();
        let decision = py.detach(|| inner.end_episode()).map_err(to_py)?;
        let out = to_python(py, &decision)?;
        out.bind(py).set_item("faults", faults.clone())?;
        self.last_decision = Some(decision);
        self.last_faults = faults;
        Ok(out)
    }

    /// A copy of the memory (its blocks and their episodes; `save` writes it).
    #[getter]
    fn memory(&self) -> Memory {
        Memory {
            inner: self.inner.memory().clone(),
        }
    }

    /// Saves the memory to folder `path` (the format of `mneme memory`; never half-written).
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(to_py)
    }

    /// The block that drives the next action; `None` while the memory is empty (or while the
    /// `cusum` detector's new-dynamics hypothesis drives).
    #[getter]
    fn selected_block(&self) -> Option<usize> {
        self.inner.selected_block()
    }

    /// Each block's window log-likelihood (nats) after the last observed transition, by
    /// block id (`None` for ids without a block).
    #[getter]
    fn scores(&self) -> Vec<Option<f64>> {
        self.inner.scores().to_vec()
    }

    /// Seconds the Rust library spent in the last `act` (the plan itself, without converting
    /// arrays or crossing into Python): compare with the call's wall time to see the binding's
    /// overhead.
    #[getter]
    fn last_act_seconds(&self) -> f64 {
        self.last_act_s
    }

    /// The index of the current (or next) episode.
    #[getter]
    fn episode(&self) -> usize {
        self.inner.episode()
    }

    /// Transitions observed in the current episode.
    #[getter]
    fn transitions(&self) -> usize {
        self.inner.transitions()
    }

    /// The settings in use, as a dict.
    #[getter]
    fn config(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, self.inner.config())
    }

    fn __repr__(&self) -> String {
        format!(
            "Agent(observation_dim={}, blocks={}, episode={})",
            self.observation_dim,
            self.inner.memory().blocks().len(),
            self.inner.episode()
        )
    }
}

impl Agent {
    /// The agent's library object.
    pub(crate) fn inner(&self) -> &mneme::agent::Agent {
        &self.inner
    }

    /// The decision of the last `end_episode`.
    pub(crate) fn last_decision(&self) -> Option<&Decision> {
        self.last_decision.as_ref()
    }

    /// The numerical faults of the last finished episode.
    pub(crate) fn last_faults(&self) -> &[String] {
        &self.last_faults
    }
}
