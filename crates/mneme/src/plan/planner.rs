//! The planner side: objectives over action sequences, the [`Planner`] interface, action bounds.

use rand::RngCore;

use crate::env::EnvSpec;
use crate::{Error, Result};

/// The cost a non-finite objective value is replaced by: finite, and worse than any real cost.
pub const NON_FINITE_COST: f32 = f32::MAX;

/// Anything a planner can minimise: the cost of each of a batch of action sequences.
///
/// `sequences` holds `costs.len()` sequences of `horizon` steps of `action_dim` actions, row-major
/// (sequence, then time, then action component). The planner knows nothing of models; a rollout
/// ([`crate::plan::Rollout`]) turns a dynamics model and a task into an objective. Non-finite costs
/// are allowed: planners rank them last.
///
/// ```
/// use mneme::plan::{FnObjective, Objective};
/// use rand::SeedableRng;
///
/// // Distance of the first action to 0.5, for sequences of horizon 2 and one action component.
/// let mut obj = FnObjective(|seq: &[f32]| (seq[0] - 0.5).abs());
/// let mut costs = [0.0f32; 2];
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// obj.evaluate(&[0.5, 0.0, 1.5, 0.0], 2, &mut costs, &mut rng)?;
/// assert_eq!(costs, [0.0, 1.0]);
/// # Ok::<(), mneme::Error>(())
/// ```
pub trait Objective {
    /// Writes the cost of each sequence into `costs`; `rng` is the planner's stream, for
    /// objectives that sample (particles, model noise).
    fn evaluate(
        &mut self,
        sequences: &[f32],
        horizon: usize,
        costs: &mut [f32],
        rng: &mut dyn RngCore,
    ) -> Result<()>;
}

/// An [`Objective`] from a closure that costs one sequence (`horizon x action_dim`) at a time.
#[derive(Clone, Debug)]
pub struct FnObjective<F>(pub F);

impl<F: FnMut(&[f32]) -> f32> Objective for FnObjective<F> {
    fn evaluate(
        &mut self,
        sequences: &[f32],
        _horizon: usize,
        costs: &mut [f32],
        _rng: &mut dyn RngCore,
    ) -> Result<()> {
        if costs.is_empty() {
            return Ok(());
        }
        let d = sequences.len() / costs.len();
        for (c, seq) in costs.iter_mut().zip(sequences.chunks_exact(d)) {
            *c = (self.0)(seq);
        }
        Ok(())
    }
}

/// A sampling-based optimiser of action sequences used as a receding-horizon controller.
///
/// ```
/// use mneme::plan::{ActionBounds, FnObjective, Icem, IcemSettings, Planner};
/// use rand::SeedableRng;
///
/// let bounds = ActionBounds::new(vec![-1.0], vec![1.0])?;
/// let settings = IcemSettings { horizon: 5, ..Default::default() };
/// let mut planner = Icem::new(settings, bounds)?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// // Every action of the sequence should be 0.5.
/// let mut obj = FnObjective(|s: &[f32]| s.iter().map(|u| (u - 0.5).powi(2)).sum());
/// let action = planner.plan(&mut obj, &mut rng)?;
/// assert!((action[0] - 0.5).abs() < 0.1);
/// # Ok::<(), mneme::Error>(())
/// ```
pub trait Planner {
    /// Planning horizon H in control steps.
    fn horizon(&self) -> usize;

    /// Number of action components a.
    fn action_dim(&self) -> usize;

    /// Forgets everything carried between control steps (call at the start of an episode).
    fn reset(&mut self);

    /// Optimises the objective and returns the first action to execute (length a). The state kept
    /// for warm-starting the next control step is advanced by one step.
    fn plan(&mut self, objective: &mut dyn Objective, rng: &mut dyn RngCore) -> Result<&[f32]>;

    /// The whole sequence chosen by the last [`Planner::plan`] (H x a), before the shift.
    fn sequence(&self) -> &[f32];

    /// The objective value of the chosen sequence as evaluated in the last call (for execute-mean
    /// without the mean as a sample, the best sampled sequence's cost).
    fn cost(&self) -> f32;

    /// Number of sequences evaluated per [`Planner::plan`] call.
    fn budget(&self) -> usize;
}

/// Per-component action bounds `[low, high]` in `f32`.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionBounds {
    low: Vec<f32>,
    high: Vec<f32>,
}

impl ActionBounds {
    /// Bounds with `low[i] < high[i]`, all finite.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<Self> {
        if low.len() != high.len() {
            return Err(Error::dims("action bounds", low.len(), high.len()));
        }
        if low.is_empty() {
            return Err(Error::config("action_low", "needs at least one component"));
        }
        for (i, (l, h)) in low.iter().zip(&high).enumerate() {
            if !(l.is_finite() && h.is_finite() && l < h) {
                return Err(Error::config(
                    format!("action_bounds[{i}]"),
                    format!("need finite low < high, got [{l}, {h}]"),
                ));
            }
        }
        Ok(Self { low, high })
    }

    /// The bounds of an environment.
    pub fn from_spec(spec: &EnvSpec) -> Result<Self> {
        Self::new(
            spec.action_low.iter().map(|&v| v as f32).collect(),
            spec.action_high.iter().map(|&v| v as f32).collect(),
        )
    }

    /// Number of components.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Lower bounds.
    pub fn low(&self) -> &[f32] {
        &self.low
    }

    /// Upper bounds.
    pub fn high(&self) -> &[f32] {
        &self.high
    }
}

/// Replaces non-finite costs by [`NON_FINITE_COST`] and writes into `order` the indices
/// `0..costs.len()` sorted by increasing cost, ties in sample order (an unstable sort on the
/// total order (cost, index): deterministic, and allocation-free at any population size).
pub(crate) fn rank(costs: &mut [f32], order: &mut Vec<usize>) {
    for c in costs.iter_mut() {
        if !c.is_finite() {
            *c = NON_FINITE_COST;
        }
    }
    order.clear();
    order.extend(0..costs.len());
    order.sort_unstable_by(|&i, &j| costs[i].total_cmp(&costs[j]).then(i.cmp(&j)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_costs_rank_last() {
        let mut costs = [f32::NAN, 3.0, f32::NEG_INFINITY, 1e30, f32::INFINITY, -2.0];
        let mut order = Vec::new();
        rank(&mut costs, &mut order);
        assert_eq!(&order[..3], &[5, 1, 3]);
        assert!(costs.iter().all(|c| c.is_finite()));
        assert_eq!(costs[0], NON_FINITE_COST);
        assert_eq!(costs[2], NON_FINITE_COST);
    }

    #[test]
    fn bounds_are_validated() {
        assert!(ActionBounds::new(vec![1.0], vec![1.0]).is_err());
        assert!(ActionBounds::new(vec![0.0], vec![f32::NAN]).is_err());
        assert!(ActionBounds::new(vec![0.0, 0.0], vec![1.0]).is_err());
        assert!(ActionBounds::new(vec![-1.0, 0.0], vec![1.0, 2.0]).is_ok());
    }
}
