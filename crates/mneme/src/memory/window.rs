//! The joint predictive log-likelihood of a sliding window of transitions under one model,
//! updated incrementally: each step adds p columns G_t = R^-1 (phi_t (x) I_p) and their cross
//! products with the window's other columns (one GEMM). While the window grows (every step of
//! an episode shorter than the window), the joint covariance's Cholesky factor is extended by
//! the new p rows (a triangular solve, O((n p)^2 p)) and the likelihood follows from the
//! running quadratic form and log-determinant; once the window is full and slides, its
//! (W p x W p) covariance is refactored each step. Either way the per-step cost does not grow
//! with t. The products run in faer: as plain loops, their f64 dot products (which the compiler
//! may not reorder into vector lanes) took about 1 ms per block and step at W = 100.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Mat, Par, Side};

use crate::model::blr::Posterior;
use crate::model::{Workspace, WorldModel, ZRows};
use crate::{Error, Result};

/// Which covariance the window's likelihood uses: the method's joint predictive, or an ablation
/// of it (`agent = "independent_window" | "aleatoric_only" | "epistemic_only"` in an
/// experiment). All four cost the same per step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowLikelihood {
    /// The joint predictive of the window (seed eq. 3): the aleatoric covariance of each step
    /// plus the epistemic covariance of all steps together, which correlates them (the method).
    #[default]
    Joint,
    /// The product of the per-step predictives: each step's aleatoric plus epistemic
    /// covariance, no cross-step terms.
    Independent,
    /// The product of per-step densities under the aleatoric covariance alone (the posterior
    /// mean as a point estimate).
    AleatoricOnly,
    /// The product of per-step densities under the epistemic covariance alone. Per step, since
    /// the joint epistemic covariance of W steps has rank at most the last layer's d p weights
    /// and is singular for windows longer than d steps.
    EpistemicOnly,
}

/// One transition in the window, in the model's z-scored units.
#[derive(Clone, Debug)]
struct Entry {
    /// Ring slot this entry occupies in the cached columns and Gram matrix.
    slot: usize,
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
    log_jacobian: f64,
    /// kappa, the model's calibration factor of the joint covariance.
    scale: f64,
    /// Which terms of the covariance the likelihood uses.
    form: WindowLikelihood,
    entries: VecDeque<Entry>,
    /// G columns by ring slot, d p x W p (slot s in columns s p..(s + 1) p).
    cols: Mat<f64>,
    /// Epistemic Gram blocks G_s^T G_t between ring slots, W p x W p.
    gram: Mat<f64>,
    /// Lower Cholesky factor of the window's joint covariance, rows and columns in entry order
    /// (the leading n p x n p part is in use).
    factor: Mat<f64>,
    /// The whitened residuals L^-1 r (n p).
    white: Vec<f64>,
    /// |L^-1 r|^2.
    quad: f64,
    /// log det of the joint covariance.
    log_det: f64,
}

impl WindowScorer {
    /// A sliding window of `capacity` transitions of `model`'s joint log-likelihood, in the
    /// model's original units and with its calibration.
    pub fn for_model(model: &WorldModel, capacity: usize) -> Result<Self> {
        Self::new(
            model.posterior(),
            capacity,
            -model.network().normalizer().log_jacobian(),
            model.calibration_scale(),
        )
    }

    /// Adds the transition `(x, y)` (model input, state displacement; original units) of
    /// `model`, the model this window was made for.
    pub fn push_transition(
        &mut self,
        model: &WorldModel,
        x: &[f64],
        y: &[f64],
        ws: &mut Workspace,
    ) -> Result<()> {
        let (rows, y_z) = model.z_transition(x, y, ws)?;
        self.push_z(model, &rows, &y_z)
    }

    /// [`WindowScorer::push_transition`] of a transition already through the network.
    pub(crate) fn push_z(&mut self, model: &WorldModel, rows: &ZRows, y_z: &[f64]) -> Result<()> {
        let (noise, residual) = model.window_terms(rows, y_z)?;
        self.push(model.posterior(), &rows.phi, &noise, &residual)
    }

