//! A probabilistic ensemble of world models (PETS, Chua et al. 2018), the block model of the
//! `ensemble_memory` baseline: N [`WorldModel`]s trained on the same data with their own seeds
//! ([`member_seed`]), each used *without* its Bayesian epistemic term, predicting with its last
//! layer's posterior-mean weights and its covariance head's aleatoric covariance
//! ([`WorldModel::mean_and_aleatoric`]). The ensemble's predictive at one input is the
//! moment-matched Gaussian of the equal mixture of its members' Gaussians:
//!
//! ```text
//! mean  m(x) = 1/N sum_k m_k(x)
//! cov   S(x) = 1/N sum_k Sigma_k(x) + 1/N sum_k g_k(x) g_k(x)^T,   g_k = m_k - m
//! ```
//!
//! Over several inputs a member is one hypothesis for all of them (as in trajectory sampling),
//! so its deviations g_k are shared across rows and couple them: the window likelihood of an
//! ensemble block (`memory::EnsembleWindow`) is one Gaussian over the window's rows with
//! covariance blockdiag(average Sigma) + 1/N sum_k g_k g_k^T, g_k stacked over the rows.

use super::eval::gaussian_nll_cov;
use super::world::log_densities;
use super::{Workspace, WorldModel};
use crate::error::check_len;
use crate::{Error, Result};

