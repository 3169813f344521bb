//! The planar 3-dof arm in the horizontal plane, with switchable actuator polarities.
//!
//! State s = (q1, q2, q3, qd1, qd2, qd3) (relative joint angles in rad and their rates), action
//! u in [-1, 1]^3, joint torques tau = P_e diag(tau_max) clip(u, -1, 1) held over each control
//! period dt and integrated with RK4 sub-steps. Actions outside [-1, 1] are clipped; non-finite
//! actions are errors. [`Env::step`] adds signal-dependent actuator noise ([`ActuatorNoise`]);
//! [`Simulator::transition`] is the noise-free dynamics. The variant's actuation matrix P_e is what changes "behind the agent's back".

pub mod dynamics;
pub mod kinematics;
mod params;
pub mod pd;
pub mod reach;

pub use params::{ActuatorNoise, ArmConfig, ArmParams, Variant};

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::{Env, EnvSpec, Simulator, clip_action};
use crate::Result;
use crate::error::{check_finite, check_len};
use dynamics::{ArmDynamics, DOF};

/// State dimension of the arm: (q, qdot).
pub const STATE_DIM: usize = 2 * DOF;

/// The simulated arm: [`Env`] and [`Simulator`] over [`ArmConfig`].
///
/// ```
/// use mneme::env::{Env, Simulator, arm::{Arm3, ArmConfig, Variant}};
///
/// let e1 = Arm3::new(ArmConfig::default())?;
/// let e2 = Arm3::new(ArmConfig { variant: Variant::E2, ..Default::default() })?;
/// let s = e1.state().to_vec();
/// let (mut a, mut b) = ([0.0; 6], [0.0; 6]);
/// e1.transition(&s, &[0.5, 0.5, 0.5], &mut a)?;
/// e2.transition(&s, &[-0.5, -0.5, 0.5], &mut b)?; // e2 reverses joints 1 and 2
/// assert_eq!(a, b);
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct Arm3 {
    config: ArmConfig,
    params: ArmParams,
    dynamics: ArmDynamics,
    actuation: [[f64; DOF]; DOF],
    spec: EnvSpec,
    state: [f64; STATE_DIM],
    /// Stream of the actuator noise, re-seeded from the caller's RNG on every reset.
    noise_rng: ChaCha8Rng,
}

impl Arm3 {
    /// Validates `config` and builds the arm, at rest in its nominal initial posture.
    pub fn new(config: ArmConfig) -> Result<Self> {
        config.validate()?;
        let params = config.effective_params();
        let spec = EnvSpec {
            name: "arm3".into(),
            state_dim: STATE_DIM,
            action_dim: DOF,
            action_low: vec![-1.0; DOF],
            action_high: vec![1.0; DOF],
            dt: params.dt,
            angle_dims: (0..DOF).collect(),
        };
        let mut state = [0.0; STATE_DIM];
        state[..DOF].copy_from_slice(&config.initial_q);
        Ok(Self {
            dynamics: ArmDynamics::new(&params),
            actuation: config.variant.actuation(),
            params,
            config,
            spec,
            state,
            noise_rng: ChaCha8Rng::seed_from_u64(0),
        })
    }

    /// The configuration the arm was built from.
    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    /// The effective physical parameters (payload folded into link 3, damping scaled).
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// The actuation matrix P_e of this variant (rows).
    pub fn actuation(&self) -> [[f64; DOF]; DOF] {
        self.actuation
    }

    /// The dynamics (mass matrix, energy, accelerations) for analysis and tests.
    pub fn dynamics(&self) -> &ArmDynamics {
        &self.dynamics
    }

    /// Joint torques tau = P_e diag(tau_max) clip(u) for an action; errors on non-finite input.
    pub fn torques(&self, action: &[f64]) -> Result<[f64; DOF]> {
        let u = self.clipped(action)?;
        let scaled: [f64; DOF] = std::array::from_fn(|j| self.params.torque_limits[j] * u[j]);
        Ok(self.actuate(&scaled))
    }

    /// The action checked and clipped into [-1, 1].
    fn clipped(&self, action: &[f64]) -> Result<[f64; DOF]> {
        let mut u = [0.0; DOF];
        clip_action(&self.spec, action, &mut u)?;
        Ok(u)
    }

    /// Joint torques P_e a for actuator torques `a`.
    fn actuate(&self, actuator: &[f64; DOF]) -> [f64; DOF] {
        std::array::from_fn(|i| (0..DOF).map(|j| self.actuation[i][j] * actuator[j]).sum())
    }

    /// Joint torques with one draw of the actuator noise (see [`ActuatorNoise`]); without
    /// noise, [`Arm3::torques`] (no draw).
    fn noisy_torques(&mut self, action: &[f64]) -> Result<[f64; DOF]> {
        let noise = self.config.actuator_noise;
        if !noise.is_active() {
            return self.torques(action);
        }
        let u = self.clipped(action)?;
        let limits = self.params.torque_limits;
        let mut actuator = [0.0; DOF];
        for j in 0..DOF {
            let eps: f64 = self.noise_rng.sample(StandardNormal);
            actuator[j] = limits[j] * (u[j] + (noise.floor + noise.gain * u[j].abs()) * eps);
        }
        Ok(self.actuate(&actuator))
    }

