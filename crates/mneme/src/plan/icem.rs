//! iCEM (Pinneri et al. 2020), with plain CEM as a preset of the same machinery.

use rand::RngCore;
use serde::{Deserialize, Serialize};

use super::noise::ColoredNoise;
use super::planner::{ActionBounds, Objective, Planner, rank};
use crate::{Error, Result};

/// Which action sequence's first action is executed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Execute {
    /// The lowest-cost sequence of the last iteration (iCEM).
    Best,
    /// The final sampling mean (PETS CEM): the default. Over a learned model the best sample
    /// is partly the one whose rollout the model's errors favour most; the mean averages over
    /// the elites (measurements: docs/EXPERIMENTS.md, "Executing the mean").
    #[default]
    Mean,
}

/// Settings of [`Icem`]; names follow Pinneri et al. (2020) and mbrl-lib.
///
/// The defaults are iCEM's "blitz" / PETS-reacher settings (DESIGN.md §5). The brown-noise
/// exponent 2 is the low end of the paper's 2-2.5 range for manipulation-like tasks: smooth,
/// low-frequency sequences suit a torque-controlled arm holding a target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcemSettings {
    /// Samples N in the first iteration.
    pub population_size: usize,
    /// Elites K refitted each iteration.
    pub num_elites: usize,
    /// CEM iterations per control step.
    pub num_iterations: usize,
    /// gamma: iteration i samples `max(2 K, ceil(N / gamma^i))` sequences (>= 1).
    pub population_decay_factor: f64,
    /// Fraction of the elites carried into the next iteration (and, shifted, into the next step).
    pub keep_elite_frac: f64,
    /// Momentum: new mean = alpha old + (1 - alpha) elite mean (same for std), in [0, 1).
    pub alpha: f64,
    /// beta: power-law exponent of the noise PSD along the horizon (0 = white).
    pub colored_noise_exponent: f64,
    /// Planning horizon H in control steps.
    pub horizon: usize,
    /// Initial (and per-step reset) std as a fraction of `high - low`.
    pub init_std_frac: f64,
    /// Execute the best sequence or the mean.
    pub execute: Execute,
    /// Shift the mean to the next control step instead of restarting from the midpoint.
    pub warm_start: bool,
    /// Carry the kept elites, shifted by one step, into the next control step.
    pub shift_elites: bool,
    /// Evaluate the mean as one of the samples of the last iteration.
    pub add_mean_sample: bool,
}

impl Default for IcemSettings {
    fn default() -> Self {
        Self {
            population_size: 100,
            num_elites: 10,
            num_iterations: 3,
            population_decay_factor: 1.25,
            keep_elite_frac: 0.3,
            alpha: 0.1,
            colored_noise_exponent: 2.0,
            horizon: 30,
            init_std_frac: 0.25,
            execute: Execute::Mean,
            warm_start: true,
            shift_elites: true,
            add_mean_sample: true,
        }
    }
}

impl IcemSettings {
    /// Plain CEM as in PETS: white noise, no population decay, no kept or shifted elites, no mean
    /// sample, execute the mean; the mean is still warm-started.
    pub fn plain_cem(population_size: usize, num_elites: usize, num_iterations: usize) -> Self {
        Self {
            population_size,
            num_elites,
            num_iterations,
            population_decay_factor: 1.0,
            keep_elite_frac: 0.0,
            colored_noise_exponent: 0.0,
            execute: Execute::Mean,
            shift_elites: false,
            add_mean_sample: false,
            ..Self::default()
        }
    }

