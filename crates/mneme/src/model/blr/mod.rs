//! The heteroskedastic Bayesian last layer (DESIGN.md §3): exact Bayesian multivariate linear
//! regression on the network's features with per-row full noise covariance, in f64.
//!
//! Weights beta = vec(B^T) (rows of B in R^{d x p} stacked: index `k * p + j` is feature k,
//! output j). Prior beta ~ N(beta0, alpha^-1 I_d (x) V0); likelihood y_i ~ N(B^T phi_i, P_i^-1).
//! The posterior is kept in information form, Lambda = sum_i (phi_i phi_i^T) (x) P_i +
//! alpha I (x) V0^-1 = R R^T, with mean mu = beta0 + Lambda^-1 Phi_I^T S^-1 (y - Phi_I beta0);
//! nothing is ever inverted explicitly. Everything here is in the (z-scored) units the network
//! was trained in; the world model converts likelihoods to original units.

mod batch;
mod evidence;
mod linalg;
mod lowrank;
mod predictive;
mod sample;
#[cfg(test)]
mod tests;
mod update;

pub use batch::Batch;
pub use lowrank::{EpistemicTerm, mahalanobis_low_rank};

pub use predictive::{JointPredictive, Method, Predictive};

use std::sync::{Arc, OnceLock};

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_len};
use crate::{Error, Result};
use evidence::EvidenceCurve;
use linalg::{Factor, cholesky, column, log_det, solve_lower, solve_lower_transpose};

/// Where the prior over the last-layer weights is centred.
///
/// The default is [`PriorMean::Zero`], chosen by measurement: centring on the trained head uses
/// the training data twice, the evidence then picks a very large alpha and the posterior is
/// overconfident (docs/EXPERIMENTS.md, "The prior mean").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorMean {
    /// beta0 = 0.
    #[default]
    Zero,
    /// beta0 = the trained mean head Z: the posterior shrinks towards what training found.
    TrainedHead,
}

/// The output covariance V0 of the matrix-normal prior MN(B0, alpha^-1 I, V0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorOutputCov {
    /// V0 = mean over the training rows of Sigma(x_i).
    #[default]
    MeanNoise,
    /// V0 = I.
    Identity,
}

/// Settings of the Bayesian last layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BlrConfig {
    /// Prior mean of the weights.
    pub prior_mean: PriorMean,
    /// Prior output covariance.
    pub prior_output_cov: PriorOutputCov,
    /// Fixed prior precision alpha; `None` chooses it by maximising the evidence.
    pub alpha: Option<f64>,
    /// Lower end of the evidence search for alpha.
    pub alpha_min: f64,
    /// Upper end of the evidence search for alpha.
    pub alpha_max: f64,
    /// eta, the power on the likelihood of the fitted rows: every row's noise precision is
    /// multiplied by eta in the fit and the evidence, so n rows count as eta n. Dimensionless,
    /// in (0, 1]; default 1, the exact posterior. The predictive's aleatoric noise and the rows
    /// a posterior is later conditioned on (the memory's window, in-episode adaptation) are not
    /// tempered. docs/EXPERIMENTS.md, "A tempered last layer in the merge test".
    #[serde(skip_serializing_if = "is_one")]
    pub likelihood_power: f64,
}

/// Whether `v` is exactly 1 (a default left out of written configs).
fn is_one(v: &f64) -> bool {
    *v == 1.0
}

impl Default for BlrConfig {
    fn default() -> Self {
        Self {
            prior_mean: PriorMean::default(),
            prior_output_cov: PriorOutputCov::default(),
            alpha: None,
            alpha_min: 1e-6,
            alpha_max: 1e6,
            likelihood_power: 1.0,
        }
    }
}

impl BlrConfig {
    /// Checks the alpha settings.
    pub fn validate(&self) -> Result<()> {
        if let Some(a) = self.alpha {
            if !(a.is_finite() && a > 0.0) {
                return Err(Error::config(
                    "blr.alpha",
                    format!("must be positive, got {a}"),
                ));
            }
        }
        let (lo, hi) = (self.alpha_min, self.alpha_max);
        if !(lo.is_finite() && lo > 0.0 && hi.is_finite() && hi > lo) {
            return Err(Error::config(
                "blr.alpha_min",
                format!("need 0 < alpha_min < alpha_max < inf, got [{lo}, {hi}]"),
            ));
        }
        let eta = self.likelihood_power;
        if !(eta > 0.0 && eta <= 1.0) {
            return Err(Error::config(
                "blr.likelihood_power",
                format!("must be in (0, 1], got {eta}"),
            ));
        }
        Ok(())
    }
}