/// Training seed of member `member` (0-based) of an ensemble trained with `seed`: `seed`
/// itself for member 0 (the model one Bayesian block would have), a distinct seed mixed from
/// both (SplitMix64's finaliser) for the others. Same arguments, same seed.
///
/// ```
/// use mneme::model::member_seed;
/// assert_eq!(member_seed(7, 0), 7);
/// assert_ne!(member_seed(7, 1), member_seed(7, 2));
/// assert_eq!(member_seed(7, 3), member_seed(7, 3));
/// ```
pub fn member_seed(seed: u64, member: usize) -> u64 {
    if member == 0 {
        return seed;
    }
    let mut z = seed.wrapping_add((member as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// An ensemble's moment-matched Gaussian at n inputs, with every member's deviation from its
/// mean (original units throughout).
#[derive(Clone, Debug, PartialEq)]
pub struct EnsembleMoments {
    /// Members N (>= 1).
    pub members: usize,
    /// Rows n.
    pub rows: usize,
    /// Output dimension p.
    pub output_dim: usize,
    /// The members' average mean m, n x p.
    pub mean: Vec<f64>,
    /// The members' average aleatoric covariance, n x p x p.
    pub aleatoric: Vec<f64>,
    /// Each member's mean minus the average, N x n x p (member k's rows at `k n p..`).
    pub deviations: Vec<f64>,
}

impl EnsembleMoments {
    /// The moments of `members` (at least one, all of the same input and output dimensions)
    /// at `inputs` (n x D, original units); `ws` is the networks' scratch.
    ///
    /// ```
    /// use mneme::model::{Dataset, EnsembleMoments, ModelConfig, Workspace, WorldModel, member_seed};
    /// let x: Vec<f64> = (0..200).map(|i| i as f64 / 100.0 - 1.0).collect();
    /// let y: Vec<f64> = x.iter().map(|v| (3.0 * v).sin()).collect();
    /// let data = Dataset::new(x, y, 1, 1)?;
    /// let mut cfg = ModelConfig::default();
    /// cfg.network.hidden_width = 16;
    /// cfg.train.max_epochs = 20;
    /// let members: Vec<WorldModel> = (0..3)
    ///     .map(|k| {
    ///         cfg.train.seed = member_seed(0, k);
    ///         Ok(WorldModel::fit(&cfg, &data)?.0)
    ///     })
    ///     .collect::<mneme::Result<_>>()?;
    /// let refs: Vec<&WorldModel> = members.iter().collect();
    /// let m = EnsembleMoments::new(&refs, &[0.0, 3.0], &mut Workspace::default())?;
    /// let mut cov = [0.0];
    /// m.covariance_row(1, &mut cov);
    /// assert!(cov[0] >= m.aleatoric[1]); // the members' spread adds to the aleatoric part
    /// # Ok::<(), mneme::Error>(())
    /// ```
    pub fn new(members: &[&WorldModel], inputs: &[f64], ws: &mut Workspace) -> Result<Self> {
        let first = members
            .first()
            .ok_or_else(|| Error::config("ensemble", "needs at least one member"))?;
        let (dim, p, count) = (first.input_dim(), first.output_dim(), members.len());
        let mut mean: Vec<f64> = Vec::new();
        let mut aleatoric: Vec<f64> = Vec::new();
        let mut deviations = Vec::new();
        for m in members {
            check_len("ensemble member input dimension", dim, m.input_dim())?;
            check_len("ensemble member output dimension", p, m.output_dim())?;
            let (mk, ak) = m.mean_and_aleatoric(inputs, ws)?;
            if mean.is_empty() {
                mean = vec![0.0; mk.len()];
                aleatoric = vec![0.0; ak.len()];
            }
            for (s, v) in mean.iter_mut().zip(&mk) {
                *s += v / count as f64;
            }
            for (s, v) in aleatoric.iter_mut().zip(&ak) {
                *s += v / count as f64;
            }
            deviations.extend(mk);
        }
        for member in deviations.chunks_exact_mut(mean.len().max(1)) {
            for (g, m) in member.iter_mut().zip(&mean) {
                *g -= m;
            }
        }
        Ok(Self {
            members: count,
            rows: mean.len() / p.max(1),
            output_dim: p,
            mean,
            aleatoric,
            deviations,
        })
    }

    /// Row `i`'s moment-matched covariance into `out` (p x p): the average aleatoric
    /// covariance plus 1/N sum_k g_k g_k^T of the members' deviations there.
    pub fn covariance_row(&self, i: usize, out: &mut [f64]) {
        let (n, p) = (self.rows, self.output_dim);
        out.copy_from_slice(&self.aleatoric[i * p * p..(i + 1) * p * p]);
        for k in 0..self.members {
            let g = &self.deviations[(k * n + i) * p..(k * n + i + 1) * p];
            for j in 0..p {
                for m in 0..p {
                    out[j * p + m] += g[j] * g[m] / self.members as f64;
                }
            }
        }
    }

    /// Per-row log-densities of `targets` (n x p, original units), each row under its own
    /// moment-matched Gaussian (the rows taken as independent): the Gaussian's with
    /// `student_dof: None`, or the Student t's with those degrees of freedom, as
    /// [`WorldModel::row_log_likelihoods`].
    pub fn row_log_likelihoods(
        &self,
        targets: &[f64],
        student_dof: Option<f64>,
    ) -> Result<Vec<f64>> {
        let p = self.output_dim;
        check_len("targets (n x p)", self.rows * p, targets.len())?;
        let (mut cov, mut l) = (vec![0.0; p * p], vec![0.0; p * p]);
        let (mut u, mut r) = (vec![0.0; p], vec![0.0; p]);
        let densities = (0..self.rows)
            .map(|i| {
                self.covariance_row(i, &mut cov);
                for j in 0..p {
                    r[j] = targets[i * p + j] - self.mean[i * p + j];
                }
                gaussian_nll_cov(&r, &cov, &mut l, &mut u).ok_or_else(|| {
                    Error::non_finite(format!("ensemble predictive covariance of row {i}"))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(log_densities(densities, p, student_dof))
    }
}

/// The predictive a memory block scores data with: one world model's Bayesian predictive (the
/// method), or a probabilistic ensemble's moment-matched Gaussian.
#[derive(Clone, Debug)]
pub enum Predictive<'a> {
    /// The model's predictive: posterior mean, aleatoric plus epistemic covariance.
    Bayesian(&'a WorldModel),
    /// The members' moment-matched Gaussian ([`EnsembleMoments`]), each member without its
    /// epistemic term.
    Ensemble(Vec<&'a WorldModel>),
}

impl Predictive<'_> {
    /// Output dimension p (0 for an ensemble of no member).
    pub fn output_dim(&self) -> usize {
        match self {
            Self::Bayesian(model) => model.output_dim(),
            Self::Ensemble(members) => members.first().map_or(0, |m| m.output_dim()),
        }
    }

    /// Predictive means at `inputs` (n x D): n x p, original units.
    pub fn predict_mean(&self, inputs: &[f64]) -> Result<Vec<f64>> {
        match self {
            Self::Bayesian(model) => model.predict_mean(inputs),
            Self::Ensemble(members) => {
                Ok(EnsembleMoments::new(members, inputs, &mut Workspace::default())?.mean)
            }
        }
    }

    /// Per-row predictive log-densities of `targets` (n x p) at `inputs` (n x D), original
    /// units: [`WorldModel::row_log_likelihoods`] or [`EnsembleMoments::row_log_likelihoods`].
    pub fn row_log_likelihoods(
        &self,
        inputs: &[f64],
        targets: &[f64],
        student_dof: Option<f64>,
    ) -> Result<Vec<f64>> {
        match self {
            Self::Bayesian(model) => model.row_log_likelihoods(inputs, targets, student_dof),
            Self::Ensemble(members) => {
                EnsembleMoments::new(members, inputs, &mut Workspace::default())?
                    .row_log_likelihoods(targets, student_dof)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Dataset, ModelConfig};

    /// Three small members on y = sin(3x) with noise.
    fn members() -> Result<Vec<WorldModel>> {
        let x: Vec<f64> = (0..120).map(|i| i as f64 / 60.0 - 1.0).collect();
        let y: Vec<f64> = x.iter().flat_map(|v| [(3.0 * v).sin(), v * v]).collect();
        let data = Dataset::new(x, y, 1, 2)?;
        let mut cfg = ModelConfig::default();
        cfg.network.hidden_width = 8;
        cfg.train.max_epochs = 15;
        (0..3)
            .map(|k| {
                cfg.train.seed = member_seed(11, k);
                Ok(WorldModel::fit(&cfg, &data)?.0)
            })
            .collect()
    }

    /// The moments are the mixture's: the mean the members' average, the covariance the
    /// average aleatoric covariance plus the spread of the means, and each row's density the
    /// Gaussian's of those, computed here from every member's own prediction.
    #[test]
    fn moments_are_the_mixtures_first_two() -> Result<()> {
        let models = members()?;
        let refs: Vec<&WorldModel> = models.iter().collect();
        let x = [-0.5, 0.2, 2.5];
        let m = EnsembleMoments::new(&refs, &x, &mut Workspace::default())?;
        let (n, p, count) = (3, 2, 3.0);
        let per: Vec<(Vec<f64>, Vec<f64>)> = models
            .iter()
            .map(|w| w.mean_and_aleatoric(&x, &mut Workspace::default()))
            .collect::<Result<_>>()?;
        // The aleatoric part is the predictive's own aleatoric term.
        assert_eq!(per[0].1, models[0].predict(&x)?.aleatoric);
        assert_eq!(per[0].0, models[0].predict_mean(&x)?);
        let targets = [0.1, 0.2, -0.3, 0.0, 0.5, 6.0];
        let lls = m.row_log_likelihoods(&targets, None)?;
        for i in 0..n {
            let mean: Vec<f64> = (0..p)
                .map(|j| per.iter().map(|(mk, _)| mk[i * p + j]).sum::<f64>() / count)
                .collect();
            let mut cov = vec![0.0; p * p];
            for (mk, ak) in &per {
                for j in 0..p {
                    for l in 0..p {
                        let gj = mk[i * p + j] - mean[j];
                        let gl = mk[i * p + l] - mean[l];
                        cov[j * p + l] += (ak[i * p * p + j * p + l] + gj * gl) / count;
                    }
                }
            }
            let mut got = vec![0.0; p * p];
            m.covariance_row(i, &mut got);
            for t in 0..p * p {
                assert!((got[t] - cov[t]).abs() <= 1e-12 * cov[t].abs().max(1e-12));
            }
            for j in 0..p {
                assert!((m.mean[i * p + j] - mean[j]).abs() < 1e-12);
            }
            // The bivariate Gaussian log-density in closed form.
            let det = cov[0] * cov[3] - cov[1] * cov[2];
            let (r0, r1) = (targets[i * p] - mean[0], targets[i * p + 1] - mean[1]);
            let quad = (cov[3] * r0 * r0 - 2.0 * cov[1] * r0 * r1 + cov[0] * r1 * r1) / det;
            let want = -0.5 * (2.0 * (2.0 * std::f64::consts::PI).ln() + det.ln() + quad);
            assert!((lls[i] - want).abs() < 1e-9 * want.abs().max(1.0), "{i}");
        }
        // The members disagree off the data: the spread is not zero there.
        assert!(m.deviations.iter().any(|g| g.abs() > 1e-6));
        // One member is its own point predictive.
        let one = EnsembleMoments::new(&refs[..1], &x, &mut Workspace::default())?;
        assert_eq!(one.mean, per[0].0);
        assert!(one.deviations.iter().all(|g| *g == 0.0));
        assert!(EnsembleMoments::new(&[], &x, &mut Workspace::default()).is_err());
        Ok(())
    }
}
