//! The predictive distribution: per input (aleatoric and epistemic parts), and jointly over a
//! set of inputs (seed eq. 3), whose epistemic cross-covariances couple the rows.

use faer::Mat;

use super::linalg::{cholesky, log_det, solve_lower};
use super::{Batch, Posterior, data_terms};
use crate::error::{check_finite, check_len};
use crate::{Error, Result};

/// The predictive distribution of one input, in its parts (all p x p row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Predictive {
    /// Predictive mean B_mu^T phi(x) (p).
    pub mean: Vec<f64>,
    /// Aleatoric (noise) covariance Sigma(x) from the covariance head.
    pub aleatoric: Vec<f64>,
    /// Epistemic covariance (phi (x) I)^T Lambda^-1 (phi (x) I).
    pub epistemic: Vec<f64>,
}

/// The joint predictive Gaussian of n inputs: mean (n p) and covariance (n p x n p, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct JointPredictive {
    /// Stacked means [m_1; ...; m_n].
    pub mean: Vec<f64>,
    /// Covariance with blocks (j, k) = (phi_j (x) I)^T Lambda^-1 (phi_k (x) I) + [j = k] Sigma_j.
    pub cov: Vec<f64>,
}

/// How [`Posterior::joint_quadratic`] evaluates the joint Gaussian.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Direct when n p <= d p, Woodbury otherwise: cost linear in n for large n.
    Auto,
    /// Form and factor the n p x n p covariance.
    Direct,
    /// Determinant lemma and Woodbury through the d p x d p updated precision.
    Woodbury,
}

impl Posterior {
    fn check_batch(&self, batch: &Batch<'_>) -> Result<()> {
        check_len("feature dimension d", self.d, batch.d)?;
        check_len("output dimension p", self.p, batch.p)
    }

    /// Posterior-mean prediction for every row (n x p, row-major).
    pub fn predict_mean(&self, batch: &Batch<'_>) -> Result<Vec<f64>> {
        self.check_batch(batch)?;
        let (d, p) = (self.d, self.p);
        let mut out = vec![0.0; batch.n * p];
        for i in 0..batch.n {
            let phi = batch.phi_row(i);
            for j in 0..p {
                out[i * p + j] = (0..d).map(|k| phi[k] * self.mean[k * p + j]).sum();
            }
        }
        Ok(out)
    }

    /// G = R^-1 Phi_I^T (d p x n p): the epistemic covariance of the rows is G^T G.
    fn whitened_design(&self, batch: &Batch<'_>) -> Mat<f64> {
        let (d, p) = (self.d, self.p);
        let mut g = Mat::zeros(d * p, batch.n * p);
        for i in 0..batch.n {
            let phi = batch.phi_row(i);
            for j in 0..p {
                for k in 0..d {
                    g[(k * p + j, i * p + j)] = phi[k];
                }
            }
        }
        solve_lower(self.factor.l.as_ref(), &mut g);
        g
    }

    /// The p columns of G = R^-1 (phi (x) I_p) for one feature row (column j at
    /// `out[j * d p..(j + 1) * d p]`): the epistemic covariance between rows s and t is
    /// G_s^T G_t, which lets a sliding window update its joint covariance incrementally.
    pub fn whitened_columns(&self, phi: &[f64]) -> Result<Vec<f64>> {
        check_len("feature row", self.d, phi.len())?;
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        let mut g = Mat::zeros(dp, p);
        for j in 0..p {
            for k in 0..d {
                g[(k * p + j, j)] = phi[k];
            }
        }
        solve_lower(self.factor.l.as_ref(), &mut g);
        Ok((0..p * dp).map(|t| g[(t % dp, t / dp)]).collect())
    }

    /// Per-row leverage h(x) = tr(Sigma(x)^-1 E(x)) / p: the epistemic covariance E(x) in units
    /// of the noise, averaged over the outputs. It generalises the hat-matrix diagonal of linear
    /// regression (where it is x^T (X^T X)^-1 x); inputs with a leverage above the largest over
    /// the training inputs lie outside the data's hull ("hidden extrapolation").
    pub fn leverage(&self, batch: &Batch<'_>) -> Result<Vec<f64>> {
        self.check_batch(batch)?;
        let p = self.p;
        // Chunks bound the whitened design's memory (d p x chunk p).
        const CHUNK: usize = 256;
        let mut out = Vec::with_capacity(batch.n);
        let mut prec = vec![0.0; p * p];
        for start in (0..batch.n).step_by(CHUNK) {
            let rows = CHUNK.min(batch.n - start);
            let pp = p * p;
            let part = Batch {
                n: rows,
                d: self.d,
                p,
                phi: &batch.phi[start * self.d..(start + rows) * self.d],
                prec_chol: &batch.prec_chol[start * pp..(start + rows) * pp],
            };
            let g = self.whitened_design(&part);
            for i in 0..rows {
                part.precision_row(i, &mut prec);
                let mut trace = 0.0;
                for j in 0..p {
                    for m in 0..p {
                        let (cj, cm) = (g.col(i * p + j), g.col(i * p + m));
                        let e: f64 = cj.iter().zip(cm.iter()).map(|(a, b)| a * b).sum();
                        trace += prec[j * p + m] * e;
                    }
                }
                out.push(trace / p as f64);
            }
        }
        Ok(out)
    }