    /// A scorer for windows of up to `capacity` transitions. `log_jacobian_per_row` converts a
    /// z-scored density of one row to original units (minus the sum of log target scales);
    /// `scale` is the model's calibration factor kappa (> 0): the joint covariance is kappa times
    /// the posterior's.
    pub fn new(
        posterior: &Posterior,
        capacity: usize,
        log_jacobian_per_row: f64,
        scale: f64,
    ) -> Result<Self> {
        if capacity == 0 {
            return Err(Error::config("memory.window", "must be at least 1"));
        }
        if !(scale.is_finite() && scale > 0.0) {
            return Err(Error::config(
                "window calibration scale",
                format!("must be finite and > 0, got {scale}"),
            ));
        }
        let p = posterior.output_dim();
        let wp = capacity * p;
        Ok(Self {
            capacity,
            p,
            log_jacobian: log_jacobian_per_row,
            scale,
            form: WindowLikelihood::Joint,
            entries: VecDeque::with_capacity(capacity),
            cols: Mat::zeros(posterior.feature_dim() * p, wp),
            gram: Mat::zeros(wp, wp),
            factor: Mat::zeros(wp, wp),
            white: Vec::with_capacity(wp),
            quad: 0.0,
            log_det: 0.0,
        })
    }

    /// Scores with `form` instead of the joint predictive (call before the first transition).
    pub fn with_likelihood(mut self, form: WindowLikelihood) -> Self {
        self.form = form;
        self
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
        self.white.clear();
        self.quad = 0.0;
        self.log_det = 0.0;
    }

    /// Adds a transition: features `phi` (d), noise covariance (p x p) and the residual
    /// `y - mean` (p), all in the model's z-scored units; drops the oldest beyond capacity.
    /// Fails, leaving the window as it was, if the joint covariance is not positive definite.
    /// Compiled for [`crate::simd::level`] (the factor's own products are faer's, which
    /// dispatches on its own).
    pub fn push(
        &mut self,
        posterior: &Posterior,
        phi: &[f64],
        noise: &[f64],
        residual: &[f64],
    ) -> Result<()> {
        crate::simd::vectorized(
            #[inline(always)]
            || self.push_body(posterior, phi, noise, residual),
        )
    }

    /// The body of [`Self::push`], inlined into each [`crate::simd`] level.
    #[inline(always)]
    fn push_body(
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
        let full = self.entries.len() == self.capacity;
        // Entries only leave by a clear or by sliding a full window, so a window that is not
        // full holds slots 0..len in order and the next free slot is its length.
        let slot = if full {
            self.entries.front().map_or(0, |e| e.slot)
        } else {
            self.entries.len()
        };
        // The slot of a full window's oldest entry is reused: keep what it held, so that a
        // failed slide can be undone.
        let saved = full.then(|| {
            (
                self.cols.subcols(slot * p, p).to_owned(),
                self.gram.subrows(slot * p, p).to_owned(),
            )
        });
        self.set_slot(slot, &g);
        let entry = Entry {
            slot,
            residual: residual.to_vec(),
            noise: noise.to_vec(),
        };
        if !full {
            self.extend(&entry)?;
            self.entries.push_back(entry);
            return Ok(());
        }
        let oldest = self.entries.pop_front();
        self.entries.push_back(entry);
        if let Err(e) = self.refactor() {
            self.entries.pop_back();
            if let (Some(o), Some((cols, rows))) = (oldest, saved) {
                self.entries.push_front(o);
                self.cols.subcols_mut(slot * p, p).copy_from(&cols);
                self.gram.subrows_mut(slot * p, p).copy_from(&rows);
                self.gram
                    .subcols_mut(slot * p, p)
                    .copy_from(rows.transpose());
            }
            self.refactor()?;
            return Err(e);
        }
        Ok(())
    }