    /// Checks every range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("population_size", self.population_size),
            ("num_elites", self.num_elites),
            ("num_iterations", self.num_iterations),
            ("horizon", self.horizon),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(Error::config(field, "must be at least 1"));
            }
        }
        if self.num_elites > self.population_size {
            return Err(Error::config(
                "num_elites",
                "must not exceed population_size",
            ));
        }
        let gamma = self.population_decay_factor;
        if !(gamma.is_finite() && gamma >= 1.0) {
            return Err(Error::config(
                "population_decay_factor",
                format!("must be finite and >= 1, got {gamma}"),
            ));
        }
        if !(0.0..=1.0).contains(&self.keep_elite_frac) {
            return Err(Error::config("keep_elite_frac", "must be in [0, 1]"));
        }
        if !(0.0..1.0).contains(&self.alpha) {
            return Err(Error::config("alpha", "must be in [0, 1)"));
        }
        if !(self.init_std_frac.is_finite() && self.init_std_frac > 0.0) {
            return Err(Error::config(
                "init_std_frac",
                "must be positive and finite",
            ));
        }
        ColoredNoise::new(self.colored_noise_exponent, self.horizon).map(|_| ())
    }

    /// Sequences sampled in iteration `i`: `max(2 K, ceil(N / gamma^i))`.
    pub fn population_at(&self, i: usize) -> usize {
        let decayed = (self.population_size as f64 / self.population_decay_factor.powi(i as i32))
            .ceil() as usize;
        decayed.max(2 * self.num_elites)
    }

    /// Elites kept per iteration: `round(keep_elite_frac K)`.
    pub fn num_kept(&self) -> usize {
        (self.keep_elite_frac * self.num_elites as f64).round() as usize
    }
}

/// The improved cross-entropy method: colored-noise samples, population decay, kept and shifted
/// elites, the mean as a sample, warm start; see [`IcemSettings`].
#[derive(Clone, Debug)]
pub struct Icem {
    s: IcemSettings,
    bounds: ActionBounds,
    noise: ColoredNoise,
    /// d = H a, the length of one sequence.
    d: usize,
    init_mean: Vec<f32>,
    init_std: Vec<f32>,
    mean: Vec<f32>,
    std: Vec<f32>,
    /// Best-first elites of the last iteration (K x d), of which `num_elites_held` are valid.
    elites: Vec<f32>,
    num_elites_held: usize,
    population: Vec<f32>,
    costs: Vec<f32>,
    order: Vec<usize>,
    tmp: Vec<f32>,
    chosen: Vec<f32>,
    chosen_cost: f32,
}

