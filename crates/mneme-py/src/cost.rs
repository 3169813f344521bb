//! The planner's cost from Python: the built-in goal cost, or a callable over the whole
//! population's predicted states and actions.

use std::sync::{Arc, Mutex};

use mneme::env::Cost;
use numpy::{AllowTypeChange, PyArray1, PyArrayLike1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::array::vector;
use crate::{MnemeError, to_py};

/// The first Python error raised inside a planner callback, kept until the planner returns.
pub(crate) type ErrorSlot = Arc<Mutex<Option<PyErr>>>;

/// Takes the error `slot` holds, if any.
pub(crate) fn take_error(slot: &ErrorSlot) -> Option<PyErr> {
    slot.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// Keeps `e` in `slot` unless an earlier error is already there.
pub(crate) fn keep_error(slot: &ErrorSlot, e: PyErr) {
    slot.lock()
        .unwrap_or_else(|p| p.into_inner())
        .get_or_insert(e);
}

/// Where the goal of each planned step comes from.
pub(crate) enum Goal {
    /// The cost has none (a callable).
    None,
    /// Fixed at construction.
    Fixed(Vec<f64>),
    /// Read from these observation components.
    FromObservation(Vec<usize>),
}

impl Goal {
    /// The goal for observation `obs`, or `given` (the caller's override) when there is one.
    pub(crate) fn resolve(
        &self,
        obs: &[f64],
        given: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
    ) -> PyResult<Vec<f64>> {
        Ok(match (given, self) {
            (Some(g), _) => vector("goal", g, None)?,
            (None, Goal::None) => Vec::new(),
            (None, Goal::Fixed(g)) => g.clone(),
            (None, Goal::FromObservation(idx)) => idx.iter().map(|&i| obs[i]).collect(),
        })
    }
}

/// A cost from Python as the planner takes it.
pub(crate) enum PlannerCost {
    /// The built-in goal cost.
    Goal(mneme::env::GoalCost),
    /// A callable; the planner must run it on one chunk, so that it sees the whole population.
    Callable(CallableCost),
}

impl PlannerCost {
    /// Whether the planner must run the population as one chunk (a callable sees it whole).
    pub(crate) fn needs_one_chunk(&self) -> bool {
        matches!(self, Self::Callable(_))
    }

    /// The callable's error slot (shared with it); `None` for the goal cost.
    pub(crate) fn error_slot(&self) -> Option<ErrorSlot> {
        match self {
            Self::Goal(_) => None,
            Self::Callable(c) => Some(Arc::clone(&c.0.error)),
        }
    }
}

impl Cost for PlannerCost {
    fn goal_dim(&self) -> usize {
        match self {
            Self::Goal(c) => c.goal_dim(),
            Self::Callable(c) => c.goal_dim(),
        }
    }

    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]) {
        match self {
            Self::Goal(c) => c.add_stage_costs(states, actions, goal, costs),
            Self::Callable(c) => c.add_stage_costs(states, actions, goal, costs),
        }
    }
}

/// A cost argument (`mneme.GoalCost` or a callable) checked against the dimensions, `what`
/// naming the caller in errors: the planner's cost and where its goal comes from.
pub(crate) fn planner_cost(
    what: &str,
    cost: &Bound<'_, PyAny>,
    observation_dim: usize,
    action_dim: usize,
) -> PyResult<(PlannerCost, Goal)> {
    if let Ok(goal_cost) = cost.cast::<GoalCost>() {
        let goal_cost = goal_cost.get();
        if goal_cost.max_index() >= observation_dim {
            return Err(MnemeError::new_err(format!(
                "goal cost: index {} is outside the observation's {observation_dim}",
                goal_cost.max_index()
            )));
        }
        let goal = match (&goal_cost.goal, &goal_cost.goal_indices) {
            (Some(g), _) => Goal::Fixed(g.clone()),
            (None, Some(gi)) => Goal::FromObservation(gi.clone()),
            (None, None) => Goal::Fixed(vec![0.0; goal_cost.cost.indices().len()]),
        };
        return Ok((PlannerCost::Goal(goal_cost.cost.clone()), goal));
    }
    if !cost.is_callable() || cost.is_instance_of::<PyString>() {
        return Err(MnemeError::new_err(format!(
            "{what}: cost must be a mneme.GoalCost or a callable f(states, actions) -> costs"
        )));
    }
    let callable = CallableCost(PopulationFn::new(
        cost.clone().unbind(),
        observation_dim,
        action_dim,
    ));
    Ok((PlannerCost::Callable(callable), Goal::None))
}

/// Goal reaching on chosen observation components:
/// `sum_k (obs[indices[k]] - goal[k])^2 + action_weight * |u|^2`.
///
/// The goal is `goal` (fixed), or read from the observation at `goal_indices` on every
/// `Agent.act`, or passed to `Agent.act(obs, goal=...)`.
#[pyclass(module = "mneme._mneme", frozen)]
#[derive(Clone, Debug)]
pub struct GoalCost {
    pub(crate) cost: mneme::env::GoalCost,
    pub(crate) goal: Option<Vec<f64>>,
    pub(crate) goal_indices: Option<Vec<usize>>,
}

