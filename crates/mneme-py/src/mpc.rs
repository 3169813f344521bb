//! `mneme.Mpc`: the agent's planner (iCEM with trajectory sampling, its `[mpc]` settings) over
//! dynamics given as a Python callable: MPC over a system's true simulator (the oracle a learned
//! model is measured against) or over a model of the user's own.

use mneme::agent::AgentConfig;
use mneme::plan::{DynamicsModel, Scratch};
use numpy::{AllowTypeChange, PyArray1, PyArrayLike1, PyArrayLike2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::agent::python_spec;
use crate::array::{out1, vector};
use crate::config::parse_config;
use crate::cost::{
    ErrorSlot, Goal, PlannerCost, PopulationFn, keep_error, planner_cost, take_error,
};
use crate::{MnemeError, to_py};

/// A Python callable `f(states, actions) -> next_states` as the planner's dynamics model:
/// `states` float32 `(N, state_dim)`, `actions` `(N, action_dim)`, the result any array-like of
/// shape `(N, state_dim)`, called once per planned step for the whole population. Non-finite
/// next states pass through (the planner ranks such a sequence last); the first error it raises
/// (or a result of the wrong shape) stops the plan and is raised by `Mpc.act`.
struct CallableDynamics(PopulationFn);

impl CallableDynamics {
    fn next_states(
        &self,
        py: Python<'_>,
        states: &[f32],
        actions: &[f32],
        next: &mut [f32],
    ) -> PyResult<()> {
        let p = self.0.state_dim;
        let n = next.len() / p;
        let out = self.0.call(py, states, actions, n)?;
        let arr = out
            .extract::<PyArrayLike2<'_, f32, AllowTypeChange>>()
            .map_err(|_| {
                MnemeError::new_err(format!(
                    "dynamics callable: must return the next states as a 2-D array ({n}, {p})"
                ))
            })?;
        if arr.shape() != [n, p] {
            return Err(MnemeError::new_err(format!(
                "dynamics callable: returned shape {:?} for ({n}, {p})",
                arr.shape()
            )));
        }
        next.iter_mut()
            .zip(arr.as_array().iter())
            .for_each(|(dst, &v)| *dst = v);
        Ok(())
    }
}

impl DynamicsModel for CallableDynamics {
    fn state_dim(&self) -> usize {
        self.0.state_dim
    }

    fn action_dim(&self) -> usize {
        self.0.action_dim
    }

    fn step(
        &self,
        states: &[f32],
        actions: &[f32],
        _num_particles: usize,
        next: &mut [f32],
        _scratch: &mut Scratch,
        _rng: &mut dyn RngCore,
    ) -> mneme::Result<()> {
        Python::attach(|py| self.next_states(py, states, actions, next)).map_err(|e| {
            keep_error(&self.0.error, e);
            mneme::Error::config("dynamics callable", "raised an error")
        })
    }
}

/// Model-predictive control over dynamics you give: the agent's planner and settings
/// (`config`'s `[mpc]` section, the same keys as `Agent`'s) planning over
/// `dynamics(states, actions) -> next_states` (float32 arrays `(N, state_dim)`,
/// `(N, action_dim)` -> `(N, state_dim)`), called once per planned step for the whole
/// population. With a system's true simulator this is the oracle a learned model is compared
/// against; for a deterministic one the particles' rows repeat, and the callable may simulate
/// each distinct row once (as the Reacher benchmark's `TrueDynamics` does).
#[pyclass(module = "mneme._mneme")]
pub struct Mpc {
    mpc: mneme::plan::Mpc,
    dynamics: CallableDynamics,
    cost: PlannerCost,
    goal: Goal,
    cost_error: Option<ErrorSlot>,
    rng: ChaCha8Rng,
}

#[pymethods]
impl Mpc {
    #[new]
    #[pyo3(signature = (state_dim, action_dim, action_low, action_high, cost, dynamics, *, config = None, seed = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        state_dim: usize,
        action_dim: usize,
        action_low: PyArrayLike1<'_, f64, AllowTypeChange>,
        action_high: PyArrayLike1<'_, f64, AllowTypeChange>,
        cost: &Bound<'_, PyAny>,
        dynamics: &Bound<'_, PyAny>,
        config: Option<&Bound<'_, PyAny>>,
        seed: Option<u64>,
    ) -> PyResult<Self> {
        let mut config: AgentConfig = parse_config(
            py,
            config,
            "mpc config",
            AgentConfig::from_toml,
            AgentConfig::validate,
        )?;
        let spec = python_spec(
            "mpc",
            state_dim,
            action_dim,
            action_low,
            action_high,
            vec![],
        )?;
        if !dynamics.is_callable() {
            return Err(MnemeError::new_err(
                "mpc: dynamics must be a callable f(states, actions) -> next_states",
            ));
        }
        let (cost, goal) = planner_cost("mpc", cost, state_dim, action_dim)?;
        let cost_error = cost.error_slot();
        // One chunk: the dynamics callable sees the whole population at every planned step.
        config.mpc.rollout.num_chunks = 1;
        let mpc = mneme::plan::Mpc::new(&config.mpc, &spec).map_err(to_py)?;
        Ok(Self {
            mpc,
            dynamics: CallableDynamics(PopulationFn::new(
                dynamics.clone().unbind(),
                state_dim,
                action_dim,
            )),
            cost,
            goal,
            cost_error,
            rng: ChaCha8Rng::seed_from_u64(seed.unwrap_or(config.seed)),
        })
    }

    /// The first action of the plan from `state` (`state_dim` values); `goal` overrides the
    /// cost's goal for this step. The plan warm-starts the next call's.
    #[pyo3(signature = (state, goal = None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        state: PyArrayLike1<'py, f64, AllowTypeChange>,
        goal: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let state = vector("state", state, Some(self.dynamics.0.state_dim))?;
        if state.iter().any(|v| !v.is_finite()) {
            return Err(MnemeError::new_err("mpc: state has non-finite values"));
        }
        let goal = self.goal.resolve(&state, goal)?;
        let Self {
            mpc,
            dynamics,
            cost,
            rng,
            ..
        } = self;
        let result = py.detach(|| {
            mpc.act(dynamics, cost, &state, &goal, rng)
                .map(<[f64]>::to_vec)
        });
        // Both slots are emptied, so that no error is left over for the next call.
        let raised: Vec<PyErr> = [Some(&self.dynamics.0.error), self.cost_error.as_ref()]
            .into_iter()
            .flatten()
            .filter_map(take_error)
            .collect();
        if let Some(e) = raised.into_iter().next() {
            return Err(e);
        }
        Ok(out1(py, result.map_err(to_py)?))
    }

    /// Forgets the warm start: call at the start of every episode.
    fn reset(&mut self) {
        self.mpc.reset();
    }

    fn __repr__(&self) -> String {
        format!(
            "Mpc(state_dim={}, action_dim={})",
            self.dynamics.0.state_dim, self.dynamics.0.action_dim
        )
    }
}
