//! The task interface: a stage cost (a [`Cost`]) with goals to draw and a success criterion.

use rand::RngCore;

use super::Cost;

/// What the agent is asked to do in an environment.
///
/// The stage cost ([`Cost`]) is a pure function of `(state, action, goal)`, in `f32` because
/// planners evaluate it on predicted states in their inner loop; success is judged in `f64` on
/// true states.
///
/// ```
/// use mneme::env::{Cost, Task, point_mass::PointMassTask};
///
/// let task = PointMassTask::default();
/// let goal = [0.5];
/// // At the goal, at rest and with no action, the cost is zero.
/// assert_eq!(task.stage_cost(&[0.5, 0.0], &[0.0], &[0.5]), 0.0);
/// assert!(task.stage_cost(&[0.0, 0.0], &[0.0], &[0.5]) > 0.0);
/// assert!(task.is_success(&[0.499, 0.0], &goal));
/// ```
pub trait Task: Cost {
    /// Draws a goal (e.g. a reaching target).
    fn sample_goal(&self, rng: &mut dyn RngCore) -> Vec<f64>;

    /// Task-space distance between `state` and `goal` (metres for reaching).
    fn distance(&self, state: &[f64], goal: &[f64]) -> f64;

    /// Distance below which the task counts as achieved.
    fn success_radius(&self) -> f64;

    /// Whether `state` achieves `goal`.
    fn is_success(&self, state: &[f64], goal: &[f64]) -> bool {
        self.distance(state, goal) <= self.success_radius()
    }
}