#[pymethods]
impl GoalCost {
    #[new]
    #[pyo3(signature = (indices, *, goal = None, goal_indices = None, action_weight = 0.0))]
    fn new(
        indices: Vec<usize>,
        goal: Option<Vec<f64>>,
        goal_indices: Option<Vec<usize>>,
        action_weight: f64,
    ) -> PyResult<Self> {
        let cost = mneme::env::GoalCost::new(indices.clone(), action_weight).map_err(to_py)?;
        let n = indices.len();
        match (&goal, &goal_indices) {
            (Some(_), Some(_)) => {
                return Err(MnemeError::new_err(
                    "goal cost: give the goal or goal_indices, not both",
                ));
            }
            (Some(g), None) if g.len() != n => {
                return Err(MnemeError::new_err(format!(
                    "goal cost: goal has {} values for {n} indices",
                    g.len()
                )));
            }
            (Some(g), None) if g.iter().any(|v| !v.is_finite()) => {
                return Err(MnemeError::new_err("goal cost: goal has non-finite values"));
            }
            (None, Some(gi)) if gi.len() != n => {
                return Err(MnemeError::new_err(format!(
                    "goal cost: goal_indices has {} entries for {n} indices",
                    gi.len()
                )));
            }
            _ => {}
        }
        Ok(Self {
            cost,
            goal,
            goal_indices,
        })
    }

    /// The observation components compared with the goal.
    #[getter]
    fn indices(&self) -> Vec<usize> {
        self.cost.indices().to_vec()
    }

    fn __repr__(&self) -> String {
        format!(
            "GoalCost(indices={:?}, goal={:?}, goal_indices={:?})",
            self.cost.indices(),
            self.goal,
            self.goal_indices
        )
    }
}

impl GoalCost {
    /// The largest observation index the cost reads (for checking it against the agent).
    pub(crate) fn max_index(&self) -> usize {
        self.cost
            .indices()
            .iter()
            .chain(self.goal_indices.iter().flatten())
            .copied()
            .max()
            .unwrap_or(0)
    }
}

/// A Python callable over a planned step's whole population, `f(states, actions)` with
/// float32 arrays `(N, state_dim)` and `(N, action_dim)`, and the slot for the first error it
/// raises (kept until the planner returns, as the planner's callbacks cannot raise).
pub(crate) struct PopulationFn {
    f: Py<PyAny>,
    pub(crate) state_dim: usize,
    pub(crate) action_dim: usize,
    pub(crate) error: ErrorSlot,
}

impl PopulationFn {
    pub(crate) fn new(f: Py<PyAny>, state_dim: usize, action_dim: usize) -> Self {
        Self {
            f,
            state_dim,
            action_dim,
            error: Arc::new(Mutex::new(None)),
        }
    }

    /// `f` called on the `n` rows of `states` and `actions` (row-major).
    pub(crate) fn call<'py>(
        &self,
        py: Python<'py>,
        states: &[f32],
        actions: &[f32],
        n: usize,
    ) -> PyResult<Bound<'py, PyAny>> {
        let s = PyArray1::from_slice(py, states).reshape([n, self.state_dim])?;
        let u = PyArray1::from_slice(py, actions).reshape([n, self.action_dim])?;
        self.f.bind(py).call1((s, u))
    }
}

/// A Python callable `f(states, actions) -> costs` as a mneme [`Cost`]: `states` is a float32
/// array `(N, observation_dim)`, `actions` `(N, action_dim)`, the result any array-like of N
/// costs (a NaN ranks last, as from the built-in costs). The first error it raises (or a wrong
/// result) is kept for the agent to raise once the planner returns; meanwhile its rows cost
/// +inf.
pub(crate) struct CallableCost(pub(crate) PopulationFn);

impl CallableCost {
    fn costs(
        &self,
        py: Python<'_>,
        states: &[f32],
        actions: &[f32],
        n: usize,
    ) -> PyResult<Vec<f32>> {
        let out = self.0.call(py, states, actions, n)?;
        let arr = out
            .extract::<PyArrayLike1<'_, f32, AllowTypeChange>>()
            .map_err(|_| {
                MnemeError::new_err(format!(
                    "cost callable: must return {n} costs as a 1-D array"
                ))
            })?;
        if arr.len() != n {
            return Err(MnemeError::new_err(format!(
                "cost callable: returned {} costs for {n} rows",
                arr.len()
            )));
        }
        // Non-finite costs pass through as the built-in costs' do (a diverged rollout's NaN
        // ranks last).
        Ok(arr.as_array().to_vec())
    }
}

impl Cost for CallableCost {
    fn goal_dim(&self) -> usize {
        0
    }

    fn add_stage_costs(&self, states: &[f32], actions: &[f32], _goal: &[f32], costs: &mut [f32]) {
        let n = costs.len();
        let result = Python::attach(|py| self.costs(py, states, actions, n));
        match result {
            Ok(v) => costs.iter_mut().zip(v).for_each(|(c, v)| *c += v),
            Err(e) => {
                costs.fill(f32::INFINITY);
                keep_error(&self.0.error, e);
            }
        }
    }
}