    /// Stores the columns `g` (p columns of length d p, column j at `g[j d p..]`) in `slot` and
    /// their Gram blocks with every slot (G^T times all columns, one GEMM).
    #[inline(always)]
    fn set_slot(&mut self, slot: usize, g: &[f64]) {
        let (p, dp) = (self.p, self.cols.nrows());
        let wp = self.capacity * p;
        for j in 0..p {
            for (i, v) in g[j * dp..(j + 1) * dp].iter().enumerate() {
                self.cols[(i, slot * p + j)] = *v;
            }
        }
        let mut cross = Mat::zeros(p, wp);
        matmul(
            cross.as_mut(),
            Accum::Replace,
            self.cols.subcols(slot * p, p).transpose(),
            self.cols.as_ref(),
            1.0,
            Par::Seq,
        );
        self.gram.subrows_mut(slot * p, p).copy_from(&cross);
        self.gram
            .subcols_mut(slot * p, p)
            .copy_from(cross.transpose());
    }

    /// Covariance between rows `j` of entry `a` and `m` of entry `b` under the window's
    /// [`WindowLikelihood`]: the epistemic Gram block, plus the noise on the diagonal blocks.
    #[inline(always)]
    fn cov(&self, a: &Entry, j: usize, b: &Entry, m: usize) -> f64 {
        let same = a.slot == b.slot;
        let (epistemic, aleatoric) = match self.form {
            WindowLikelihood::Joint => (true, same),
            WindowLikelihood::Independent => (same, same),
            WindowLikelihood::AleatoricOnly => (false, same),
            WindowLikelihood::EpistemicOnly => (same, false),
        };
        let g = if epistemic {
            self.gram[(a.slot * self.p + j, b.slot * self.p + m)]
        } else {
            0.0
        };
        if aleatoric {
            g + a.noise[j * self.p + m]
        } else {
            g
        }
    }

    /// Extends the factor by the rows of `new` (not yet in `entries`): with the window's
    /// factor L11, L21 = C21 L11^-T, L22 = chol(C22 - L21 L21^T), and the whitened residual
    /// z2 = L22^-1 (r2 - L21 z1). Changes nothing on failure.
    #[inline(always)]
    fn extend(&mut self, new: &Entry) -> Result<()> {
        let p = self.p;
        let np = self.entries.len() * p;
        // X = L21^T (np x p) from L11 X = C21^T.
        let mut x = Mat::zeros(np, p);
        for (b, eb) in self.entries.iter().enumerate() {
            for m in 0..p {
                for j in 0..p {
                    x[(b * p + m, j)] = self.cov(eb, m, new, j);
                }
            }
        }
        solve_lower_triangular_in_place(self.factor.submatrix(0, 0, np, np), x.as_mut(), Par::Seq);
        // L22 from the Schur complement, and the new whitened residuals.
        let mut l22 = vec![0.0; p * p];
        let mut log_det = 0.0;
        for j in 0..p {
            for m in 0..=j {
                let cross: f64 = (0..np).map(|c| x[(c, j)] * x[(c, m)]).sum();
                let inner: f64 = (0..m).map(|k| l22[j * p + k] * l22[m * p + k]).sum();
                let s = self.cov(new, j, new, m) - cross - inner;
                if j == m {
                    if s.is_nan() || s <= 0.0 {
                        return Err(Error::NotPositiveDefinite {
                            what: "window joint predictive covariance".into(),
                        });
                    }
                    l22[j * p + j] = s.sqrt();
                    log_det += 2.0 * s.sqrt().ln();
                } else {
                    l22[j * p + m] = s / l22[m * p + m];
                }
            }
        }
        let mut z2 = vec![0.0; p];
        for j in 0..p {
            let known: f64 = (0..np).map(|c| x[(c, j)] * self.white[c]).sum::<f64>()
                + (0..j).map(|k| l22[j * p + k] * z2[k]).sum::<f64>();
            z2[j] = (new.residual[j] - known) / l22[j * p + j];
        }
        for j in 0..p {
            for c in 0..np {
                self.factor[(np + j, c)] = x[(c, j)];
            }
            for m in 0..p {
                self.factor[(np + j, np + m)] = if m <= j { l22[j * p + m] } else { 0.0 };
            }
        }
        self.quad += z2.iter().map(|v| v * v).sum::<f64>();
        self.log_det += log_det;
        self.white.extend(z2);
        Ok(())
    }

