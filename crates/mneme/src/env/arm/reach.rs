//! The reaching task: bring the end effector to a target in the plane.

use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use super::ArmParams;
use super::dynamics::DOF;
use super::kinematics::{LANES, end_effector, end_effector_lanes};
use crate::env::{Cost, Task};
use crate::simd::vectorized;
use crate::{Error, Result};

/// Settings of the reaching task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReachConfig {
    /// Inner radius (m) of the annulus targets are drawn from (uniform over its area).
    pub radius_min: f64,
    /// Outer radius (m) of that annulus; at most the arm's total length.
    pub radius_max: f64,
    /// Weight of the action penalty in the stage cost |p_ee - target|^2 + w |u|^2 (PETS reacher).
    pub action_weight: f64,
    /// Success when the end effector is within this distance (m) of the target.
    pub success_radius: f64,
    /// Control steps per episode (100 = 1 s at dt = 0.01, as in the paper).
    pub episode_steps: usize,
}

impl Default for ReachConfig {
    fn default() -> Self {
        Self {
            radius_min: 0.30,
            radius_max: 0.80,
            action_weight: 0.01,
            success_radius: 0.02,
            episode_steps: 100,
        }
    }
}

/// The reaching [`Task`] for a given arm geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachingTask {
    config: ReachConfig,
    lengths: [f64; DOF],
    lengths_f32: [f32; DOF],
}

impl ReachingTask {
    /// Validates `config` against the arm's reach.
    pub fn new(config: ReachConfig, params: &ArmParams) -> Result<Self> {
        let reach: f64 = params.link_lengths.iter().sum();
        let ReachConfig {
            radius_min: lo,
            radius_max: hi,
            ..
        } = config;
        if !(lo.is_finite() && lo >= 0.0) {
            return Err(Error::config(
                "task.radius_min",
                "must be non-negative and finite",
            ));
        }
        if !(hi.is_finite() && hi >= lo && hi <= reach) {
            return Err(Error::config(
                "task.radius_max",
                format!("must lie in [radius_min, {reach}] (the arm's reach), got {hi}"),
            ));
        }
        for (field, v) in [
            ("task.action_weight", config.action_weight),
            ("task.success_radius", config.success_radius),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::config(field, "must be non-negative and finite"));
            }
        }
        if config.episode_steps == 0 {
            return Err(Error::config("task.episode_steps", "must be at least 1"));
        }
        Ok(Self {
            lengths: params.link_lengths,
            lengths_f32: params.link_lengths.map(|l| l as f32),
            config,
        })
    }

    /// The task's settings.
    pub fn config(&self) -> &ReachConfig {
        &self.config
    }

    /// The stage cost given the end effector's position `p`.
    #[inline(always)]
    fn cost_at(&self, p: [f32; 2], action: &[f32], goal: &[f32]) -> f32 {
        let (dx, dy) = (p[0] - goal[0], p[1] - goal[1]);
        let u2: f32 = action.iter().map(|u| u * u).sum();
        dx * dx + dy * dy + self.config.action_weight as f32 * u2
    }
}

impl Cost for ReachingTask {
    fn goal_dim(&self) -> usize {
        2
    }

    /// The cost of every row, with the forward kinematics [`LANES`] rows at a time
    /// ([`end_effector_lanes`]); bitwise the row-by-row kinematics ([`super::kinematics::end_effector_f32`]).
    /// Compiled for [`crate::simd::level`].
    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]) {
        vectorized(
            #[inline(always)]
            || self.add_stage_costs_body(states, actions, goal, costs),
        );
    }
}

impl ReachingTask {
    /// The body of [`Cost::add_stage_costs`], inlined into each [`crate::simd`] level.
    #[inline(always)]
    fn add_stage_costs_body(
        &self,
        states: &[f32],
        actions: &[f32],
        goal: &[f32],
        costs: &mut [f32],
    ) {
        let n = costs.len();
        if n == 0 {
            return;
        }
        let (p, a) = (states.len() / n, actions.len() / n);
        let mut q = [[0.0f32; LANES]; DOF];
        for (b, block) in costs.chunks_mut(LANES).enumerate() {
            let rows = b * LANES..b * LANES + block.len();
            for (r, i) in rows.clone().enumerate() {
                for j in 0..DOF {
                    q[j][r] = states[i * p + j];
                }
            }
            let (x, y) = end_effector_lanes(&self.lengths_f32, &q);
            for ((r, i), c) in rows.enumerate().zip(block) {
                *c += self.cost_at([x[r], y[r]], &actions[i * a..(i + 1) * a], goal);
            }
        }
    }
}

