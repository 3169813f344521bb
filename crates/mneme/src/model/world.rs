//! The whole world model: the trained network's features and covariance head with the exact
//! Bayesian last layer in place of the linear mean head. Everything public is in original units.

use super::blr::{Batch, BlrConfig, Method, Posterior};
use super::layout::{tri_index, tri_len};
use super::{Dataset, ModelConfig, Network, TrainReport, Workspace};
use crate::error::check_len;
use crate::{Error, Result};

/// Rows through the network, in the z-scored units of the Bayesian last layer (f64).
#[derive(Clone, Debug, Default)]
pub(crate) struct ZRows {
    /// Features, n x d.
    pub phi: Vec<f64>,
    /// Full lower precision factors, n x p x p.
    pub chol: Vec<f64>,
}

/// The predictive distribution of n inputs in original units, split into its parts.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldPredictions {
    /// Rows n.
    pub rows: usize,
    /// Output dimension p.
    pub output_dim: usize,
    /// Means, n x p.
    pub mean: Vec<f64>,
    /// Aleatoric covariances Sigma(x), n x p x p.
    pub aleatoric: Vec<f64>,
    /// Epistemic covariances, n x p x p.
    pub epistemic: Vec<f64>,
}

/// Network + Bayesian last layer, trained from transitions.
///
/// ```
/// use mneme::model::{Dataset, ModelConfig, WorldModel};
/// // y = sin(3x) with noise growing in |x|: 300 rows.
/// let x: Vec<f64> = (0..300).map(|i| i as f64 / 150.0 - 1.0).collect();
/// let y: Vec<f64> = x.iter().enumerate()
///     .map(|(i, v)| (3.0 * v).sin() + 0.05 * v.abs() * ((i * 7919 % 13) as f64 / 6.0 - 1.0))
///     .collect();
/// let data = Dataset::new(x, y, 1, 1)?;
/// let mut cfg = ModelConfig::default();
/// cfg.network.hidden_width = 16;
/// cfg.train.max_epochs = 30;
/// let (model, _report) = WorldModel::fit(&cfg, &data)?;
/// let pred = model.predict(&[0.0, 3.0])?; // inside and far outside the data
/// assert!(pred.epistemic[1] > pred.epistemic[0]); // more model uncertainty away from the data
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct WorldModel {
    net: Network,
    posterior: Posterior,
    blr: BlrConfig,
    /// kappa, the calibration factor of every predictive covariance (see
    /// [`WorldModel::calibration_scale`]).
    scale: f64,
}

impl WorldModel {
    /// Trains the network on `data`, then fits the Bayesian last layer on all of it.
    pub fn fit(config: &ModelConfig, data: &Dataset) -> Result<(Self, TrainReport)> {
        config.validate()?;
        let (net, report) = config.fit(data)?;
        Ok((Self::from_network(net, data, &config.blr)?, report))
    }

    /// Fits the Bayesian last layer of a trained network on `data`.
    pub fn from_network(net: Network, data: &Dataset, blr: &BlrConfig) -> Result<Self> {
        check_len("dataset input dimension", net.input_dim(), data.input_dim())?;
        check_len(
            "dataset output dimension",
            net.output_dim(),
            data.output_dim(),
        )?;
        let rows = z_rows(&net, data.inputs(), &mut Workspace::default())?;
        let y_z = normalize_targets(&net, data.targets());
        let head: Vec<f64> = net.mean_head().iter().map(|&v| f64::from(v)).collect();
        let batch = Batch::new(net.feature_dim(), net.output_dim(), &rows.phi, &rows.chol)?;
        let posterior = Posterior::fit(&batch, &y_z, Some(&head), blr)?;
        Ok(Self {
            net,
            posterior,
            blr: blr.clone(),
            scale: 1.0,
        })
    }