    /// Factors the whole window's joint covariance afresh (after a slide).
    #[inline(always)]
    fn refactor(&mut self) -> Result<()> {
        let p = self.p;
        let np = self.entries.len() * p;
        let mut cov = Mat::zeros(np, np);
        let mut r = Mat::zeros(np, 1);
        for (a, ea) in self.entries.iter().enumerate() {
            for j in 0..p {
                r[(a * p + j, 0)] = ea.residual[j];
                for (b, eb) in self.entries.iter().enumerate() {
                    for m in 0..p {
                        cov[(a * p + j, b * p + m)] = self.cov(ea, j, eb, m);
                    }
                }
            }
        }
        let llt = cov
            .llt(Side::Lower)
            .map_err(|_| Error::NotPositiveDefinite {
                what: "window joint predictive covariance".into(),
            })?;
        let l = llt.L();
        solve_lower_triangular_in_place(l, r.as_mut(), Par::Seq);
        self.factor.submatrix_mut(0, 0, np, np).copy_from(l);
        self.white.clear();
        self.white.extend((0..np).map(|i| r[(i, 0)]));
        self.quad = self.white.iter().map(|v| v * v).sum();
        self.log_det = 2.0 * (0..np).map(|i| l[(i, i)].ln()).sum::<f64>();
        Ok(())
    }

    /// Joint log-likelihood of the window in original units (0 for an empty window).
    pub fn log_likelihood(&self) -> Result<f64> {
        let n = self.entries.len();
        if n == 0 {
            return Ok(0.0);
        }
        let np = (n * self.p) as f64;
        let ll = -0.5
            * (np * (2.0 * std::f64::consts::PI * self.scale).ln()
                + self.log_det
                + self.quad / self.scale)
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
        let mut scorer = WindowScorer::new(&post, w, jac, 1.0)?;
        let push = |scorer: &mut WindowScorer, t: usize| -> Result<()> {
            let rows = Batch::new(
                d,
                p,
                &phi2[t * d..(t + 1) * d],
                &chol2[t * p * p..(t + 1) * p * p],
            )?;
            let mean = post.predict_mean(&rows)?;
            let mut noise = vec![0.0; p * p];
            rows.covariance_row(0, &mut noise);
            let resid: Vec<f64> = (0..p).map(|j| y2[t * p + j] - mean[j]).collect();
            scorer.push(&post, &phi2[t * d..(t + 1) * d], &noise, &resid)
        };
        // The direct joint log-likelihood of rows lo..hi.
        let direct = |lo: usize, hi: usize| -> Result<f64> {
            let window = Batch::new(d, p, &phi2[lo * d..hi * d], &chol2[lo * p * p..hi * p * p])?;
            Ok(
                post.log_likelihood(&window, &y2[lo * p..hi * p], Method::Direct)?
                    + (hi - lo) as f64 * jac,
            )
        };
        // Growing (t < w), then sliding.
        for t in 0..12 {
            push(&mut scorer, t)?;
            let lo = (t + 1).saturating_sub(w);
            let (got, want) = (scorer.log_likelihood()?, direct(lo, t + 1)?);
            assert_eq!(scorer.len(), t + 1 - lo);
            assert!(
                (got - want).abs() < 1e-9 * want.abs().max(1.0),
                "t={t}: {got} vs {want}"
            );
        }
        scorer.clear();
        assert_eq!(scorer.log_likelihood()?, 0.0);
        // After a clear the window grows again from an empty factor.
        for t in 0..3 {
            push(&mut scorer, t)?;
        }
        let (got, want) = (scorer.log_likelihood()?, direct(0, 3)?);
        assert!(
            (got - want).abs() < 1e-9 * want.abs().max(1.0),
            "{got} vs {want}"
        );
        // A row whose covariance is not positive definite is refused, growing or sliding,
        // and the window stays as it was.
        let bad_noise: Vec<f64> = (0..p * p)
            .map(|t| if t % (p + 1) == 0 { -100.0 } else { 0.0 })
            .collect();
        for t in 3..=w {
            let before = (scorer.len(), scorer.log_likelihood()?);
            let pushed = scorer.push(&post, &phi2[..d], &bad_noise, &y2[..p]);
            assert!(pushed.is_err(), "t={t}");
            assert_eq!((scorer.len(), scorer.log_likelihood()?), before);
            push(&mut scorer, t)?;
        }
        let (got, want) = (scorer.log_likelihood()?, direct(1, w + 1)?);
        assert!(
            (got - want).abs() < 1e-9 * want.abs().max(1.0),
            "{got} vs {want}"
        );
        Ok(())
    }

