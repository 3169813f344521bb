//! Stage costs over batched states and actions: what the planner minimises.

use crate::error::check_finite;
use crate::{Error, Result};

/// A stage cost, evaluated for a whole population of predicted states at once.
///
/// In `f32` because planners evaluate it on predicted states in their inner loop. The one
/// required method is batched; [`Cost::stage_cost`] evaluates one row through it.
///
/// ```
/// use mneme::env::{Cost, GoalCost};
///
/// // Reach x = goal with the first of two state components; penalise the action lightly.
/// let cost = GoalCost::new(vec![0], 0.01)?;
/// let mut c = [0.0f32; 2];
/// cost.add_stage_costs(&[0.5, 9.0, 0.0, 9.0], &[0.0, 1.0], &[0.5], &mut c);
/// assert_eq!(c[0], 0.0); // at the goal, no action
/// assert!((c[1] - (0.25 + 0.01)).abs() < 1e-6);
/// assert_eq!(cost.stage_cost(&[0.5, 9.0], &[0.0], &[0.5]), 0.0);
/// # Ok::<(), mneme::Error>(())
/// ```
pub trait Cost {
    /// Dimension of the goal vector the cost reads (0 for a cost without a goal).
    fn goal_dim(&self) -> usize;

    /// Adds the stage cost of each row of `states` (n x p, row-major) under `actions` (n x a)
    /// towards `goal` to `costs` (n; the row count is its length).
    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]);

    /// The stage cost of one `(state, action)`.
    fn stage_cost(&self, state: &[f32], action: &[f32], goal: &[f32]) -> f32 {
        let mut c = [0.0];
        self.add_stage_costs(state, action, goal, &mut c);
        c[0]
    }
}

/// Goal reaching: `sum_k (s[i_k] - g_k)^2 + action_weight |u|^2`, the goal vector holding one
/// target per chosen state index `i_k` (in the state's units).
#[derive(Clone, Debug, PartialEq)]
pub struct GoalCost {
    indices: Vec<usize>,
    action_weight: f32,
}

impl GoalCost {
    /// The cost on state components `indices` (distinct, at least one) with `action_weight`
    /// (finite, >= 0) on the squared action.
    pub fn new(indices: Vec<usize>, action_weight: f64) -> Result<Self> {
        if indices.is_empty() {
            return Err(Error::config("goal cost", "needs at least one state index"));
        }
        if let Some(i) = (1..indices.len()).find(|&i| indices[..i].contains(&indices[i])) {
            return Err(Error::config(
                "goal cost",
                format!("state index {} is given twice", indices[i]),
            ));
        }
        check_finite("goal cost action weight", &[action_weight])?;
        if action_weight < 0.0 {
            return Err(Error::config(
                "goal cost",
                format!("the action weight must be >= 0, got {action_weight}"),
            ));
        }
        Ok(Self {
            indices,
            action_weight: action_weight as f32,
        })
    }

    /// The state indices the goal is compared with.
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }
}

impl Cost for GoalCost {
    fn goal_dim(&self) -> usize {
        self.indices.len()
    }

    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]) {
        let n = costs.len();
        if n == 0 {
            return;
        }
        let (p, a) = (states.len() / n, actions.len() / n);
        for (r, c) in costs.iter_mut().enumerate() {
            let s = &states[r * p..(r + 1) * p];
            let e: f32 = self
                .indices
                .iter()
                .zip(goal)
                .map(|(&i, g)| (s[i] - g) * (s[i] - g))
                .sum();
            let u2: f32 = actions[r * a..(r + 1) * a].iter().map(|u| u * u).sum();
            *c += e + self.action_weight * u2;
        }
    }
}

/// Any batched cost from a closure `f(states, actions, goal, costs)` that adds each row's cost
/// to `costs` (the layout of [`Cost::add_stage_costs`]).
///
/// ```
/// use mneme::env::{Cost, FnCost};
///
/// // Keep the first state component near zero, whatever the goal.
/// let cost = FnCost::new(0, |s: &[f32], _u: &[f32], _g: &[f32], c: &mut [f32]| {
///     let p = s.len() / c.len();
///     for (r, c) in c.iter_mut().enumerate() {
///         *c += s[r * p].abs();
///     }
/// });
/// assert_eq!(cost.stage_cost(&[-2.0, 5.0], &[0.0], &[]), 2.0);
/// ```
pub struct FnCost<F> {
    goal_dim: usize,
    f: F,
}

impl<F> FnCost<F>
where
    F: Fn(&[f32], &[f32], &[f32], &mut [f32]),
{
    /// A cost reading a goal of `goal_dim` components through `f`.
    pub fn new(goal_dim: usize, f: F) -> Self {
        Self { goal_dim, f }
    }
}

impl<F> Cost for FnCost<F>
where
    F: Fn(&[f32], &[f32], &[f32], &mut [f32]),
{
    fn goal_dim(&self) -> usize {
        self.goal_dim
    }

    fn add_stage_costs(&self, states: &[f32], actions: &[f32], goal: &[f32], costs: &mut [f32]) {
        (self.f)(states, actions, goal, costs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_cost_checks_its_settings() {
        assert!(GoalCost::new(vec![], 0.0).is_err());
        let twice = GoalCost::new(vec![1, 0, 1], 0.0).unwrap_err().to_string();
        assert!(twice.contains("index 1 is given twice"), "{twice}");
        assert!(GoalCost::new(vec![0], -1.0).is_err());
        assert!(GoalCost::new(vec![0], f64::NAN).is_err());
    }

    /// Rows of different states and actions, added to what the buffer holds.
    #[test]
    fn goal_cost_adds_each_rows_cost() -> Result<()> {
        let cost = GoalCost::new(vec![2, 0], 0.5)?;
        assert_eq!(cost.goal_dim(), 2);
        let states = [1.0, 7.0, 2.0, 0.0, 7.0, 0.0];
        let actions = [1.0, 1.0, 0.0, 0.0];
        let mut costs = [10.0, 20.0];
        cost.add_stage_costs(&states, &actions, &[2.0, 1.0], &mut costs);
        // Row 0: s2 = 2 at goal 2, s0 = 1 at goal 1, u = (1, 1): 0.5 * 2.
        // Row 1: (0 - 2)^2 + (0 - 1)^2 = 5, no action.
        assert_eq!(costs, [11.0, 25.0]);
        Ok(())
    }
}
