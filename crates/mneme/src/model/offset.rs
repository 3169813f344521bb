//! Offset-free MPC's disturbance estimate (Muske and Badgwell 2002, Pannocchia and Rawlings
//! 2003): the mean one-step residual of the driving model over the last few transitions of the
//! episode, added as a constant to every step the planner predicts
//! ([`super::WorldDynamics::set_output_offset`]). A model that is slightly wrong near the target
//! otherwise settles where *it* believes the target is reached: a steady-state offset that
//! replanning alone never removes.

use std::collections::VecDeque;

use super::{Predictive, WorldModel};
use crate::{Error, Result};

/// The last `window` transitions `(x, y)` of the current episode and the mean residual of a
/// model on them.
#[derive(Clone, Debug)]
pub struct OffsetEstimator {
    window: usize,
    inputs: VecDeque<Vec<f64>>,
    targets: VecDeque<Vec<f64>>,
}

impl OffsetEstimator {
    /// An estimator over the last `window` transitions (0: always a zero offset).
    pub fn new(window: usize) -> Self {
        Self {
            window,
            inputs: VecDeque::with_capacity(window),
            targets: VecDeque::with_capacity(window),
        }
    }

    /// Forgets the episode's transitions (at episode start).
    pub fn reset(&mut self) {
        self.inputs.clear();
        self.targets.clear();
    }

    /// Records one transition: model input `x`, observed displacement `y`.
    pub fn push(&mut self, x: &[f64], y: &[f64]) {
        if self.window == 0 {
            return;
        }
        if self.inputs.len() == self.window {
            self.inputs.pop_front();
            self.targets.pop_front();
        }
        self.inputs.push_back(x.to_vec());
        self.targets.push_back(y.to_vec());
    }

    /// The mean of `y - E[y | x]` under `model` over the recorded transitions (zeros when none).
    pub fn offset(&self, model: &WorldModel) -> Result<Vec<f64>> {
        self.offset_under(&Predictive::Bayesian(model))
    }

    /// [`OffsetEstimator::offset`] under any [`Predictive`] (an ensemble's: its members'
    /// average mean).
    pub fn offset_under(&self, predictive: &Predictive<'_>) -> Result<Vec<f64>> {
        let p = predictive.output_dim();
        let mut out = vec![0.0; p];
        if self.inputs.is_empty() {
            return Ok(out);
        }
        let x: Vec<f64> = self.inputs.iter().flatten().copied().collect();
        let mean = predictive.predict_mean(&x)?;
        let n = self.inputs.len();
        for (pred, y) in mean.chunks_exact(p).zip(&self.targets) {
            if y.len() != p {
                return Err(Error::dims("offset target", p, y.len()));
            }
            for ((o, m), t) in out.iter_mut().zip(pred).zip(y) {
                *o += (t - m) / n as f64;
            }
        }
        Ok(out)
    }
}
