//! Plain CEM settings (PETS), run by the iCEM machinery with every iCEM addition switched off.

use serde::{Deserialize, Serialize};

use super::icem::IcemSettings;

/// Settings of plain CEM as used by PETS: white Gaussian noise, a constant population, no kept or
/// shifted elites, no mean sample, execute the mean; the mean is warm-started (shifted) between
/// control steps and refitted with momentum `alpha`.
///
/// ```
/// use mneme::plan::{CemSettings, Execute};
///
/// let icem = CemSettings::default().to_icem();
/// assert_eq!(icem.colored_noise_exponent, 0.0);
/// assert_eq!(icem.population_decay_factor, 1.0);
/// assert_eq!(icem.execute, Execute::Mean);
/// icem.validate()?;
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CemSettings {
    /// Samples per iteration.
    pub population_size: usize,
    /// Elites refitted each iteration.
    pub num_elites: usize,
    /// Iterations per control step.
    pub num_iterations: usize,
    /// Momentum on mean and std, in [0, 1).
    pub alpha: f64,
    /// Planning horizon H in control steps.
    pub horizon: usize,
    /// Initial (and per-step reset) std as a fraction of `high - low`.
    pub init_std_frac: f64,
}

impl Default for CemSettings {
    fn default() -> Self {
        // Population 81 x 3 iterations = 243 rollouts, within one of the default iCEM budget
        // (100 + 80 + 64 = 244), so that default-vs-default comparisons are at an equal budget.
        let icem = IcemSettings::default();
        Self {
            population_size: 81,
            num_elites: icem.num_elites,
            num_iterations: icem.num_iterations,
            alpha: icem.alpha,
            horizon: icem.horizon,
            init_std_frac: icem.init_std_frac,
        }
    }
}

impl CemSettings {
    /// The equivalent [`IcemSettings`] (validate it, or build an [`super::Icem`] from it).
    pub fn to_icem(&self) -> IcemSettings {
        IcemSettings {
            alpha: self.alpha,
            horizon: self.horizon,
            init_std_frac: self.init_std_frac,
            ..IcemSettings::plain_cem(self.population_size, self.num_elites, self.num_iterations)
        }
    }
}

impl From<&CemSettings> for IcemSettings {
    fn from(s: &CemSettings) -> Self {
        s.to_icem()
    }
}
