//! The model-predictive controller: a planner plus a rollout, one action per control step.

use rand::RngCore;
use serde::{Deserialize, Serialize};

use super::cem::CemSettings;
use super::icem::{Icem, IcemSettings};
use super::model::DynamicsModel;
use super::planner::{ActionBounds, Planner};
use super::rollout::{Rollout, RolloutSettings};
use super::shooting::{RandomShooting, RandomShootingSettings};
use crate::Result;
use crate::env::{Cost, EnvSpec};

/// Which planner, with its settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerSettings {
    /// iCEM.
    Icem(IcemSettings),
    /// Plain CEM (PETS), run as iCEM with its additions switched off.
    Cem(CemSettings),
    /// Random shooting.
    RandomShooting(RandomShootingSettings),
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self::Icem(IcemSettings::default())
    }
}

impl PlannerSettings {
    /// Builds the planner for the given action bounds (validating the settings).
    pub fn build(&self, bounds: ActionBounds) -> Result<Box<dyn Planner + Send + Sync>> {
        Ok(match self {
            Self::Icem(s) => Box::new(Icem::new(s.clone(), bounds)?),
            Self::Cem(s) => Box::new(Icem::new(s.to_icem(), bounds)?),
            Self::RandomShooting(s) => Box::new(RandomShooting::new(s.clone(), bounds)?),
        })
    }
}

/// Settings of [`Mpc`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcSettings {
    /// The optimiser over action sequences.
    pub planner: PlannerSettings,
    /// Particles, threads and terminal cost of the rollouts.
    pub rollout: RolloutSettings,
}

/// Receding-horizon control: at every step, plan over the model from the current state and
/// return the first action of the chosen sequence (warm-starting the next step).
///
/// ```
/// use mneme::env::point_mass::{PointMass, PointMassTask};
/// use mneme::env::{Env, Task};
/// use mneme::plan::{Mpc, MpcSettings, Oracle, RolloutSettings};
/// use rand::SeedableRng;
///
/// let mut env = PointMass::new(Default::default())?;
/// let mut model = Oracle::new(env.clone()); // plan over the true dynamics
/// let task = PointMassTask::default();
/// let rollout = RolloutSettings { num_particles: 1, ..Default::default() };
/// let mut mpc = Mpc::new(&MpcSettings { rollout, ..Default::default() }, env.spec())?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let goal = [0.5];
/// mpc.reset();
/// for _ in 0..60 {
///     let state = env.state().to_vec();
///     let action = mpc.act(&mut model, &task, &state, &goal, &mut rng)?.to_vec();
///     env.step(&action)?;
/// }
/// assert!(task.is_success(env.state(), &goal));
/// # Ok::<(), mneme::Error>(())
/// ```
pub struct Mpc {
    planner: Box<dyn Planner + Send + Sync>,
    rollout: Rollout,
    action: Vec<f64>,
}

impl Mpc {
    /// A controller for an environment's action space.
    pub fn new(settings: &MpcSettings, spec: &EnvSpec) -> Result<Self> {
        let planner = settings.planner.build(ActionBounds::from_spec(spec)?)?;
        Ok(Self {
            planner,
            rollout: Rollout::new(settings.rollout.clone())?,
            action: vec![0.0; spec.action_dim],
        })
    }

    /// Forgets the warm start; call at the start of every episode.
    pub fn reset(&mut self) {
        self.planner.reset();
    }

    /// The action to apply in `state` to approach `goal`, planned over `model`.
    pub fn act<M, T>(
        &mut self,
        model: &mut M,
        task: &T,
        state: &[f64],
        goal: &[f64],
        rng: &mut dyn RngCore,
    ) -> Result<&[f64]>
    where
        M: DynamicsModel + Sync + ?Sized,
        T: Cost + Sync + ?Sized,
    {
        crate::error::check_len(
            "mpc model action_dim",
            self.action.len(),
            model.action_dim(),
        )?;
        let mut objective = self.rollout.objective(model, task, state, goal)?;
        let u = self.planner.plan(&mut objective, rng)?;
        for (dst, &src) in self.action.iter_mut().zip(u) {
            *dst = f64::from(src);
        }
        Ok(&self.action)
    }

    /// The planner (for its chosen sequence and cost).
    pub fn planner(&self) -> &dyn Planner {
        &*self.planner
    }
}