impl Icem {
    /// Validates the settings and preallocates every buffer.
    pub fn new(settings: IcemSettings, bounds: ActionBounds) -> Result<Self> {
        settings.validate()?;
        let (h, a) = (settings.horizon, bounds.dim());
        let d = h * a;
        let noise = ColoredNoise::new(settings.colored_noise_exponent, h)?;
        let mid = |c: usize| 0.5 * (bounds.low()[c] + bounds.high()[c]);
        let width = |c: usize| bounds.high()[c] - bounds.low()[c];
        let init_mean: Vec<f32> = (0..d).map(|k| mid(k % a)).collect();
        let frac = settings.init_std_frac as f32;
        let init_std: Vec<f32> = (0..d).map(|k| frac * width(k % a)).collect();
        let max_pop = (0..settings.num_iterations)
            .map(|i| settings.population_at(i))
            .max()
            .unwrap_or(1);
        let k = settings.num_elites;
        Ok(Self {
            noise,
            d,
            mean: init_mean.clone(),
            std: init_std.clone(),
            init_mean,
            init_std,
            elites: vec![0.0; k * d],
            num_elites_held: 0,
            population: vec![0.0; max_pop * d],
            costs: vec![0.0; max_pop],
            order: Vec::with_capacity(max_pop),
            tmp: vec![0.0; h],
            chosen: vec![0.0; d],
            chosen_cost: f32::NAN,
            s: settings,
            bounds,
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &IcemSettings {
        &self.s
    }

    /// Fills population rows `rows` with clipped samples around the mean.
    fn sample_rows(&mut self, rows: std::ops::Range<usize>, rng: &mut dyn RngCore) {
        let (h, a, d) = (self.s.horizon, self.bounds.dim(), self.d);
        for row in self.population[rows.start * d..rows.end * d].chunks_exact_mut(d) {
            for c in 0..a {
                self.noise.sample(rng, &mut self.tmp);
                let (lo, hi) = (self.bounds.low()[c], self.bounds.high()[c]);
                for t in 0..h {
                    let k = t * a + c;
                    row[k] = (self.mean[k] + self.std[k] * self.tmp[t]).clamp(lo, hi);
                }
            }
        }
    }

    /// Refits mean and std to the best-first elites, with momentum alpha.
    fn refit(&mut self, num_elites: usize) {
        let (alpha, d) = (self.s.alpha as f32, self.d);
        let elites = &self.elites[..num_elites * d];
        let inv = 1.0 / num_elites as f32;
        for k in 0..d {
            let m = elites.iter().skip(k).step_by(d).sum::<f32>() * inv;
            let v = elites
                .iter()
                .skip(k)
                .step_by(d)
                .map(|&x| (x - m) * (x - m))
                .sum::<f32>()
                * inv;
            self.mean[k] = alpha * self.mean[k] + (1.0 - alpha) * m;
            self.std[k] = alpha * self.std[k] + (1.0 - alpha) * v.sqrt();
        }
    }

    /// Shifts mean and kept elites one control step ahead.
    fn shift(&mut self) {
        let (a, d) = (self.bounds.dim(), self.d);
        if self.s.warm_start {
            self.mean.copy_within(a.., 0);
            self.mean[d - a..].copy_from_slice(&self.init_mean[d - a..]);
        } else {
            self.mean.copy_from_slice(&self.init_mean);
        }
        if self.s.shift_elites {
            // Each elite moves one step earlier; its last action stays in place (held).
            for e in self.elites.chunks_exact_mut(d).take(self.num_elites_held) {
                e.copy_within(a.., 0);
            }
        } else {
            self.num_elites_held = 0;
        }
    }
}

impl Planner for Icem {
    fn horizon(&self) -> usize {
        self.s.horizon
    }

    fn action_dim(&self) -> usize {
        self.bounds.dim()
    }

    fn reset(&mut self) {
        self.mean.copy_from_slice(&self.init_mean);
        self.num_elites_held = 0;
    }

    fn plan(&mut self, objective: &mut dyn Objective, rng: &mut dyn RngCore) -> Result<&[f32]> {
        let (d, k) = (self.d, self.s.num_elites);
        self.std.copy_from_slice(&self.init_std);
        let last = self.s.num_iterations - 1;
        for i in 0..=last {
            let n = self.s.population_at(i);
            let kept = self.s.num_kept().min(self.num_elites_held);
            let with_mean = usize::from(i == last && self.s.add_mean_sample);
            let fresh = n - kept - with_mean;
            self.sample_rows(0..fresh, rng);
            self.population[fresh * d..(fresh + kept) * d]
                .copy_from_slice(&self.elites[..kept * d]);
            if with_mean == 1 {
                self.population[(n - 1) * d..n * d].copy_from_slice(&self.mean);
            }
            let costs = &mut self.costs[..n];
            objective.evaluate(&self.population[..n * d], self.s.horizon, costs, rng)?;
            rank(costs, &mut self.order);
            for (j, &r) in self.order.iter().take(k).enumerate() {
                self.elites[j * d..(j + 1) * d]
                    .copy_from_slice(&self.population[r * d..(r + 1) * d]);
            }
            self.num_elites_held = k;
            self.refit(k);
        }
        match self.s.execute {
            Execute::Best => self.chosen.copy_from_slice(&self.elites[..d]),
            Execute::Mean => self.chosen.copy_from_slice(&self.mean),
        }
        self.chosen_cost = self.costs[self.order[0]];
        self.shift();
        Ok(&self.chosen[..self.bounds.dim()])
    }

    fn sequence(&self) -> &[f32] {
        &self.chosen
    }

    fn cost(&self) -> f32 {
        self.chosen_cost
    }

    fn budget(&self) -> usize {
        (0..self.s.num_iterations)
            .map(|i| self.s.population_at(i))
            .sum()
    }
}

#[cfg(test)]
#[path = "icem_tests.rs"]
mod tests;