impl Task for ReachingTask {
    fn sample_goal(&self, rng: &mut dyn RngCore) -> Vec<f64> {
        let (lo, hi) = (self.config.radius_min, self.config.radius_max);
        let r = (lo * lo + rng.random::<f64>() * (hi * hi - lo * lo)).sqrt();
        let angle = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        vec![r * angle.cos(), r * angle.sin()]
    }

    fn distance(&self, state: &[f64], goal: &[f64]) -> f64 {
        let q = std::array::from_fn(|i| state[i]);
        let p = end_effector(&self.lengths, &q);
        (p[0] - goal[0]).hypot(p[1] - goal[1])
    }

    fn success_radius(&self) -> f64 {
        self.config.success_radius
    }
}

#[cfg(test)]
mod tests {
    use super::super::kinematics::end_effector_f32;
    use super::*;
    use rand::SeedableRng;

    /// The batched costs (37 rows: two whole blocks and a partial one, added to what is there)
    /// bitwise equal the cost of the row-by-row forward kinematics.
    #[test]
    fn batched_costs_match_the_row_by_row_kinematics() -> Result<()> {
        let task = ReachingTask::new(ReachConfig::default(), &ArmParams::default())?;
        let n = 37;
        let states: Vec<f32> = (0..n * 6).map(|i| (i as f32 * 0.917).sin() * 4.0).collect();
        let actions: Vec<f32> = (0..n * 3).map(|i| (i as f32 * 0.3).cos()).collect();
        let goal = [0.3f32, -0.4];
        let mut costs: Vec<f32> = (0..n).map(|i| i as f32).collect();
        task.add_stage_costs(&states, &actions, &goal, &mut costs);
        for i in 0..n {
            let ee = end_effector_f32(&task.lengths_f32, &states[i * 6..(i + 1) * 6]);
            let c = task.cost_at(ee, &actions[i * 3..(i + 1) * 3], &goal);
            assert_eq!(costs[i], i as f32 + c, "row {i}");
        }
        Ok(())
    }

    #[test]
    fn targets_fill_the_annulus() -> Result<()> {
        let task = ReachingTask::new(ReachConfig::default(), &ArmParams::default())?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let radii: Vec<f64> = (0..2000)
            .map(|_| {
                let g = task.sample_goal(&mut rng);
                g[0].hypot(g[1])
            })
            .collect();
        assert!(radii.iter().all(|r| (0.30..=0.80).contains(r)));
        // Uniform over the area: the median radius is sqrt((lo^2 + hi^2) / 2).
        let mut sorted = radii.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        assert!(
            (median - ((0.09f64 + 0.64) / 2.0).sqrt()).abs() < 0.02,
            "{median}"
        );
        Ok(())
    }

    #[test]
    fn unreachable_annulus_is_rejected() {
        let config = ReachConfig {
            radius_max: 1.5,
            ..Default::default()
        };
        let err = ReachingTask::new(config, &ArmParams::default()).err();
        assert!(
            matches!(err, Some(Error::InvalidConfig { field, .. }) if field == "task.radius_max")
        );
    }

    #[test]
    fn cost_is_squared_distance_plus_action_penalty() -> Result<()> {
        let task = ReachingTask::new(ReachConfig::default(), &ArmParams::default())?;
        let state = [0.0f32; 6]; // straight arm, end effector at (0.9, 0)
        let c = task.stage_cost(&state, &[1.0, 0.0, 0.0], &[0.9, 0.1]);
        assert!((c - (0.01 + 0.01)).abs() < 1e-6, "{c}");
        assert!((task.distance(&[0.0; 6], &[0.9, 0.1]) - 0.1).abs() < 1e-12);
        Ok(())
    }
}
