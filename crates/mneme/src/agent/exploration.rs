//! Exploration while the memory is empty: colored-noise actions (smooth for exponents near 2,
//! so that the system moves rather than jitters in place).

use rand::RngCore;
use serde::{Deserialize, Serialize};

use crate::env::EnvSpec;
use crate::plan::ColoredNoise;
use crate::{Error, Result};

/// `[exploration]`: the actions of an episode that begins with an empty memory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExplorationConfig {
    /// Control steps of one colored-noise sequence, at least 1 (default 100 = 1 s on the arm, as
    /// in the paper); a longer episode draws the next sequence.
    pub steps: usize,
    /// Power-law exponent of the colored-noise actions along time, finite and >= 0 (0 white,
    /// default 2 smooth), so that the system actually moves rather than jittering in place.
    pub colored_noise_exponent: f64,
    /// Scale of the unit-variance noise before clipping to [-1, 1], > 0 (default 0.6); the action
    /// is that value mapped onto the action bounds (their centre plus it times their half-width).
    pub amplitude: f64,
}

impl Default for ExplorationConfig {
    fn default() -> Self {
        Self {
            steps: 100,
            colored_noise_exponent: 2.0,
            amplitude: 0.6,
        }
    }
}

impl ExplorationConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 {
            return Err(Error::config("exploration.steps", "must be at least 1"));
        }
        let a = self.amplitude;
        if !(a.is_finite() && a > 0.0) {
            return Err(Error::config(
                "exploration.amplitude",
                format!("must be positive, got {a}"),
            ));
        }
        ColoredNoise::new(self.colored_noise_exponent, self.steps)
            .map_err(|e| Error::config("exploration.colored_noise_exponent", e.to_string()))?;
        Ok(())
    }
}

/// One exploration sequence, `config.steps` actions within `spec`'s bounds: per action
/// component in turn, a colored-noise sequence drawn from `rng`.
pub fn exploration_actions(
    config: &ExplorationConfig,
    spec: &EnvSpec,
    rng: &mut dyn RngCore,
) -> Result<Vec<Vec<f64>>> {
    let n = config.steps;
    let noise = ColoredNoise::new(config.colored_noise_exponent, n)?;
    let mut sequences = vec![vec![0.0f32; n]; spec.action_dim];
    for s in &mut sequences {
        noise.sample(rng, s);
    }
    Ok((0..n)
        .map(|t| {
            (0..spec.action_dim)
                .map(|j| {
                    let (lo, hi) = (spec.action_low[j], spec.action_high[j]);
                    let v = (config.amplitude * f64::from(sequences[j][t])).clamp(-1.0, 1.0);
                    0.5 * (lo + hi) + 0.5 * (hi - lo) * v
                })
                .collect()
        })
        .collect())
}