/// The exact posterior over the last-layer weights.
#[derive(Clone, Debug)]
pub struct Posterior {
    d: usize,
    p: usize,
    mean: Vec<f64>,
    prior_mean: Vec<f64>,
    lambda: Mat<f64>,
    factor: Factor,
    alpha: f64,
    v0: Mat<f64>,
    log_evidence: f64,
    rank: usize,
    /// Lambda^-1, formed on first use ([`Posterior::shared_covariance`]); emptied by every
    /// change of the posterior.
    covariance: OnceLock<Arc<[f64]>>,
}

impl Posterior {
    /// Fits the posterior to `batch` with targets `y` (n x p, row-major). `head` is the trained
    /// mean head Z (d x p, row-major), required when the prior is centred on it.
    pub fn fit(
        batch: &Batch<'_>,
        y: &[f64],
        head: Option<&[f64]>,
        config: &BlrConfig,
    ) -> Result<Self> {
        config.validate()?;
        // The tempered likelihood: the same rows, every precision factor times sqrt(eta).
        let tempered: Vec<f64>;
        let batch = &if config.likelihood_power == 1.0 {
            *batch
        } else {
            let s = config.likelihood_power.sqrt();
            tempered = batch.prec_chol.iter().map(|c| c * s).collect();
            Batch {
                prec_chol: &tempered,
                ..*batch
            }
        };
        let (n, d, p) = (batch.n, batch.d, batch.p);
        let dp = d * p;
        check_len("targets (n x p)", n * p, y.len())?;
        check_finite("targets", y)?;
        let prior_mean = match (config.prior_mean, head) {
            (PriorMean::Zero, _) => vec![0.0; dp],
            (PriorMean::TrainedHead, Some(z)) => {
                check_len("trained head (d x p)", dp, z.len())?;
                check_finite("trained head", z)?;
                z.to_vec()
            }
            (PriorMean::TrainedHead, None) => {
                return Err(Error::config(
                    "blr.prior_mean",
                    "`trained_head` needs the trained mean head; none was given",
                ));
            }
        };
        let (a, b, r_s_r) = data_terms(batch, y, &prior_mean);
        let v0 = match config.prior_output_cov {
            PriorOutputCov::Identity => Mat::identity(p, p),
            PriorOutputCov::MeanNoise if n == 0 => Mat::identity(p, p),
            PriorOutputCov::MeanNoise => mean_noise_covariance(batch),
        };
        let l0 = cholesky(v0.as_ref(), "prior output covariance V0")?;
        let constant =
            (n * p) as f64 * (2.0 * std::f64::consts::PI).ln() - batch.log_det_precision() + r_s_r;
        let curve = EvidenceCurve::new(&a, &b, l0.l.as_ref(), d, constant)?;
        // Expected whenever a block holds fewer rows than weights (a single episode): a debug
        // message, not a warning.
        if curve.rank < dp {
            tracing::debug!(
                "last-layer data term is rank-deficient (rank {} of {dp}: duplicate features or \
                 fewer rows than weights); the prior keeps the posterior proper",
                curve.rank
            );
        }
        let alpha = match config.alpha {
            Some(a) => a,
            None => curve.maximise(config.alpha_min, config.alpha_max),
        };
        // Lambda = A + alpha I (x) V0^-1.
        let mut lambda = a;
        add_prior_precision(&mut lambda, alpha, &l0, d);
        let factor = cholesky(lambda.as_ref(), "posterior precision Lambda")?;
        for i in 0..dp {
            lambda[(i, i)] += factor.jitter;
        }
        let mut delta = column(&b);
        solve_lower(factor.l.as_ref(), &mut delta);
        let b_lambda_b: f64 = (0..dp).map(|i| delta[(i, 0)] * delta[(i, 0)]).sum();
        solve_lower_transpose(factor.l.as_ref(), &mut delta);
        let mean = (0..dp).map(|i| prior_mean[i] + delta[(i, 0)]).collect();
        // Evidence at the chosen alpha from the factor (the eigen form is used for the search).
        let log_det_prior_cov = -(dp as f64) * alpha.ln() + d as f64 * log_det(l0.l.as_ref());
        let log_evidence =
            -0.5 * (constant + log_det_prior_cov + log_det(factor.l.as_ref()) - b_lambda_b);
        Ok(Self {
            d,
            p,
            mean,
            prior_mean,
            lambda,
            factor,
            alpha,
            v0,
            log_evidence,
            rank: curve.rank,
            covariance: OnceLock::new(),
        })
    }

