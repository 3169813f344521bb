//! The joint predictive log-likelihood of a sliding window of transitions under one model,
//! updated incrementally: each step adds p columns G_t = R^-1 (phi_t (x) I_p), their cross
//! products with the window's other columns, and refactors the (W p x W p) joint covariance, so
//! the per-step cost does not grow with t.

use std::collections::VecDeque;

use faer::{Mat, Side};

use crate::model::blr::Posterior;
use crate::{Error, Result};

/// One transition in the window, in the model's z-scored units.
#[derive(Clone, Debug)]
struct Entry {
    /// Ring slot this entry occupies in the cached Gram matrix.
    slot: usize,
    /// G_t, p columns of length d p.
    g: Vec<f64>,
    /// Residual y_t - mean_t.
    residual: Vec<f64>,
    /// Noise covariance Sigma(x_t), p x p row-major.
    noise: Vec<f64>,
}

/// Sliding-window joint log-likelihood of one model (seed eq. 3 on the last W transitions).
#[derive(Clone, Debug)]
pub struct WindowScorer {
    capacity: usize,
    p: usize,
    dp: usize,
    log_jacobian: f64,
    entries: VecDeque<Entry>,
    /// Epistemic Gram blocks G_s^T G_t between ring slots, (W p) x (W p) row-major.
    gram: Vec<f64>,
}

impl WindowScorer {
    /// A scorer for windows of up to `capacity` transitions. `log_jacobian_per_row` converts a
    /// z-scored density of one row to original units (minus the sum of log target scales).
    pub fn new(posterior: &Posterior, capacity: usize, log_jacobian_per_row: f64) -> Result<Self> {
        if capacity == 0 {
            return Err(Error::config("memory.window", "must be at least 1"));
        }
        let p = posterior.output_dim();
        let wp = capacity * p;
        Ok(Self {
            capacity,
            p,
            dp: posterior.feature_dim() * p,
            log_jacobian: log_jacobian_per_row,
            entries: VecDeque::with_capacity(capacity),
            gram: vec![0.0; wp * wp],
        })
    }

    /// Transitions currently in the window.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Empties the window (start of an episode).
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Adds a transition: features `phi` (d), noise covariance (p x p) and the residual
    /// `y - mean` (p), all in the model's z-scored units; drops the oldest beyond capacity.
    pub fn push(
        &mut self,
        posterior: &Posterior,
        phi: &[f64],
        noise: &[f64],
        residual: &[f64],
    ) -> Result<()> {
        let p = self.p;
        crate::error::check_len("window residual", p, residual.len())?;
        crate::error::check_len("window noise covariance", p * p, noise.len())?;
        let g = posterior.whitened_columns(phi)?;
        let slot = if self.entries.len() == self.capacity {
            self.entries.pop_front().map_or(0, |e| e.slot)
        } else {
            (0..self.capacity)
                .find(|s| self.entries.iter().all(|e| e.slot != *s))
                .unwrap_or(0)
        };
        let wp = self.capacity * p;
        let dp = self.dp;
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mut update = |other_slot: usize, other_g: &[f64]| {
            for j in 0..p {
                for m in 0..p {
                    let v = dot(&g[j * dp..(j + 1) * dp], &other_g[m * dp..(m + 1) * dp]);
                    self.gram[(slot * p + j) * wp + other_slot * p + m] = v;
                    self.gram[(other_slot * p + m) * wp + slot * p + j] = v;
                }
            }
        };
        for e in &self.entries {
            update(e.slot, &e.g);
        }
        update(slot, &g);
        self.entries.push_back(Entry {
            slot,
            g,
            residual: residual.to_vec(),
            noise: noise.to_vec(),
        });
        Ok(())
    }