    /// This model's network with its Bayesian last layer fitted again on `data` with `blr`, at
    /// this model's calibration scale ([`WorldModel::calibration_scale`]).
    pub fn refit_last_layer(&self, data: &Dataset, blr: &BlrConfig) -> Result<Self> {
        let mut model = Self::from_network(self.net.clone(), data, blr)?;
        model.scale = self.scale;
        Ok(model)
    }

    /// Assembles a model from its parts (used when loading).
    pub(crate) fn from_parts(
        net: Network,
        posterior: Posterior,
        blr: BlrConfig,
        scale: f64,
    ) -> Result<Self> {
        check_len(
            "posterior feature dimension",
            net.feature_dim(),
            posterior.feature_dim(),
        )?;
        check_len(
            "posterior output dimension",
            net.output_dim(),
            posterior.output_dim(),
        )?;
        let mut model = Self {
            net,
            posterior,
            blr,
            scale: 1.0,
        };
        model.set_calibration_scale(scale)?;
        Ok(model)
    }

    /// kappa: every predictive covariance of this model (aleatoric, epistemic, joint, and the
    /// noise and weight samples of rollouts) is kappa times that of the fitted network and
    /// posterior; 1 (the default) for an uncalibrated model. Dimensionless, > 0. Equivalent to
    /// scaling the last layer's noise and prior together: the posterior mean does not change.
    /// See [`WorldModel::fit_calibrated`].
    pub fn calibration_scale(&self) -> f64 {
        self.scale
    }

    /// Sets kappa (see [`WorldModel::calibration_scale`]); it must be finite and > 0.
    pub fn set_calibration_scale(&mut self, kappa: f64) -> Result<()> {
        if !(kappa.is_finite() && kappa > 0.0) {
            return Err(Error::config(
                "calibration scale",
                format!("must be finite and > 0, got {kappa}"),
            ));
        }
        self.scale = kappa;
        Ok(())
    }

    /// Per-output factors from the posterior's z-scored epistemic covariance to original units,
    /// the calibration included: `y_std * sqrt(kappa)` (for an
    /// [`EpistemicTerm`](super::blr::EpistemicTerm)).
    pub fn epistemic_scale(&self) -> Vec<f64> {
        let k = self.scale.sqrt();
        self.net.normalizer().y_std.iter().map(|s| s * k).collect()
    }

    /// The trained network (features and covariance head).
    pub fn network(&self) -> &Network {
        &self.net
    }

    /// The Bayesian last layer.
    pub fn posterior(&self) -> &Posterior {
        &self.posterior
    }

    /// The last layer's settings.
    pub fn blr_config(&self) -> &BlrConfig {
        &self.blr
    }

    /// Model input dimension D.
    pub fn input_dim(&self) -> usize {
        self.net.input_dim()
    }

    /// Output dimension p.
    pub fn output_dim(&self) -> usize {
        self.net.output_dim()
    }