    /// Per-row predictive mean, aleatoric and epistemic covariance.
    pub fn predict(&self, batch: &Batch<'_>) -> Result<Vec<Predictive>> {
        let mean = self.predict_mean(batch)?;
        let p = self.p;
        let mut out = Vec::with_capacity(batch.n);
        for i in 0..batch.n {
            let single = Batch {
                n: 1,
                d: self.d,
                p,
                phi: batch.phi_row(i),
                prec_chol: batch.chol_row(i),
            };
            let g = self.whitened_design(&single);
            let epi = g.transpose() * &g;
            let mut aleatoric = vec![0.0; p * p];
            batch.covariance_row(i, &mut aleatoric);
            out.push(Predictive {
                mean: mean[i * p..(i + 1) * p].to_vec(),
                aleatoric,
                epistemic: (0..p * p).map(|t| epi[(t / p, t % p)]).collect(),
            });
        }
        Ok(out)
    }

    /// The dense joint predictive of the rows (costs (n p)^2 memory: for windows and tests).
    pub fn joint_predictive(&self, batch: &Batch<'_>) -> Result<JointPredictive> {
        let mean = self.predict_mean(batch)?;
        let cov = self.joint_covariance(batch);
        let np = batch.n * self.p;
        Ok(JointPredictive {
            mean,
            cov: (0..np * np).map(|t| cov[(t / np, t % np)]).collect(),
        })
    }

    fn joint_covariance(&self, batch: &Batch<'_>) -> Mat<f64> {
        let p = self.p;
        let g = self.whitened_design(batch);
        let mut cov = g.transpose() * &g;
        let mut block = vec![0.0; p * p];
        for i in 0..batch.n {
            batch.covariance_row(i, &mut block);
            for j in 0..p {
                for m in 0..p {
                    cov[(i * p + j, i * p + m)] += block[j * p + m];
                }
            }
        }
        cov
    }

    /// For residuals `r` (n x p) of the batch's rows, returns (r^T C^-1 r, log|C|) with C the
    /// joint predictive covariance: the Mahalanobis statistic of the chi^2 test and the parts of
    /// the joint log-likelihood.
    pub fn joint_quadratic(
        &self,
        batch: &Batch<'_>,
        r: &[f64],
        method: Method,
    ) -> Result<(f64, f64)> {
        self.check_batch(batch)?;
        check_len("residuals (n x p)", batch.n * self.p, r.len())?;
        check_finite("residuals", r)?;
        let (np, dp) = (batch.n * self.p, self.d * self.p);
        let direct = match method {
            Method::Direct => true,
            Method::Woodbury => false,
            Method::Auto => np <= dp,
        };
        if direct {
            let cov = self.joint_covariance(batch);
            let f = cholesky(cov.as_ref(), "joint predictive covariance")?;
            let mut z = Mat::from_fn(np, 1, |i, _| r[i]);
            solve_lower(f.l.as_ref(), &mut z);
            let quad = (0..np).map(|i| z[(i, 0)] * z[(i, 0)]).sum();
            return Ok((quad, log_det(f.l.as_ref())));
        }
        // Lambda' = Lambda + A^T S^-1 A; log|C| = log|S| + log|Lambda'| - log|Lambda|;
        // r^T C^-1 r = r^T S^-1 r - b^T Lambda'^-1 b with b = A^T S^-1 r.
        let zero = vec![0.0; dp];
        let (a, b, r_s_r) = data_terms(batch, r, &zero);
        let updated = &self.lambda + &a;
        let f = cholesky(updated.as_ref(), "window-updated posterior precision")?;
        let mut z = Mat::from_fn(dp, 1, |i, _| b[i]);
        solve_lower(f.l.as_ref(), &mut z);
        let b_lambda_b: f64 = (0..dp).map(|i| z[(i, 0)] * z[(i, 0)]).sum();
        let log_det_c =
            -batch.log_det_precision() + log_det(f.l.as_ref()) - log_det(self.factor.l.as_ref());
        Ok((r_s_r - b_lambda_b, log_det_c))
    }

    /// Joint predictive log-density of targets `y` (n x p) at the batch's rows, in the model's
    /// (z-scored) units.
    pub fn log_likelihood(&self, batch: &Batch<'_>, y: &[f64], method: Method) -> Result<f64> {
        check_len("targets (n x p)", batch.n * self.p, y.len())?;
        let mean = self.predict_mean(batch)?;
        let r: Vec<f64> = y.iter().zip(&mean).map(|(a, b)| a - b).collect();
        let (quad, log_det_c) = self.joint_quadratic(batch, &r, method)?;
        let np = r.len() as f64;
        let ll = -0.5 * (np * (2.0 * std::f64::consts::PI).ln() + log_det_c + quad);
        if ll.is_finite() {
            Ok(ll)
        } else {
            Err(Error::non_finite("joint predictive log-likelihood"))
        }
    }
}
