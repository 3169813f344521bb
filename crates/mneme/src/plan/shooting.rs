//! Random shooting: the simplest baseline planner.

use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use super::planner::{ActionBounds, Objective, Planner, rank};
use crate::{Error, Result};

/// Settings of [`RandomShooting`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomShootingSettings {
    /// Sequences sampled (uniformly within the bounds) per control step.
    pub population_size: usize,
    /// Planning horizon H in control steps.
    pub horizon: usize,
}

impl Default for RandomShootingSettings {
    fn default() -> Self {
        // The default iCEM budget: 100 + 80 + 64 sequences.
        Self {
            population_size: 244,
            horizon: 30,
        }
    }
}

impl RandomShootingSettings {
    /// Checks every range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.population_size == 0 {
            return Err(Error::config("population_size", "must be at least 1"));
        }
        if self.horizon == 0 {
            return Err(Error::config("horizon", "must be at least 1"));
        }
        Ok(())
    }
}

/// Samples action sequences uniformly within the bounds, independently at every step, and
/// executes the first action of the best one. Nothing is carried between control steps.
#[derive(Clone, Debug)]
pub struct RandomShooting {
    s: RandomShootingSettings,
    bounds: ActionBounds,
    population: Vec<f32>,
    costs: Vec<f32>,
    order: Vec<usize>,
    chosen: Vec<f32>,
    chosen_cost: f32,
}

impl RandomShooting {
    /// Validates the settings and preallocates every buffer.
    pub fn new(settings: RandomShootingSettings, bounds: ActionBounds) -> Result<Self> {
        settings.validate()?;
        let d = settings.horizon * bounds.dim();
        Ok(Self {
            population: vec![0.0; settings.population_size * d],
            costs: vec![0.0; settings.population_size],
            order: Vec::with_capacity(settings.population_size),
            chosen: vec![0.0; d],
            chosen_cost: f32::NAN,
            s: settings,
            bounds,
        })
    }
}

impl Planner for RandomShooting {
    fn horizon(&self) -> usize {
        self.s.horizon
    }

    fn action_dim(&self) -> usize {
        self.bounds.dim()
    }

    fn reset(&mut self) {}

    fn plan(&mut self, objective: &mut dyn Objective, rng: &mut dyn RngCore) -> Result<&[f32]> {
        let a = self.bounds.dim();
        for (k, x) in self.population.iter_mut().enumerate() {
            let c = k % a;
            *x = rng.random_range(self.bounds.low()[c]..=self.bounds.high()[c]);
        }
        objective.evaluate(&self.population, self.s.horizon, &mut self.costs, rng)?;
        rank(&mut self.costs, &mut self.order);
        let (d, best) = (self.chosen.len(), self.order[0]);
        self.chosen
            .copy_from_slice(&self.population[best * d..(best + 1) * d]);
        self.chosen_cost = self.costs[best];
        Ok(&self.chosen[..a])
    }

    fn sequence(&self) -> &[f32] {
        &self.chosen
    }

    fn cost(&self) -> f32 {
        self.chosen_cost
    }

    fn budget(&self) -> usize {
        self.s.population_size
    }
}
