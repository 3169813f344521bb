//! The Jacobian-transpose PD controller: the first baseline and a test oracle for the arm.
//!
//! tau = J^T (k_p e - k_d J qdot) - k_q qdot with e = target - p_ee, clipped to the torque limits;
//! it knows the variant's actuation, so it inverts it: u = P_e^T tau / tau_max (P_e is a signed
//! permutation, hence orthogonal).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::dynamics::DOF;
use super::kinematics::{end_effector, jacobian};
use super::reach::ReachingTask;
use super::{Arm3, split};
use crate::Result;
use crate::env::{Env, Task};

/// Gains of [`JacobianPd`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JacobianPd {
    /// Task-space stiffness (N/m).
    pub kp: f64,
    /// Task-space damping (N s/m).
    pub kd: f64,
    /// Joint-space damping (N m s/rad), which also damps the null-space motion.
    pub kq: f64,
}

impl Default for JacobianPd {
    fn default() -> Self {
        Self {
            kp: 500.0,
            kd: 40.0,
            kq: 0.3,
        }
    }
}

impl JacobianPd {
    /// The action that realises the PD torque on `arm` in `state` towards `target`.
    pub fn action(&self, arm: &Arm3, state: &[f64], target: &[f64]) -> [f64; DOF] {
        let (q, qd) = split(state);
        let l = &arm.params().link_lengths;
        let p = end_effector(l, &q);
        let jac = jacobian(l, &q);
        let v: [f64; 2] = std::array::from_fn(|i| (0..DOF).map(|j| jac[i][j] * qd[j]).sum());
        let force: [f64; 2] =
            std::array::from_fn(|i| self.kp * (target[i] - p[i]) - self.kd * v[i]);
        let tau: [f64; DOF] =
            std::array::from_fn(|j| jac[0][j] * force[0] + jac[1][j] * force[1] - self.kq * qd[j]);
        let actuation = arm.actuation();
        let limits = arm.params().torque_limits;
        std::array::from_fn(|j| {
            let pt_tau: f64 = (0..DOF).map(|i| actuation[i][j] * tau[i]).sum();
            (pt_tau / limits[j]).clamp(-1.0, 1.0)
        })
    }
}

/// Outcome of running a controller on a set of seeded targets.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReachReport {
    /// Targets tried.
    pub targets: usize,
    /// Targets reached within the time limit.
    pub successes: usize,
    /// successes / targets.
    pub success_rate: f64,
    /// Median time (s) to first come within the success radius, over successful targets.
    pub median_time_s: Option<f64>,
    /// Longest such time (s).
    pub max_time_s: Option<f64>,
    /// Mean end-effector distance (m) to the target at the time limit.
    pub mean_final_distance_m: f64,
}

/// Runs the PD controller from reset on `targets` targets drawn from `seed`, each for at most
/// `max_time_s`, and reports how many it reaches; `progress` is called after each target.
pub fn evaluate(
    arm: &mut Arm3,
    task: &ReachingTask,
    pd: &JacobianPd,
    targets: usize,
    max_time_s: f64,
    seed: u64,
    progress: &mut dyn FnMut(),
) -> Result<ReachReport> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let steps = (max_time_s / arm.spec().dt).round() as usize;
    let mut times = Vec::new();
    let mut final_distance = 0.0;
    for _ in 0..targets {
        let goal = task.sample_goal(&mut rng);
        let mut state = arm.reset(&mut rng);
        let mut reached = None;
        for step in 1..=steps {
            let u = pd.action(arm, &state, &goal);
            state = arm.step(&u)?;
            if reached.is_none() && task.is_success(&state, &goal) {
                reached = Some(step as f64 * arm.spec().dt);
            }
        }
        final_distance += task.distance(&state, &goal);
        times.extend(reached);
        progress();
    }
    times.sort_by(f64::total_cmp);
    Ok(ReachReport {
        targets,
        successes: times.len(),
        success_rate: times.len() as f64 / targets.max(1) as f64,
        median_time_s: times.get(times.len() / 2).copied(),
        max_time_s: times.last().copied(),
        mean_final_distance_m: final_distance / targets.max(1) as f64,
    })
}
