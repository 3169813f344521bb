//! The joint predictive log-likelihood of a sliding window of transitions under one model, at a
//! cost per step that depends on neither the window's length nor the episode's.
//!
//! In the block posterior's whitened weights u = R^T (beta - mu) (prior N(0, I)), row t's
//! displacement is y_t = Phi_t^T mu + G_t^T u + e_t with G_t = R^-1 (phi_t (x) I_p) and noise
//! e_t ~ N(0, S_t). The window's joint density (seed eq. 3) is the evidence of a Bayesian
//! linear regression on u, in information form: with S_t = L_t L_t^T, z_t = L_t^-1 r_t for the
//! residual r_t = y_t - Phi_t^T mu, W_t = G_t L_t^-T (d p x p), Lambda = I + sum_t W_t W_t^T and
//! b = sum_t W_t z_t,
//!
//!   log p(window) = -1/2 [n p log 2 pi + sum_t log|S_t| + sum_t |z_t|^2 + log|Lambda|
//!                         - b^T Lambda^-1 b].
//!
//! A transition entering the window is a rank-p update of Lambda's Cholesky factor, one leaving
//! it a rank-p downdate (faer's `rank_r_update_clobber`), and the sums are running sums: each
//! step costs O((d p)^2 p) whether the window holds 10 transitions or 10 000 (the direct joint
//! factor of the (n p x n p) covariance costs O((n p)^3)). A downdate that fails to factor (only
//! through rounding) rebuilds the factor from the window's transitions. The ablations of
//! [`WindowLikelihood`] are products of per-step densities: running sums of those.

use std::collections::VecDeque;

use faer::linalg::cholesky::llt::update::rank_r_update_clobber;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Col, Mat, Par, Side};
use serde::{Deserialize, Serialize};

use crate::model::blr::Posterior;
use crate::model::{Workspace, WorldModel, ZRows};
use crate::{Error, Result};

/// Which covariance the window's likelihood uses: the method's joint predictive, or an ablation
/// of it (`agent = "independent_window" | "aleatoric_only" | "epistemic_only"` in an
/// experiment).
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
    /// Its features (to recompute G_t when it leaves a joint window).
    phi: Vec<f64>,
    /// The lower Cholesky factor L_t of its noise covariance, p x p row-major (joint only).
    noise_factor: Vec<f64>,
    /// z_t = L_t^-1 r_t (joint only).
    z: Vec<f64>,
    /// log det of its covariance (the noise for the joint form, the step's own otherwise).
    log_det: f64,
    /// Its whitened residual |C^-1/2 r|^2 under that covariance.
    quad: f64,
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
    /// Lambda and b over the last layer's d p whitened weights (joint only).
    info: Information,
    /// sum_t of the entries' `log_det` and `quad`.
    log_det: f64,
    quad: f64,
}

/// The running sums of a window's information form over k latent coordinates u ~ N(0, I_k)
/// that every transition of the window shares (y_t = mean_t + G_t^T u + e_t, e_t ~ N(0, S_t)):
/// the lower Cholesky factor of Lambda = I + sum_t W_t W_t^T and b = sum_t W_t z_t, with
/// W_t = G_t L_t^-T (k x p) and z_t = L_t^-1 r_t for S_t = L_t L_t^T. The coordinates are the
/// last layer's d p whitened weights for one model ([`WindowScorer`]), an ensemble's N members
/// for [`super::EnsembleWindow`].
#[derive(Clone, Debug)]
pub(super) struct Information {
    factor: Mat<f64>,
    b: Vec<f64>,
}

impl Information {
    /// Sums over no transition: Lambda = I_k, b = 0.
    pub(super) fn new(k: usize) -> Self {
        Self {
            factor: Mat::identity(k, k),
            b: vec![0.0; k],
        }
    }

    /// Back to no transition.
    pub(super) fn reset(&mut self) {
        let k = self.b.len();
        self.factor = Mat::identity(k, k);
        self.b.fill(0.0);
    }

    /// A transition's W_t and z_t into Lambda and b (b first: the update consumes W). On an
    /// error the factor may be clobbered: rebuild.
    #[inline(always)]
    pub(super) fn add(&mut self, w: Mat<f64>, z: &[f64]) -> Result<()> {
        for (bi, wz) in self.b.iter_mut().zip(times(&w, z)) {
            *bi += wz;
        }
        self.update(w, 1.0)
    }

    /// A transition's W_t and z_t out of Lambda and b. An error (a downdate lost to rounding)
    /// leaves the factor clobbered: rebuild.
    #[inline(always)]
    pub(super) fn remove(&mut self, w: Mat<f64>, z: &[f64]) -> Result<()> {
        for (bi, wz) in self.b.iter_mut().zip(times(&w, z)) {
            *bi -= wz;
        }
        self.update(w, -1.0)
    }

