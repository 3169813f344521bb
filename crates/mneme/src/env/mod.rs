//! Environments: the [`Env`] interface (what any system provides) and the [`Simulator`] one (pure
//! dynamics, for the oracle), the [`Task`] cost interface, the model-input transform,
//! the 3-dof arm ([`arm`]) and a 1-D point mass for planner tests ([`point_mass`]).

pub mod arm;
mod cost;
pub mod point_mass;
mod task;
mod transform;

pub use cost::{Cost, FnCost, GoalCost};
pub use task::Task;
pub use transform::{InputTransform, ModelInput};

use rand::RngCore;
use serde::{Deserialize, Serialize};

use crate::Result;

/// Static description of an environment: dimensions, action bounds and control period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// Short name, e.g. `arm3` or `point_mass`.
    pub name: String,
    /// Dimension p of the state s.
    pub state_dim: usize,
    /// Dimension a of the action u.
    pub action_dim: usize,
    /// Lower action bound per component.
    pub action_low: Vec<f64>,
    /// Upper action bound per component.
    pub action_high: Vec<f64>,
    /// Control period in seconds (the action is held over it).
    pub dt: f64,
    /// Indices of state components that are angles; models see them as (cos, sin).
    pub angle_dims: Vec<usize>,
}

/// A system the agent controls, one control period at a time: what real hardware or a wrapped
/// simulator can provide (reset, step, its current state and its spaces).
///
/// The state is a plain `f64` vector. An implementation decides what a step does (a simulator
/// adds its transition noise, drawn from a stream seeded at reset; hardware applies the action
/// and reads its sensors).
///
/// ```
/// use mneme::env::{Env, point_mass::PointMass};
/// use rand::SeedableRng;
///
/// let mut env = PointMass::new(Default::default())?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let s0 = env.reset(&mut rng);
/// let s1 = env.step(&[1.0])?; // full force for one period
/// assert!(s1[1] > s0[1]); // the velocity grew
/// assert!(env.step(&[f64::NAN]).is_err()); // non-finite actions are errors, not NaN states
/// # Ok::<(), mneme::Error>(())
/// ```
pub trait Env {
    /// Dimensions, bounds and control period.
    fn spec(&self) -> &EnvSpec;

    /// The current state.
    fn state(&self) -> &[f64];

    /// Puts the environment in a (possibly random) initial state and returns it.
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64>;

    /// Applies `action` for one control period and returns the new state. Out-of-bounds
    /// actions are clipped; non-finite ones are errors.
    fn step(&mut self, action: &[f64]) -> Result<Vec<f64>>;

    /// Names of the state's components, for records and plots (`steps.csv` columns): distinct,
    /// without commas, quotes or whitespace, and not of the form `u1`, `ll_0`, `ee_*` or
    /// `target_*`. Default `x1..xp`.
    fn state_names(&self) -> Vec<String> {
        default_state_names(self.spec().state_dim)
    }
}

/// The default names of a state's p components, `x1..xp` (see [`Env::state_names`]).
pub fn default_state_names(p: usize) -> Vec<String> {
    (1..=p).map(|i| format!("x{i}")).collect()
}

/// A simulator whose dynamics can be queried without stepping it: what planning over the true
/// dynamics ([`crate::plan::Oracle`]) and physics tests need, and what hardware cannot give.
pub trait Simulator: Env {
    /// Sets the current state; errors on a wrong length or non-finite values.
    fn set_state(&mut self, state: &[f64]) -> Result<()>;

    /// The pure, noise-free dynamics: writes into `next` the state one control period after
    /// `state` under `action` (held over the period). Out-of-bounds actions are clipped;
    /// non-finite ones are errors.
    fn transition(&self, state: &[f64], action: &[f64], next: &mut [f64]) -> Result<()>;
}

/// Validates an action (length, finiteness) and clips it into `[low, high]` into `out`.
pub(crate) fn clip_action(spec: &EnvSpec, action: &[f64], out: &mut [f64]) -> Result<()> {
    crate::error::check_len("action", spec.action_dim, action.len())?;
    crate::error::check_finite("action", action)?;
    for (i, (o, &a)) in out.iter_mut().zip(action).enumerate() {
        *o = a.clamp(spec.action_low[i], spec.action_high[i]);
    }
    Ok(())
}
