//! A 1-D point mass: the small, exactly solvable environment that planner tests use.

use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use super::{Cost, Env, EnvSpec, Simulator, Task, clip_action};
use crate::error::{check_finite, check_len};
use crate::{Error, Result};

/// Parameters of [`PointMass`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PointMassParams {
    /// Mass in kg.
    pub mass: f64,
    /// Force at action 1, in N.
    pub force_max: f64,
    /// Control period in s.
    pub dt: f64,
    /// Initial positions are uniform in `[-init_range, init_range]` m; velocity starts at 0.
    pub init_range: f64,
}

impl Default for PointMassParams {
    fn default() -> Self {
        Self {
            mass: 1.0,
            force_max: 1.0,
            dt: 0.05,
            init_range: 0.0,
        }
    }
}

/// A mass on a line pushed by a bounded force: state (x, v), action u in [-1, 1].
///
/// Integrated exactly (constant force over the period): x' = x + v dt + a dt^2 / 2, v' = v + a dt.
#[derive(Clone, Debug)]
pub struct PointMass {
    params: PointMassParams,
    spec: EnvSpec,
    state: [f64; 2],
}

impl PointMass {
    /// Builds the environment after validating `params`.
    pub fn new(params: PointMassParams) -> Result<Self> {
        for (field, v) in [
            ("mass", params.mass),
            ("force_max", params.force_max),
            ("dt", params.dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::config(
                    format!("point_mass.{field}"),
                    format!("must be positive and finite, got {v}"),
                ));
            }
        }
        if !(params.init_range.is_finite() && params.init_range >= 0.0) {
            return Err(Error::config(
                "point_mass.init_range",
                "must be non-negative and finite",
            ));
        }
        let spec = EnvSpec {
            name: "point_mass".into(),
            state_dim: 2,
            action_dim: 1,
            action_low: vec![-1.0],
            action_high: vec![1.0],
            dt: params.dt,
            angle_dims: vec![],
        };
        Ok(Self {
            params,
            spec,
            state: [0.0; 2],
        })
    }
}

impl Env for PointMass {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64> {
        let r = self.params.init_range;
        let x = if r > 0.0 {
            rng.random_range(-r..=r)
        } else {
            0.0
        };
        self.state = [x, 0.0];
        self.state.to_vec()
    }

    /// Noise-free: [`Simulator::transition`] from the current state.
    fn step(&mut self, action: &[f64]) -> Result<Vec<f64>> {
        let mut next = vec![0.0; 2];
        self.transition(&self.state, action, &mut next)?;
        self.state = [next[0], next[1]];
        Ok(next)
    }
}

impl Simulator for PointMass {
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        check_len("point_mass state", 2, state.len())?;
        check_finite("point_mass state", state)?;
        self.state = [state[0], state[1]];
        Ok(())
    }

    fn transition(&self, state: &[f64], action: &[f64], next: &mut [f64]) -> Result<()> {
        check_len("point_mass state", 2, state.len())?;
        check_len("point_mass next state", 2, next.len())?;
        let mut u = [0.0];
        clip_action(&self.spec, action, &mut u)?;
        let (dt, acc) = (
            self.params.dt,
            self.params.force_max * u[0] / self.params.mass,
        );
        next[0] = state[0] + state[1] * dt + 0.5 * acc * dt * dt;
        next[1] = state[1] + acc * dt;
        Ok(())
    }
}

/// Move the point mass to a goal position: cost (x - g)^2 + `action_weight` u^2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PointMassTask {
    /// Goals are uniform in `[-goal_range, goal_range]`.
    pub goal_range: f64,
    /// Weight of the action penalty.
    pub action_weight: f64,
    /// Success when |x - g| is at most this.
    pub success_radius: f64,
}

impl Default for PointMassTask {
    fn default() -> Self {
        Self {
            goal_range: 1.0,
            action_weight: 0.01,
            success_radius: 0.02,
        }
    }
}

impl Cost for PointMassTask {
    fn goal_dim(&self) -> usize {
        1
    }

    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]) {
        let w = self.action_weight as f32;
        for (r, c) in costs.iter_mut().enumerate() {
            let (e, u) = (states[2 * r] - goal[0], actions[r]);
            *c += e * e + w * u * u;
        }
    }
}

impl Task for PointMassTask {
    fn sample_goal(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        vec![rng.random_range(-self.goal_range..=self.goal_range)]
    }

    fn distance(&self, state: &[f64], goal: &[f64]) -> f64 {
        (state[0] - goal[0]).abs()
    }

    fn success_radius(&self) -> f64 {
        self.success_radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_integration_matches_kinematics() -> Result<()> {
        let env = PointMass::new(PointMassParams::default())?;
        let mut next = [0.0; 2];
        env.transition(&[0.1, 0.2], &[0.5], &mut next)?;
        let dt = 0.05;
        assert!((next[0] - (0.1 + 0.2 * dt + 0.25 * dt * dt)).abs() < 1e-15);
        assert!((next[1] - (0.2 + 0.5 * dt)).abs() < 1e-15);
        Ok(())
    }

    #[test]
    fn actions_are_clipped_and_nan_rejected() -> Result<()> {
        let env = PointMass::new(PointMassParams::default())?;
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        env.transition(&[0.0, 0.0], &[7.0], &mut a)?;
        env.transition(&[0.0, 0.0], &[1.0], &mut b)?;
        assert_eq!(a, b);
        assert!(matches!(
            env.transition(&[0.0, 0.0], &[f64::INFINITY], &mut a),
            Err(Error::NonFinite { .. })
        ));
        Ok(())
    }

    #[test]
    fn bad_params_are_named() {
        let err = PointMass::new(PointMassParams {
            mass: -1.0,
            ..Default::default()
        })
        .err();
        assert!(
            matches!(err, Some(Error::InvalidConfig { field, .. }) if field == "point_mass.mass")
        );
    }
}