    /// Runs `f` on the z-scored features and precision factors of `inputs` (n x D).
    fn with_batch<T>(&self, inputs: &[f64], f: impl FnOnce(&Batch<'_>) -> Result<T>) -> Result<T> {
        let rows = z_rows(&self.net, inputs, &mut Workspace::default())?;
        f(&Batch::new(
            self.net.feature_dim(),
            self.output_dim(),
            &rows.phi,
            &rows.chol,
        )?)
    }

    /// Per-row predictive mean and the aleatoric and epistemic covariances, original units.
    pub fn predict(&self, inputs: &[f64]) -> Result<WorldPredictions> {
        let p = self.output_dim();
        let parts = self.with_batch(inputs, |batch| self.posterior.predict(batch))?;
        let norm = self.net.normalizer();
        let n = parts.len();
        let mut out = WorldPredictions {
            rows: n,
            output_dim: p,
            mean: Vec::with_capacity(n * p),
            aleatoric: Vec::with_capacity(n * p * p),
            epistemic: Vec::with_capacity(n * p * p),
        };
        for part in parts {
            for j in 0..p {
                out.mean.push(norm.y_mean[j] + norm.y_std[j] * part.mean[j]);
            }
            for t in 0..p * p {
                let scale = self.scale * norm.y_std[t / p] * norm.y_std[t % p];
                out.aleatoric.push(scale * part.aleatoric[t]);
                out.epistemic.push(scale * part.epistemic[t]);
            }
        }
        Ok(out)
    }

    /// The dense joint predictive Gaussian of `inputs` in original units (n p x n p covariance:
    /// for windows, tests and inspection; large n goes through [`WorldModel::log_likelihood`]).
    pub fn joint_predictive(&self, inputs: &[f64]) -> Result<super::blr::JointPredictive> {
        let p = self.output_dim();
        let z = self.with_batch(inputs, |batch| self.posterior.joint_predictive(batch))?;
        let std = &self.net.normalizer().y_std;
        let np = z.mean.len();
        Ok(super::blr::JointPredictive {
            mean: self.denormalize(&z.mean),
            cov: (0..np * np)
                .map(|t| self.scale * z.cov[t] * std[(t / np) % p] * std[(t % np) % p])
                .collect(),
        })
    }

    /// Posterior-mean predictions (n x p, original units).
    pub fn predict_mean(&self, inputs: &[f64]) -> Result<Vec<f64>> {
        let mean_z = self.with_batch(inputs, |batch| self.posterior.predict_mean(batch))?;
        Ok(self.denormalize(&mean_z))
    }

    /// Per-row means under the posterior-mean weights (n x p) and aleatoric covariances
    /// Sigma(x) (n x p x p), original units, calibration included, without the epistemic term:
    /// what this model predicts as one member of a probabilistic ensemble
    /// ([`super::EnsembleMoments`]). `ws` is the network's scratch (reuse it across calls).
    pub fn mean_and_aleatoric(
        &self,
        inputs: &[f64],
        ws: &mut Workspace,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        let (d, p) = (self.net.feature_dim(), self.output_dim());
        let rows = z_rows(&self.net, inputs, ws)?;
        let batch = Batch::new(d, p, &rows.phi, &rows.chol)?;
        let mean = self.denormalize(&self.posterior.predict_mean(&batch)?);
        let std = &self.net.normalizer().y_std;
        let mut cov = vec![0.0; batch.len() * p * p];
        for (i, c) in cov.chunks_exact_mut(p * p).enumerate() {
            batch.covariance_row(i, c);
            for (t, v) in c.iter_mut().enumerate() {
                *v *= self.scale * std[t / p] * std[t % p];
            }
        }
        Ok((mean, cov))
    }

    fn denormalize(&self, y_z: &[f64]) -> Vec<f64> {
        let (norm, p) = (self.net.normalizer(), self.output_dim());
        y_z.iter()
            .enumerate()
            .map(|(t, v)| norm.y_mean[t % p] + norm.y_std[t % p] * v)
            .collect()
    }

    /// Joint predictive log-density of `targets` (n x p) at `inputs` (n x D), original units:
    /// one n p-dimensional Gaussian whose epistemic part couples the rows.
    pub fn log_likelihood(&self, inputs: &[f64], targets: &[f64]) -> Result<f64> {
        let p = self.output_dim();
        self.with_batch(inputs, |batch| {
            check_len("targets (n x p)", batch.len() * p, targets.len())?;
            let y_z = normalize_targets(&self.net, targets);
            let mean = self.posterior.predict_mean(batch)?;
            let r: Vec<f64> = y_z.iter().zip(&mean).map(|(a, b)| a - b).collect();
            let (quad, log_det) = self.posterior.joint_quadratic(batch, &r, Method::Auto)?;
            let np = r.len() as f64;
            let ll = -0.5
                * (np * (2.0 * std::f64::consts::PI * self.scale).ln()
                    + log_det
                    + quad / self.scale)
                - batch.len() as f64 * self.net.normalizer().log_jacobian();
            if ll.is_finite() {
                Ok(ll)
            } else {
                Err(Error::non_finite("joint predictive log-likelihood"))
            }
        })
    }

    /// Per-row predictive log-densities of `targets` (n x p) at `inputs` (n x D), original
    /// units: each row under its own marginal predictive (mean, aleatoric plus epistemic
    /// covariance S), ignoring the epistemic coupling between rows that
    /// [`WorldModel::log_likelihood`] keeps. `student_dof: None` gives the Gaussian density;
    /// `Some(nu)` the multivariate Student t with nu degrees of freedom, location the mean and
    /// scale S (a Gaussian whose covariance scale is uncertain): its log-density falls with
    /// the log of the Mahalanobis distance, not its square, so a few rows where the model is
    /// far more confident than right do not decide a comparison alone.
    pub fn row_log_likelihoods(
        &self,
        inputs: &[f64],
        targets: &[f64],
        student_dof: Option<f64>,
    ) -> Result<Vec<f64>> {
        Ok(log_densities(
            self.row_densities(inputs, targets)?,
            self.output_dim(),
            student_dof,
        ))
    }

    /// Per-row squared Mahalanobis distances `r^T S^-1 r` of `targets` (n x p) at `inputs`
    /// (n x D) under each row's marginal predictive covariance S (aleatoric plus epistemic,
    /// calibration included): chi^2(p) distributed for a calibrated model. Unit-free.
    pub fn row_mahalanobis(&self, inputs: &[f64], targets: &[f64]) -> Result<Vec<f64>> {
        Ok(self
            .row_densities(inputs, targets)?
            .into_iter()
            .map(|(_, quad)| quad)
            .collect())
    }

    /// Per row, the Gaussian negative log-density (original units) and the squared Mahalanobis
    /// distance under the row's marginal predictive.
    fn row_densities(&self, inputs: &[f64], targets: &[f64]) -> Result<Vec<(f64, f64)>> {
        let pred = self.predict(inputs)?;
        let p = pred.output_dim;
        check_len("targets (n x p)", pred.rows * p, targets.len())?;
        let (mut cov, mut l) = (vec![0.0; p * p], vec![0.0; p * p]);
        let (mut u, mut r) = (vec![0.0; p], vec![0.0; p]);
        (0..pred.rows)
            .map(|i| {
                for t in 0..p * p {
                    cov[t] = pred.aleatoric[i * p * p + t] + pred.epistemic[i * p * p + t];
                }
                for j in 0..p {
                    r[j] = targets[i * p + j] - pred.mean[i * p + j];
                }
                super::eval::gaussian_nll_cov(&r, &cov, &mut l, &mut u)
                    .ok_or_else(|| Error::non_finite(format!("predictive covariance of row {i}")))
            })
            .collect()
    }

    /// For residuals `r` (n x p, original units) at `inputs`, the Mahalanobis statistic
    /// r^T C^-1 r under this model's joint predictive covariance C (unit-free).
    pub fn mahalanobis(&self, inputs: &[f64], r: &[f64]) -> Result<f64> {
        let p = self.output_dim();
        self.with_batch(inputs, |batch| {
            check_len("residuals (n x p)", batch.len() * p, r.len())?;
            let std = &self.net.normalizer().y_std;
            let r_z: Vec<f64> = r.iter().enumerate().map(|(t, v)| v / std[t % p]).collect();
            Ok(self.posterior.joint_quadratic(batch, &r_z, Method::Auto)?.0 / self.scale)
        })
    }

    /// Per-row leverage at `inputs` (see [`Posterior::leverage`]): epistemic variance in units
    /// of the noise; unit-free, so it needs no rescaling from z-scored units.
    pub fn leverage(&self, inputs: &[f64]) -> Result<Vec<f64>> {
        self.with_batch(inputs, |batch| self.posterior.leverage(batch))
    }

    /// Features (n x d, z-scored model) and per-row noise precisions in original units
    /// (n x p x p) at `inputs`: the parts of an [`EpistemicTerm`](super::blr::EpistemicTerm).
    pub fn features_and_noise_precision(&self, inputs: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let p = self.output_dim();
        let rows = z_rows(&self.net, inputs, &mut Workspace::default())?;
        let std = &self.net.normalizer().y_std;
        let mut prec = vec![0.0; rows.chol.len()];
        for (c, out) in rows
            .chol
            .chunks_exact(p * p)
            .zip(prec.chunks_exact_mut(p * p))
        {
            for j in 0..p {
                for m in 0..p {
                    let pz: f64 = (0..p).map(|k| c[j * p + k] * c[m * p + k]).sum();
                    out[j * p + m] = pz / (self.scale * std[j] * std[m]);
                }
            }
        }
        Ok((rows.phi, prec))
    }

    /// Conditions the Bayesian last layer on the transitions `(inputs, targets)` (n x D inputs,
    /// n x p displacements, original units), one row at a time by
    /// [`Posterior::condition_row`]; the network is unchanged. For adapting within an episode:
    /// the fitted data plus these rows, at the fitted prior. Mismatched or non-finite rows are
    /// refused before any is applied.
    pub fn condition(&mut self, inputs: &[f64], targets: &[f64]) -> Result<()> {
        let rows = z_rows(&self.net, inputs, &mut Workspace::default())?;
        let y_z = normalize_targets(&self.net, targets);
        self.condition_z(&rows, &y_z)
    }

    /// This model with a last layer that has seen nothing: the same network, calibration and
    /// prior ([`Posterior::prior`]), for [`WorldModel::condition`] to teach from scratch.
    pub fn with_prior_last_layer(&self) -> Result<Self> {
        Ok(Self {
            posterior: self.posterior.prior()?,
            ..self.clone()
        })
    }

    /// Whether [`WorldModel::condition_z`] would accept the rows (the checks it makes before it
    /// changes anything).
    pub(crate) fn check_conditioning(&self, rows: &ZRows, y_z: &[f64]) -> Result<()> {
        let (d, p) = (self.net.feature_dim(), self.output_dim());
        check_len(
            "conditioning targets (n x p)",
            rows.phi.len() / d * p,
            y_z.len(),
        )?;
        crate::error::check_finite("conditioning targets", y_z)?;
        crate::error::check_finite("conditioning features", &rows.phi)?;
        crate::error::check_finite("conditioning noise factors", &rows.chol)
    }

    /// The network, to corrupt in tests of numerical faults.
    #[cfg(test)]
    pub(crate) fn network_mut(&mut self) -> &mut Network {
        &mut self.net
    }

    /// [`WorldModel::condition`] on rows already through the network ([`WorldModel::z_transition`]
    /// of a model with this network) and z-scored targets.
    pub(crate) fn condition_z(&mut self, rows: &ZRows, y_z: &[f64]) -> Result<()> {
        self.check_conditioning(rows, y_z)?;
        let (d, p) = (self.net.feature_dim(), self.output_dim());
        let n = rows.phi.len() / d;
        for i in 0..n {
            self.posterior.condition_row(
                &rows.phi[i * d..(i + 1) * d],
                &rows.chol[i * p * p..(i + 1) * p * p],
                &y_z[i * p..(i + 1) * p],
            )?;
        }
        Ok(())
    }

    /// One transition `(x, y)` (original units) through the network: its features and noise
    /// factors, and its z-scored target. What a window of this model
    /// ([`crate::memory::WindowScorer::push_transition`]) and the adaptation of a model with the
    /// same network ([`WorldModel::condition`]) both need, computed once.
    pub(crate) fn z_transition(
        &self,
        x: &[f64],
        y: &[f64],
        ws: &mut Workspace,
    ) -> Result<(ZRows, Vec<f64>)> {
        check_len("window target", self.output_dim(), y.len())?;
        let rows = z_rows(&self.net, x, ws)?;
        if rows.phi.len() != self.net.feature_dim() {
            return Err(Error::dims(
                "window input (one row)",
                self.input_dim(),
                x.len(),
            ));
        }
        Ok((rows, normalize_targets(&self.net, y)))
    }

    /// The z-scored noise covariance and the residual under the posterior mean of a transition
    /// from [`WorldModel::z_transition`]: what a window of this model adds.
    pub(crate) fn window_terms(&self, rows: &ZRows, y_z: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let p = self.output_dim();
        let batch = Batch::new(self.net.feature_dim(), p, &rows.phi, &rows.chol)?;
        let mean = self.posterior.predict_mean(&batch)?;
        let mut noise = vec![0.0; p * p];
        batch.covariance_row(0, &mut noise);
        let residual = y_z.iter().zip(&mean).map(|(a, b)| a - b).collect();
        Ok((noise, residual))
    }
}

/// Per-row log-densities from each row's Gaussian negative log-density and squared Mahalanobis
/// distance `(nll, quad)` under a p-dimensional predictive: the Gaussian's (`student_dof:
/// None`) or, with `Some(nu)`, the multivariate Student t's with nu degrees of freedom, the same
/// location and scale matrix (see [`WorldModel::row_log_likelihoods`]).
pub(super) fn log_densities(
    densities: Vec<(f64, f64)>,
    p: usize,
    student_dof: Option<f64>,
) -> Vec<f64> {
    let ln_2pi = (2.0 * std::f64::consts::PI).ln();
    let pf = p as f64;
    // The Student t's normalising constant, with its degrees of freedom.
    let student = student_dof.map(|nu| {
        use statrs::function::gamma::ln_gamma;
        let c = ln_gamma((nu + pf) / 2.0)
            - ln_gamma(nu / 2.0)
            - 0.5 * pf * (nu * std::f64::consts::PI).ln();
        (nu, c)
    });
    densities
        .into_iter()
        .map(|(nll, quad)| match student {
            Some((nu, c)) => {
                let log_det = 2.0 * nll - pf * ln_2pi - quad;
                c - 0.5 * log_det - 0.5 * (nu + pf) * (quad / nu).ln_1p()
            }
            None => -nll,
        })
        .collect()
}

/// z-scores targets with the network's normaliser (f64).
fn normalize_targets(net: &Network, y: &[f64]) -> Vec<f64> {
    let norm = net.normalizer();
    let p = net.output_dim();
    y.iter()
        .enumerate()
        .map(|(t, v)| (v - norm.y_mean[t % p]) / norm.y_std[t % p])
        .collect()
}

/// Features and full precision factors of `inputs` (original units, n x D) in f64.
pub(crate) fn z_rows(net: &Network, inputs: &[f64], ws: &mut Workspace) -> Result<ZRows> {
    let (dim, d, p) = (net.input_dim(), net.feature_dim(), net.output_dim());
    if inputs.len() % dim != 0 {
        return Err(Error::dims(
            "model inputs (a multiple of D)",
            dim,
            inputs.len(),
        ));
    }
    let n = inputs.len() / dim;
    let q = tri_len(p);
    let mut rows = ZRows {
        phi: Vec::with_capacity(n * d),
        chol: vec![0.0; n * p * p],
    };
    let x: Vec<f32> = inputs.iter().map(|&v| v as f32).collect();
    let chunk = 4096;
    for start in (0..n).step_by(chunk) {
        let end = (start + chunk).min(n);
        let f = net.forward(&x[start * dim..end * dim], ws)?;
        rows.phi.extend(f.features.iter().map(|&v| f64::from(v)));
        for i in 0..end - start {
            let packed = &f.precision_chol[i * q..(i + 1) * q];
            let full = &mut rows.chol[(start + i) * p * p..(start + i + 1) * p * p];
            for j in 0..p {
                for k in 0..=j {
                    full[j * p + k] = f64::from(packed[tri_index(j, k)]);
                }
            }
        }
    }
    Ok(rows)
}