    /// The prior this posterior was fitted from (the same alpha, V0 and prior mean) with no
    /// data: a last layer that has seen nothing, for [`Posterior::condition_row`] to update.
    pub fn prior(&self) -> Result<Self> {
        let (d, p) = (self.d, self.p);
        let l0 = cholesky(self.v0.as_ref(), "prior output covariance V0")?;
        let mut lambda = Mat::zeros(d * p, d * p);
        add_prior_precision(&mut lambda, self.alpha, &l0, d);
        let factor = cholesky(lambda.as_ref(), "prior precision")?;
        for i in 0..d * p {
            lambda[(i, i)] += factor.jitter;
        }
        Ok(Self {
            d,
            p,
            mean: self.prior_mean.clone(),
            prior_mean: self.prior_mean.clone(),
            lambda,
            factor,
            alpha: self.alpha,
            v0: self.v0.clone(),
            log_evidence: 0.0,
            rank: 0,
            covariance: OnceLock::new(),
        })
    }

    /// Feature dimension d.
    pub fn feature_dim(&self) -> usize {
        self.d
    }

    /// Output dimension p.
    pub fn output_dim(&self) -> usize {
        self.p
    }

    /// Posterior mean of beta = vec(B^T) (length d p; B row-major d x p).
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Prior mean beta0.
    pub fn prior_mean(&self) -> &[f64] {
        &self.prior_mean
    }

    /// The prior precision alpha in use.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The prior output covariance V0 (p x p, row-major).
    pub fn prior_output_cov(&self) -> Vec<f64> {
        let p = self.p;
        (0..p * p).map(|i| self.v0[(i / p, i % p)]).collect()
    }

    /// log p(Y | alpha) of the training data at the chosen alpha (z-scored units).
    pub fn log_evidence(&self) -> f64 {
        self.log_evidence
    }

    /// Jitter that had to be added to Lambda's diagonal to factor it (0 when none).
    pub fn jitter(&self) -> f64 {
        self.factor.jitter
    }

    /// Numerical rank of the data term (d p when the features are well conditioned).
    pub fn data_rank(&self) -> usize {
        self.rank
    }

    /// Posterior covariance Lambda^-1 as a dense d p x d p matrix (row-major; symmetric):
    /// [`Posterior::shared_covariance`], copied.
    pub fn covariance(&self) -> Vec<f64> {
        self.shared_covariance().to_vec()
    }

    /// Posterior covariance Lambda^-1 (d p x d p, symmetric, so row- and column-major alike),
    /// formed on first use at a cost of (dp)^3 and kept: clones share it until
    /// [`Posterior::condition_row`] changes the posterior. What a window's covariance form
    /// starts from ([`crate::memory::WindowScorer`]).
    pub fn shared_covariance(&self) -> &Arc<[f64]> {
        self.covariance.get_or_init(|| {
            let dp = self.d * self.p;
            let mut inv = Mat::identity(dp, dp);
            solve_lower(self.factor.l.as_ref(), &mut inv);
            solve_lower_transpose(self.factor.l.as_ref(), &mut inv);
            // Symmetric up to rounding: made exactly so.
            (0..dp * dp)
                .map(|t| {
                    let (i, j) = (t / dp, t % dp);
                    0.5 * (inv[(i, j)] + inv[(j, i)])
                })
                .collect()
        })
    }
}

/// Adds the prior precision alpha I_d (x) V0^-1 to `lambda` (d p x d p), V0 given by its
/// Cholesky factor.
fn add_prior_precision(lambda: &mut Mat<f64>, alpha: f64, v0: &Factor, d: usize) {
    let p = v0.l.nrows();
    let mut v0_inv = Mat::identity(p, p);
    solve_lower(v0.l.as_ref(), &mut v0_inv);
    solve_lower_transpose(v0.l.as_ref(), &mut v0_inv);
    for k in 0..d {
        for j in 0..p {
            for m in 0..p {
                lambda[(k * p + j, k * p + m)] += alpha * v0_inv[(j, m)];
            }
        }
    }
}

/// Everything that defines a fitted posterior, as flat row-major arrays (for persistence).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PosteriorParts {
    pub d: usize,
    pub p: usize,
    pub mean: Vec<f64>,
    pub prior_mean: Vec<f64>,
    pub lambda: Vec<f64>,
    pub chol: Vec<f64>,
    pub jitter: f64,
    pub alpha: f64,
    pub v0: Vec<f64>,
    pub log_evidence: f64,
    pub rank: usize,
}

fn to_flat(m: &Mat<f64>) -> Vec<f64> {
    let c = m.ncols();
    (0..m.nrows() * c).map(|t| m[(t / c, t % c)]).collect()
}

impl Posterior {
    pub(crate) fn to_parts(&self) -> PosteriorParts {
        PosteriorParts {
            d: self.d,
            p: self.p,
            mean: self.mean.clone(),
            prior_mean: self.prior_mean.clone(),
            lambda: to_flat(&self.lambda),
            chol: to_flat(&self.factor.l),
            jitter: self.factor.jitter,
            alpha: self.alpha,
            v0: to_flat(&self.v0),
            log_evidence: self.log_evidence,
            rank: self.rank,
        }
    }