    /// log N(r; 0, c) for a p x p row-major covariance.
    fn gaussian_ll(r: &[f64], c: &[f64]) -> f64 {
        let p = r.len();
        let m = Mat::from_fn(p, p, |i, j| c[i * p + j]);
        let llt = m.llt(Side::Lower).expect("positive definite");
        let mut z = Mat::from_fn(p, 1, |i, _| r[i]);
        solve_lower_triangular_in_place(llt.L(), z.as_mut(), Par::Seq);
        let log_det: f64 = (0..p).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
        let quad: f64 = (0..p).map(|i| z[(i, 0)].powi(2)).sum();
        -0.5 * (p as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad)
    }

    #[test]
    fn each_ablated_window_is_the_product_of_its_per_step_densities() -> Result<()> {
        let (d, p, w) = (3, 2, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (phi, chol, y) = rows(&mut rng, 20, d, p);
        let post = Posterior::fit(
            &Batch::new(d, p, &phi, &chol)?,
            &y,
            None,
            &BlrConfig::default(),
        )?;
        let (phi2, chol2, y2) = rows(&mut rng, 7, d, p);
        let scale = 1.7;
        for form in [
            WindowLikelihood::Independent,
            WindowLikelihood::AleatoricOnly,
            WindowLikelihood::EpistemicOnly,
        ] {
            let mut scorer = WindowScorer::new(&post, w, 0.0, scale)?.with_likelihood(form);
            let mut per_step = Vec::new();
            for t in 0..7 {
                let row = Batch::new(
                    d,
                    p,
                    &phi2[t * d..(t + 1) * d],
                    &chol2[t * p * p..(t + 1) * p * p],
                )?;
                let mean = post.predict_mean(&row)?;
                let mut noise = vec![0.0; p * p];
                row.covariance_row(0, &mut noise);
                let resid: Vec<f64> = (0..p).map(|j| y2[t * p + j] - mean[j]).collect();
                scorer.push(&post, &phi2[t * d..(t + 1) * d], &noise, &resid)?;
                // The step's covariance from the posterior's per-row predictive.
                let pred = &post.predict(&row)?[0];
                let c: Vec<f64> = (0..p * p)
                    .map(|t| {
                        scale
                            * match form {
                                WindowLikelihood::AleatoricOnly => pred.aleatoric[t],
                                WindowLikelihood::EpistemicOnly => pred.epistemic[t],
                                _ => pred.aleatoric[t] + pred.epistemic[t],
                            }
                    })
                    .collect();
                per_step.push(gaussian_ll(&resid, &c));
                let lo = (t + 1).saturating_sub(w);
                let want: f64 = per_step[lo..].iter().sum();
                let got = scorer.log_likelihood()?;
                assert!(
                    (got - want).abs() < 1e-9 * want.abs().max(1.0),
                    "{form:?} t={t}: {got} vs {want}"
                );
            }
        }
        Ok(())
    }
}
