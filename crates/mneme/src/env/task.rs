//! The task interface: a stage cost that is a pure function of (state, action, goal).

use rand::RngCore;

/// What the agent is asked to do in an environment.
///
/// The stage cost is a pure function of `(state, action, goal)`, in `f32` because planners
/// evaluate it on predicted states in their inner loop; success is judged in `f64` on true states.
///
/// ```
/// use mneme::env::{Task, point_mass::PointMassTask};
///
/// let task = PointMassTask::default();
/// let goal = [0.5];
/// // At the goal, at rest and with no action, the cost is zero.
/// assert_eq!(task.stage_cost(&[0.5, 0.0], &[0.0], &[0.5]), 0.0);
/// assert!(task.stage_cost(&[0.0, 0.0], &[0.0], &[0.5]) > 0.0);
/// assert!(task.is_success(&[0.499, 0.0], &goal));
/// ```
pub trait Task {
    /// Dimension of a goal vector.
    fn goal_dim(&self) -> usize;

    /// Draws a goal (e.g. a reaching target).
    fn sample_goal(&self, rng: &mut dyn RngCore) -> Vec<f64>;

    /// Cost of being in `state` and applying `action` for one control period.
    fn stage_cost(&self, state: &[f32], action: &[f32], goal: &[f32]) -> f32;

    /// Adds the stage cost of each row of `states` (n x p, row-major) and `actions` (n x a) to
    /// `costs` (n). The default loops over [`Task::stage_cost`].
    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]) {
        let n = costs.len();
        if n == 0 {
            return;
        }
        let (p, a) = (states.len() / n, actions.len() / n);
        for (i, c) in costs.iter_mut().enumerate() {
            *c += self.stage_cost(
                &states[i * p..(i + 1) * p],
                &actions[i * a..(i + 1) * a],
                goal,
            );
        }
    }

    /// Task-space distance between `state` and `goal` (metres for reaching).
    fn distance(&self, state: &[f64], goal: &[f64]) -> f64;

    /// Distance below which the task counts as achieved.
    fn success_radius(&self) -> f64;

    /// Whether `state` achieves `goal`.
    fn is_success(&self, state: &[f64], goal: &[f64]) -> bool {
        self.distance(state, goal) <= self.success_radius()
    }
}