    /// Lambda's factor after Lambda + sign W W^T (W is consumed by the update).
    #[inline(always)]
    fn update(&mut self, mut w: Mat<f64>, sign: f64) -> Result<()> {
        let mut alpha = Col::<f64>::full(w.ncols(), sign);
        rank_r_update_clobber(self.factor.as_mut(), w.as_mut(), alpha.as_diagonal_mut()).map_err(
            |_| Error::NotPositiveDefinite {
                what: "window information matrix".into(),
            },
        )
    }

    /// `(b^T Lambda^-1 b, log|Lambda|)`: what the shared coordinates take off the window's
    /// quadratic form and add to its log-determinant.
    pub(super) fn terms(&self) -> (f64, f64) {
        let k = self.b.len();
        let mut y = Mat::from_fn(k, 1, |i, _| self.b[i]);
        solve_lower_triangular_in_place(self.factor.as_ref(), y.as_mut(), Par::Seq);
        (
            (0..k).map(|i| y[(i, 0)] * y[(i, 0)]).sum::<f64>(),
            2.0 * (0..k).map(|i| self.factor[(i, i)].ln()).sum::<f64>(),
        )
    }
}

/// The Gaussian log-density of a window of `n` transitions of `p` outputs from its total
/// log-determinant and quadratic form (before the covariance scale `scale`, which multiplies
/// the whole covariance), plus `n` times the per-row `log_jacobian`; an error when not finite.
pub(super) fn window_log_density(
    n: usize,
    p: usize,
    scale: f64,
    log_det: f64,
    quad: f64,
    log_jacobian: f64,
) -> Result<f64> {
    let np = (n * p) as f64;
    let ll = -0.5 * (np * (2.0 * std::f64::consts::PI * scale).ln() + log_det + quad / scale)
        + n as f64 * log_jacobian;
    if ll.is_finite() {
        Ok(ll)
    } else {
        Err(Error::non_finite("window log-likelihood"))
    }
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
        let dp = posterior.feature_dim() * posterior.output_dim();
        Ok(Self {
            capacity,
            p: posterior.output_dim(),
            log_jacobian: log_jacobian_per_row,
            scale,
            form: WindowLikelihood::Joint,
            entries: VecDeque::with_capacity(capacity.min(1 << 12)),
            info: Information::new(dp),
            log_det: 0.0,
            quad: 0.0,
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
        self.reset_sums();
    }

    fn reset_sums(&mut self) {
        self.info.reset();
        self.log_det = 0.0;
        self.quad = 0.0;
    }

    /// Adds a transition: features `phi` (d), noise covariance (p x p) and the residual
    /// `y - mean` (p), all in the model's z-scored units; drops the oldest beyond capacity.
    /// Fails, leaving the window as it was, if the step's covariance is not positive definite.
    /// Compiled for [`crate::simd::level`] (the factor's own updates are faer's, which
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
        crate::error::check_finite("window features", phi)?;
        crate::error::check_finite("window noise covariance", noise)?;
        crate::error::check_finite("window residual", residual)?;
        let g = posterior.whitened_columns(phi)?;
        let entry = if self.form == WindowLikelihood::Joint {
            let l = small_cholesky(noise, p)?;
            let z = forward(&l, residual, p);
            Entry {
                phi: phi.to_vec(),
                log_det: log_det_of(&l, p),
                quad: z.iter().map(|v| v * v).sum(),
                noise_factor: l,
                z,
            }
        } else {
            let dp = g.len() / p;
            let (epistemic, aleatoric) = match self.form {
                WindowLikelihood::EpistemicOnly => (true, false),
                WindowLikelihood::AleatoricOnly => (false, true),
                _ => (true, true),
            };
            let mut cov = vec![0.0; p * p];
            for j in 0..p {
                for m in 0..p {
                    let e = if epistemic {
                        (0..dp).map(|k| g[j * dp + k] * g[m * dp + k]).sum()
                    } else {
                        0.0
                    };
                    cov[j * p + m] = e + if aleatoric { noise[j * p + m] } else { 0.0 };
                }
            }
            let l = small_cholesky(&cov, p)?;
            let z = forward(&l, residual, p);
            Entry {
                phi: Vec::new(),
                noise_factor: Vec::new(),
                log_det: log_det_of(&l, p),
                quad: z.iter().map(|v| v * v).sum(),
                z: Vec::new(),
            }
        };
        if self.form == WindowLikelihood::Joint {
            let w = columns(&g, &entry.noise_factor, p);
            if let Err(e) = self.info.add(w, &entry.z) {
                // The update may have clobbered the factor: restore the window as it was.
                self.rebuild(posterior)?;
                return Err(e);
            }
        }
        self.log_det += entry.log_det;
        self.quad += entry.quad;
        self.entries.push_back(entry);
        if self.entries.len() > self.capacity {
            self.drop_oldest(posterior)?;
        }
        Ok(())
    }

    /// Removes the oldest transition: a downdate of Lambda and its terms out of the sums; a
    /// downdate lost to rounding rebuilds Lambda from the transitions left.
    #[inline(always)]
    fn drop_oldest(&mut self, posterior: &Posterior) -> Result<()> {
        let Some(old) = self.entries.pop_front() else {
            return Ok(());
        };
        self.log_det -= old.log_det;
        self.quad -= old.quad;
        if self.form != WindowLikelihood::Joint {
            return Ok(());
        }
        let w = columns(
            &posterior.whitened_columns(&old.phi)?,
            &old.noise_factor,
            self.p,
        );
        if self.info.remove(w, &old.z).is_err() {
            self.rebuild(posterior)?;
        }
        Ok(())
    }

    /// Lambda, b and the sums afresh from the window's transitions.
    fn rebuild(&mut self, posterior: &Posterior) -> Result<()> {
        self.reset_sums();
        let entries = std::mem::take(&mut self.entries);
        let mut added = Ok(());
        for e in &entries {
            added = posterior
                .whitened_columns(&e.phi)
                .and_then(|g| self.info.add(columns(&g, &e.noise_factor, self.p), &e.z));
            if added.is_err() {
                break;
            }
            self.log_det += e.log_det;
            self.quad += e.quad;
        }
        self.entries = entries;
        added
    }

    /// Joint log-likelihood of the window in original units (0 for an empty window).
    pub fn log_likelihood(&self) -> Result<f64> {
        let n = self.entries.len();
        if n == 0 {
            return Ok(0.0);
        }
        let (mut log_det, mut quad) = (self.log_det, self.quad);
        if self.form == WindowLikelihood::Joint {
            let (shared_quad, shared_log_det) = self.info.terms();
            quad -= shared_quad;
            log_det += shared_log_det;
        }
        window_log_density(n, self.p, self.scale, log_det, quad, self.log_jacobian)
    }
}