    /// Integrates one control period from `state` under joint torques `tau` into `next`.
    fn integrate(&self, state: &[f64], tau: &[f64; DOF], next: &mut [f64]) -> Result<()> {
        check_len("arm3 state", STATE_DIM, state.len())?;
        check_len("arm3 next state", STATE_DIM, next.len())?;
        check_finite("arm3 state", state)?;
        let (q, qd) = self
            .dynamics
            .rk4(split(state), tau, self.params.dt, self.params.substeps);
        next[..DOF].copy_from_slice(&q);
        next[DOF..].copy_from_slice(&qd);
        check_finite("arm3 next state", next)
    }

    /// Every physical parameter in force, for `mneme env show` and for cross-checks with other
    /// simulators.
    pub fn description(&self) -> ArmDescription {
        let p = &self.params;
        ArmDescription {
            variant: self.config.variant,
            link_lengths: p.link_lengths,
            link_masses: p.link_masses,
            com_offsets: p.com_offsets,
            link_inertias: p.link_inertias,
            armature: p.armature,
            damping: p.damping,
            torque_limits: p.torque_limits,
            actuation: self.actuation,
            dt: p.dt,
            substeps: p.substeps,
            payload_mass: self.config.payload_mass,
            damping_scale: self.config.damping_scale,
            initial_q: self.config.initial_q,
            actuator_noise: self.config.actuator_noise,
        }
    }

    /// State components the dynamics do not depend on: the base angle q1 (the arm moves in the
    /// horizontal plane without gravity, so M(q) and the Coriolis terms depend on q2 and q3
    /// only). The experiment leaves them out of the model input
    /// ([`InputTransform::without`](crate::env::InputTransform::without)).
    pub fn invariant_dims(&self) -> &'static [usize] {
        &[0]
    }

    /// The model-input transform the experiment uses: (cos, sin) of q2 and q3, the joint rates
    /// and the action, without the invariant base angle ([`Arm3::invariant_dims`]).
    pub fn input_transform(&self) -> crate::env::InputTransform {
        crate::env::InputTransform::new(&self.spec).without(self.invariant_dims())
    }

    /// End-effector position of a state.
    pub fn end_effector(&self, state: &[f64]) -> [f64; 2] {
        kinematics::end_effector(&self.params.link_lengths, &split(state).0)
    }
}

/// The arm's parameters in force (SI units, one number per joint/link from the base outwards),
/// as printed by `mneme env show --json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArmDescription {
    /// Actuation variant.
    pub variant: Variant,
    /// Link lengths (m).
    pub link_lengths: [f64; DOF],
    /// Link masses (kg), payload included in link 3.
    pub link_masses: [f64; DOF],
    /// Distance of each centre of mass from its joint (m).
    pub com_offsets: [f64; DOF],
    /// Inertia of each link about its centre of mass (kg m^2).
    pub link_inertias: [f64; DOF],
    /// Joint armature (kg m^2).
    pub armature: [f64; DOF],
    /// Joint damping (N m s/rad), scale included.
    pub damping: [f64; DOF],
    /// Torque at action +-1 (N m).
    pub torque_limits: [f64; DOF],
    /// Actuation matrix P_e, rows.
    pub actuation: [[f64; DOF]; DOF],
    /// Control period (s).
    pub dt: f64,
    /// RK4 sub-steps per control period.
    pub substeps: usize,
    /// End-effector payload (kg), already folded into link 3 above.
    pub payload_mass: f64,
    /// Damping multiplier, already applied above.
    pub damping_scale: f64,
    /// Nominal initial joint angles (rad).
    pub initial_q: [f64; DOF],
    /// Actuator noise drawn by [`Env::step`] (not by the noise-free [`Simulator::transition`]);
    /// absent in descriptions written before it existed, which were noise-free.
    #[serde(default)]
    pub actuator_noise: ActuatorNoise,
}

/// Splits a state slice (length checked by callers) into (q, qdot).
pub(crate) fn split(state: &[f64]) -> JointPair {
    (
        std::array::from_fn(|i| state[i]),
        std::array::from_fn(|i| state[DOF + i]),
    )
}

type JointPair = ([f64; DOF], [f64; DOF]);

impl Env for Arm3 {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// `q1..q3` (joint angles, rad) and `qd1..qd3` (joint rates, rad/s).
    fn state_names(&self) -> Vec<String> {
        ["q1", "q2", "q3", "qd1", "qd2", "qd3"]
            .map(String::from)
            .to_vec()
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64> {
        self.noise_rng = ChaCha8Rng::seed_from_u64(rng.next_u64());
        let noise = self.config.initial_q_noise;
        self.state = [0.0; STATE_DIM];
        for i in 0..DOF {
            let dq = if noise > 0.0 {
                rng.random_range(-noise..=noise)
            } else {
                0.0
            };
            self.state[i] = self.config.initial_q[i] + dq;
        }
        self.state.to_vec()
    }

    /// One control period with the actuator noise drawn from the stream seeded at reset.
    fn step(&mut self, action: &[f64]) -> Result<Vec<f64>> {
        let tau = self.noisy_torques(action)?;
        let mut next = vec![0.0; STATE_DIM];
        self.integrate(&self.state, &tau, &mut next)?;
        self.state.copy_from_slice(&next);
        Ok(next)
    }
}

impl Simulator for Arm3 {
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        check_len("arm3 state", STATE_DIM, state.len())?;
        check_finite("arm3 state", state)?;
        self.state.copy_from_slice(state);
        Ok(())
    }

    /// The noise-free dynamics (what the oracle plans with).
    fn transition(&self, state: &[f64], action: &[f64], next: &mut [f64]) -> Result<()> {
        let tau = self.torques(action)?;
        self.integrate(state, &tau, next)
    }
}