    /// Rebuilds a posterior from saved parts, checking sizes and finiteness.
    pub(crate) fn from_parts(parts: PosteriorParts) -> Result<Self> {
        let PosteriorParts { d, p, .. } = parts;
        let dp = d * p;
        check_len("posterior mean", dp, parts.mean.len())?;
        check_len("posterior prior mean", dp, parts.prior_mean.len())?;
        check_len("posterior precision", dp * dp, parts.lambda.len())?;
        check_len("posterior factor", dp * dp, parts.chol.len())?;
        check_len("prior output covariance", p * p, parts.v0.len())?;
        for (what, v) in [
            ("posterior mean", &parts.mean),
            ("posterior precision", &parts.lambda),
            ("posterior factor", &parts.chol),
        ] {
            check_finite(what, v)?;
        }
        if (0..dp).any(|i| parts.chol[i * dp + i] <= 0.0) {
            return Err(Error::NotPositiveDefinite {
                what: "saved posterior factor".into(),
            });
        }
        let mat = |v: &[f64], n: usize| Mat::from_fn(n, n, |i, j| v[i * n + j]);
        Ok(Self {
            d,
            p,
            mean: parts.mean,
            prior_mean: parts.prior_mean,
            lambda: mat(&parts.lambda, dp),
            factor: Factor {
                l: mat(&parts.chol, dp),
                jitter: parts.jitter,
            },
            alpha: parts.alpha,
            v0: mat(&parts.v0, p),
            log_evidence: parts.log_evidence,
            rank: parts.rank,
            covariance: OnceLock::new(),
        })
    }
}

/// The data term A = sum_i (phi_i phi_i^T) (x) P_i as p(p+1)/2 weighted Gram matrices
/// Phi^T diag(P[j,m]) Phi (one GEMM each), b = Phi_I^T S^-1 r and r^T S^-1 r, with
/// r = y - Phi_I beta0.
fn data_terms(batch: &Batch<'_>, y: &[f64], beta0: &[f64]) -> (Mat<f64>, Vec<f64>, f64) {
    let (n, d, p) = (batch.n, batch.d, batch.p);
    let (dp, pp) = (d * p, p * p);
    let phi = Mat::from_fn(n, d, |i, k| batch.phi[i * d + k]);
    let mut prec = vec![0.0; n * pp];
    for i in 0..n {
        batch.precision_row(i, &mut prec[i * pp..(i + 1) * pp]);
    }
    let mut a = Mat::zeros(dp, dp);
    let mut scaled = Mat::zeros(n, d);
    let mut gram = Mat::zeros(d, d);
    for j in 0..p {
        for m in j..p {
            for k in 0..d {
                for i in 0..n {
                    scaled[(i, k)] = phi[(i, k)] * prec[i * pp + j * p + m];
                }
            }
            matmul(
                gram.as_mut(),
                Accum::Replace,
                phi.transpose(),
                scaled.as_ref(),
                1.0,
                Par::Seq,
            );
            for k in 0..d {
                for l in 0..d {
                    a[(k * p + j, l * p + m)] = gram[(k, l)];
                    a[(k * p + m, l * p + j)] = gram[(k, l)];
                }
            }
        }
    }
    // Weighted residuals q_i = P_i r_i, then b = Phi^T Q flattened row-major.
    let mut q = Mat::zeros(n, p);
    let mut r_s_r = 0.0;
    let mut r = vec![0.0; p];
    for i in 0..n {
        let phi_i = batch.phi_row(i);
        for j in 0..p {
            let fit: f64 = (0..d).map(|k| phi_i[k] * beta0[k * p + j]).sum();
            r[j] = y[i * p + j] - fit;
        }
        for j in 0..p {
            let qj: f64 = (0..p).map(|m| prec[i * pp + j * p + m] * r[m]).sum();
            q[(i, j)] = qj;
            r_s_r += r[j] * qj;
        }
    }
    let bt = phi.transpose() * &q;
    let b = (0..dp).map(|i| bt[(i / p, i % p)]).collect();
    (a, b, r_s_r)
}

/// Mean over rows of Sigma(x_i).
fn mean_noise_covariance(batch: &Batch<'_>) -> Mat<f64> {
    let p = batch.p;
    let mut acc = vec![0.0; p * p];
    let mut row = vec![0.0; p * p];
    for i in 0..batch.n {
        batch.covariance_row(i, &mut row);
        for (a, r) in acc.iter_mut().zip(&row) {
            *a += r;
        }
    }
    let n = batch.n as f64;
    Mat::from_fn(p, p, |j, m| acc[j * p + m] / n)
}