/// W_t = G_t L_t^-T (k x p) from G_t (`g`, k x p with column j at `g[j k..]`) and the p x p
/// lower factor L_t.
#[inline(always)]
pub(super) fn columns(g: &[f64], l: &[f64], p: usize) -> Mat<f64> {
    let dp = g.len() / p;
    // Row k of W solves L_t w = (row k of G_t) by forward substitution.
    let mut w = Mat::zeros(dp, p);
    let mut row = vec![0.0; p];
    for k in 0..dp {
        for (j, r) in row.iter_mut().enumerate() {
            *r = g[j * dp + k];
        }
        forward_in_place(l, &mut row, p);
        for (j, v) in row.iter().enumerate() {
            w[(k, j)] = *v;
        }
    }
    w
}

/// The lower Cholesky factor of a p x p row-major covariance; an error when it is not positive
/// definite.
pub(super) fn small_cholesky(c: &[f64], p: usize) -> Result<Vec<f64>> {
    let m = Mat::from_fn(p, p, |i, j| c[i * p + j]);
    let llt = m.llt(Side::Lower).map_err(|_| Error::NotPositiveDefinite {
        what: "window step covariance".into(),
    })?;
    let l = llt.L();
    Ok((0..p * p)
        .map(|t| {
            if t % p <= t / p {
                l[(t / p, t % p)]
            } else {
                0.0
            }
        })
        .collect())
}

/// L^-1 v for a p x p row-major lower-triangular L.
#[inline(always)]
pub(super) fn forward(l: &[f64], v: &[f64], p: usize) -> Vec<f64> {
    let mut out = v.to_vec();
    forward_in_place(l, &mut out, p);
    out
}

/// v <- L^-1 v for a p x p row-major lower-triangular L.
#[inline(always)]
fn forward_in_place(l: &[f64], v: &mut [f64], p: usize) {
    for j in 0..p {
        let known: f64 = (0..j).map(|k| l[j * p + k] * v[k]).sum();
        v[j] = (v[j] - known) / l[j * p + j];
    }
}

/// log det of L L^T for a p x p row-major lower-triangular L.
pub(super) fn log_det_of(l: &[f64], p: usize) -> f64 {
    2.0 * (0..p).map(|j| l[j * p + j].ln()).sum::<f64>()
}

/// W z for W (k x p) and z (p).
#[inline(always)]
fn times<'a>(w: &'a Mat<f64>, z: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
    (0..w.nrows()).map(move |k| (0..w.ncols()).map(|j| w[(k, j)] * z[j]).sum())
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
        // 60 rows through a window of 5: it grows, then slides 55 times (each slide a downdate).
        let (phi2, chol2, y2) = rows(&mut rng, 60, d, p);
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
        for t in 0..60 {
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