    /// Joint log-likelihood of the window in original units (0 for an empty window).
    pub fn log_likelihood(&self) -> Result<f64> {
        let (p, n) = (self.p, self.entries.len());
        if n == 0 {
            return Ok(0.0);
        }
        let wp = self.capacity * p;
        let np = n * p;
        let mut cov = Mat::zeros(np, np);
        let mut r = Mat::zeros(np, 1);
        for (a, ea) in self.entries.iter().enumerate() {
            for j in 0..p {
                r[(a * p + j, 0)] = ea.residual[j];
                for (b, eb) in self.entries.iter().enumerate() {
                    for m in 0..p {
                        cov[(a * p + j, b * p + m)] =
                            self.gram[(ea.slot * p + j) * wp + eb.slot * p + m];
                    }
                }
                for m in 0..p {
                    cov[(a * p + j, a * p + m)] += ea.noise[j * p + m];
                }
            }
        }
        let llt = cov
            .llt(Side::Lower)
            .map_err(|_| Error::NotPositiveDefinite {
                what: "window joint predictive covariance".into(),
            })?;
        let l = llt.L();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            l,
            r.as_mut(),
            faer::Par::Seq,
        );
        let quad: f64 = (0..np).map(|i| r[(i, 0)] * r[(i, 0)]).sum();
        let log_det: f64 = 2.0 * (0..np).map(|i| l[(i, i)].ln()).sum::<f64>();
        let ll = -0.5 * (np as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad)
            + n as f64 * self.log_jacobian;
        if ll.is_finite() {
            Ok(ll)
        } else {
            Err(Error::non_finite("window log-likelihood"))
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    use super::*;
    use crate::model::blr::{Batch, BlrConfig, Method};

    fn rows(rng: &mut ChaCha8Rng, n: usize, d: usize, p: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let phi = (0..n * d).map(|_| rng.sample(StandardNormal)).collect();
        let mut chol = vec![0.0; n * p * p];
        for i in 0..n {
            for j in 0..p {
                for m in 0..j {
                    chol[i * p * p + j * p + m] = 0.3 * rng.sample::<f64, _>(StandardNormal);
                }
                chol[i * p * p + j * p + j] = rng.random_range(0.5..2.0);
            }
        }
        let y = (0..n * p).map(|_| rng.sample(StandardNormal)).collect();
        (phi, chol, y)
    }

    #[test]
    fn incremental_window_equals_direct_joint_likelihood() -> Result<()> {
        let (d, p, w) = (4, 3, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (phi, chol, y) = rows(&mut rng, 30, d, p);
        let post = Posterior::fit(
            &Batch::new(d, p, &phi, &chol)?,
            &y,
            None,
            &BlrConfig {
                prior_mean: crate::model::blr::PriorMean::Zero,
                ..Default::default()
            },
        )?;
        let (phi2, chol2, y2) = rows(&mut rng, 12, d, p);
        let jac = -0.25;
        let mut scorer = WindowScorer::new(&post, w, jac)?;
        for t in 0..12 {
            let batch_t = Batch::new(
                d,
                p,
                &phi2[t * d..(t + 1) * d],
                &chol2[t * p * p..(t + 1) * p * p],
            )?;
            let mean = post.predict_mean(&batch_t)?;
            let mut noise = vec![0.0; p * p];
            batch_t.covariance_row(0, &mut noise);
            let resid: Vec<f64> = (0..p).map(|j| y2[t * p + j] - mean[j]).collect();
            scorer.push(&post, &phi2[t * d..(t + 1) * d], &noise, &resid)?;
            let lo = (t + 1).saturating_sub(w);
            let n = t + 1 - lo;
            let window = Batch::new(
                d,
                p,
                &phi2[lo * d..(t + 1) * d],
                &chol2[lo * p * p..(t + 1) * p * p],
            )?;
            let direct = post.log_likelihood(&window, &y2[lo * p..(t + 1) * p], Method::Direct)?
                + n as f64 * jac;
            let got = scorer.log_likelihood()?;
            assert_eq!(scorer.len(), n);
            assert!(
                (got - direct).abs() < 1e-9 * direct.abs().max(1.0),
                "t={t}: {got} vs {direct}"
            );
        }
        scorer.clear();
        assert_eq!(scorer.log_likelihood()?, 0.0);
        Ok(())
    }
}
