//! The joint predictive log-likelihood of a sliding window of transitions under one model, at a
//! cost per step that depends on neither the window's length nor the episode's.
//!
//! The window's joint density (seed eq. 3: each row's noise covariance plus the epistemic
//! covariance of all rows together) is the product of its rows' one-step predictives, each
//! under the block's posterior conditioned on the rows before it in the window:
//!
//!   log p(y_1..y_n) = sum_t log N(y_t; A_t^T mu_{t-1}, S_t + A_t^T Sigma_{t-1} A_t),
//!
//! with (mu_t, Sigma_t) the last layer's posterior given the block's data and rows 1..t
//! ([`super::kalman`], a Kalman filter over the weights). A row entering the window adds its
//! term; the oldest row leaving takes off its density given the others, -1/2 [p log 2 pi +
//! 2 log|S| - log|X| + e^T X^-1 e] with X = S - A^T Sigma A and e = y - A^T mu under the window
//! that still holds it, and the filter takes it out (its noise covariance negated). Each step
//! costs O((d p)^2 p) whether the window holds 10 transitions or 10 000 (the direct joint
//! factor of the (n p x n p) covariance costs O((n p)^3)). A row whose removal does not
//! factor (only through rounding) rebuilds the window from its transitions. A window of one
//! transition is that row's own predictive. The ablations of [`WindowLikelihood`] are products
//! of per-step densities: running sums of those.

use std::collections::VecDeque;
use std::sync::Arc;

use faer::{Mat, Side};
use serde::{Deserialize, Serialize};

use super::kalman::WindowPosterior;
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
    /// Its features, noise covariance S (p x p row-major) and residual y - A^T mu from the
    /// block's mean: what its removal from a joint window needs (empty for the ablations).
    phi: Vec<f64>,
    noise: Vec<f64>,
    residual: Vec<f64>,
    /// An ablation's log det of the step's covariance and whitened residual |C^-1/2 r|^2.
    log_det: f64,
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
    /// The last layer's posterior given the window (joint windows of more than one
    /// transition; made at the first transition).
    posterior: Option<WindowPosterior>,
    /// The window's log-determinant and quadratic form: sums of the rows' terms.
    log_det: f64,
    quad: f64,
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
        Ok(Self {
            capacity,
            p: posterior.output_dim(),
            log_jacobian: log_jacobian_per_row,
            scale,
            form: WindowLikelihood::Joint,
            entries: VecDeque::with_capacity(capacity.min(1 << 12)),
            posterior: None,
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
        if let Some(state) = &mut self.posterior {
            state.reset();
        }
        self.log_det = 0.0;
        self.quad = 0.0;
    }

    /// Whether the window conditions the last layer on its transitions: the joint form over
    /// more than one transition (one transition's joint predictive is its own).
    fn conditions(&self) -> bool {
        self.form == WindowLikelihood::Joint && self.capacity > 1
    }

    /// Adds a transition: features `phi` (d), noise covariance (p x p) and the residual
    /// `y - mean` (p), all in the model's z-scored units; drops the oldest beyond capacity.
    /// Every transition of a window must come from the same `posterior`. Fails, leaving the
    /// window as it was, if the step's covariance is not positive definite. Compiled for
    /// [`crate::simd::level`].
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
        crate::error::check_len("window features", posterior.feature_dim(), phi.len())?;
        crate::error::check_finite("window features", phi)?;
        crate::error::check_finite("window noise covariance", noise)?;
        crate::error::check_finite("window residual", residual)?;
        if self.conditions() {
            self.push_joint(posterior, phi, noise, residual)
        } else {
            self.push_ablated(posterior, phi, noise, residual)
        }
    }

    /// [`Self::push`] into a joint window: the transition into the window's posterior and its
    /// one-step predictive into the sums; the oldest out of both when the window is full.
    #[inline(always)]
    fn push_joint(
        &mut self,
        posterior: &Posterior,
        phi: &[f64],
        noise: &[f64],
        residual: &[f64],
    ) -> Result<()> {
        let p = self.p;
        let start = posterior.shared_covariance();
        let empty = self.entries.is_empty();
        let state = match &mut self.posterior {
            Some(state) if state.starts_from(start) => state,
            Some(_) if !empty => {
                return Err(Error::config(
                    "window",
                    "every transition of a window must come from the model it started with",
                ));
            }
            slot => slot.insert(WindowPosterior::new(
                Arc::clone(start),
                posterior.feature_dim(),
                p,
            )),
        };
        // A full window: the oldest transition leaves once this one is in, and one pass
        // over the covariance projects both.
        let oldest = self
            .entries
            .front()
            .filter(|_| self.entries.len() >= self.capacity);
        let (g, leaving) = match oldest {
            Some(old) => {
                let [g, g_old] = state.project([phi, &old.phi]);
                (g, Some(g_old))
            }
            None => {
                let [g] = state.project([phi]);
                (g, None)
            }
        };
        let (log_det, quad) = condition_on(state, g, phi, noise, residual, p, true)?;
        self.log_det += log_det;
        self.quad += quad;
        self.entries.push_back(Entry {
            phi: phi.to_vec(),
            noise: noise.to_vec(),
            residual: residual.to_vec(),
            log_det: 0.0,
            quad: 0.0,
        });
        let Some(mut g_old) = leaving else {
            return Ok(());
        };
        let Some(old) = self.entries.pop_front() else {
            return Ok(());
        };
        state.adjust(&mut g_old, &old.phi);
        match condition_on(state, g_old, &old.phi, &old.noise, &old.residual, p, false) {
            Ok((log_det, quad)) if log_det.is_finite() && quad.is_finite() => {
                self.log_det -= log_det;
                self.quad -= quad;
                Ok(())
            }
            _ => self.rebuild(),
        }
    }

    /// [`Self::push`] into an ablated window: the step's own density into the sums.
    #[inline(always)]
    fn push_ablated(
        &mut self,
        posterior: &Posterior,
        phi: &[f64],
        noise: &[f64],
        residual: &[f64],
    ) -> Result<()> {
        let p = self.p;
        let g = posterior.whitened_columns(phi)?;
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
        let entry = Entry {
            phi: Vec::new(),
            noise: Vec::new(),
            residual: Vec::new(),
            log_det: log_det_of(&l, p),
            quad: z.iter().map(|v| v * v).sum(),
        };
        self.log_det += entry.log_det;
        self.quad += entry.quad;
        self.entries.push_back(entry);
        if self.entries.len() > self.capacity {
            if let Some(old) = self.entries.pop_front() {
                self.log_det -= old.log_det;
                self.quad -= old.quad;
            }
        }
        Ok(())
    }

    /// The window's posterior and sums afresh from its transitions.
    #[inline(always)]
    fn rebuild(&mut self) -> Result<()> {
        self.reset_sums();
        let Some(state) = self.posterior.as_mut() else {
            return Ok(());
        };
        let p = self.p;
        for e in &self.entries {
            let [g] = state.project([&e.phi]);
            let (log_det, quad) = condition_on(state, g, &e.phi, &e.noise, &e.residual, p, true)?;
            self.log_det += log_det;
            self.quad += quad;
        }
        Ok(())
    }

    /// Joint log-likelihood of the window in original units (0 for an empty window).
    pub fn log_likelihood(&self) -> Result<f64> {
        let n = self.entries.len();
        if n == 0 {
            return Ok(0.0);
        }
        window_log_density(
            n,
            self.p,
            self.scale,
            self.log_det,
            self.quad,
            self.log_jacobian,
        )
    }
}

/// Conditions the window's posterior `state` on a transition (features `phi`, its up-to-date
/// projection `g`, noise covariance `noise` p x p, residual from the block's mean `residual`):
/// adds it (`add`) or takes it out. Returns the transition's `(log det, quadratic form)` terms
/// of the window's density: those of its one-step predictive given the window before it
/// (adding), or of its density given the rest of the window (taking out). A covariance that
/// does not factor is an error before anything changes.
#[inline(always)]
fn condition_on(
    state: &mut WindowPosterior,
    g: Vec<f64>,
    phi: &[f64],
    noise: &[f64],
    residual: &[f64],
    p: usize,
    add: bool,
) -> Result<(f64, f64)> {
    let (h, mean) = state.view(&g, phi);
    let e: Vec<f64> = residual.iter().zip(&mean).map(|(r, m)| r - m).collect();
    let sign = if add { 1.0 } else { -1.0 };
    // S + H to add; X = S - H to take out.
    let c: Vec<f64> = noise.iter().zip(&h).map(|(s, h)| s + sign * h).collect();
    let l = small_cholesky(&c, p)?;
    let z = forward(&l, &e, p);
    let quad: f64 = z.iter().map(|v| v * v).sum();
    let log_det = if add {
        log_det_of(&l, p)
    } else {
        2.0 * log_det_of(&small_cholesky(noise, p)?, p) - log_det_of(&l, p)
    };
    // M = (S + H)^-1 to add, (H - S)^-1 = -X^-1 to take out.
    let mut m = inverse_of(&l, p);
    if !add {
        m.iter_mut().for_each(|v| *v = -*v);
    }
    state.condition(g, &m, &e);
    Ok((log_det, quad))
}

/// (L L^T)^-1 (p x p row-major) from a p x p row-major lower-triangular L.
fn inverse_of(l: &[f64], p: usize) -> Vec<f64> {
    // Column c of L^-1 by forward substitution, then L^-T L^-1 entry by entry.
    let mut l_inv = vec![0.0; p * p];
    for c in 0..p {
        let mut unit = vec![0.0; p];
        unit[c] = 1.0;
        forward_in_place(l, &mut unit, p);
        for (i, v) in unit.iter().enumerate() {
            l_inv[i * p + c] = *v;
        }
    }
    let mut out = vec![0.0; p * p];
    for i in 0..p {
        for j in 0..p {
            out[i * p + j] = (0..p).map(|k| l_inv[k * p + i] * l_inv[k * p + j]).sum();
        }
    }
    out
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
pub(super) fn forward_in_place(l: &[f64], v: &mut [f64], p: usize) {
    for j in 0..p {
        let known: f64 = (0..j).map(|k| l[j * p + k] * v[k]).sum();
        v[j] = (v[j] - known) / l[j * p + j];
    }
}

/// log det of L L^T for a p x p row-major lower-triangular L.
pub(super) fn log_det_of(l: &[f64], p: usize) -> f64 {
    2.0 * (0..p).map(|j| l[j * p + j].ln()).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    use faer::Par;
    use faer::linalg::triangular_solve::solve_lower_triangular_in_place;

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

    /// A posterior fitted (default prior: zero mean) to `n` random rows of `d` features and
    /// `p` outputs.
    fn fitted(rng: &mut ChaCha8Rng, n: usize, d: usize, p: usize) -> Result<Posterior> {
        let (phi, chol, y) = rows(rng, n, d, p);
        Posterior::fit(
            &Batch::new(d, p, &phi, &chol)?,
            &y,
            None,
            &BlrConfig::default(),
        )
    }

    /// Row `t`'s noise covariance and residual from the posterior mean, out of rows
    /// `(phi, chol, y)` with `(d, p)` features and outputs.
    fn row_terms(
        post: &Posterior,
        (d, p): (usize, usize),
        (phi, chol, y): (&[f64], &[f64], &[f64]),
        t: usize,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        let row = Batch::new(
            d,
            p,
            &phi[t * d..(t + 1) * d],
            &chol[t * p * p..(t + 1) * p * p],
        )?;
        let mean = post.predict_mean(&row)?;
        let mut noise = vec![0.0; p * p];
        row.covariance_row(0, &mut noise);
        Ok((noise, (0..p).map(|j| y[t * p + j] - mean[j]).collect()))
    }

    #[test]
    fn incremental_window_equals_direct_joint_likelihood() -> Result<()> {
        // Features in blocks shorter and longer than the kernels' lanes.
        for (d, p) in [(4, 3), (11, 2)] {
            let w = 5;
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let post = fitted(&mut rng, 30, d, p)?;
            // 1000 rows through windows of 2 and 5: each grows, then slides (each slide takes the
            // oldest row out of the window's posterior) nearly 1000 times.
            let (phi2, chol2, y2) = rows(&mut rng, 1000, d, p);
            let jac = -0.25;
            let push = |scorer: &mut WindowScorer, t: usize| -> Result<()> {
                let (noise, resid) = row_terms(&post, (d, p), (&phi2, &chol2, &y2), t)?;
                scorer.push(&post, &phi2[t * d..(t + 1) * d], &noise, &resid)
            };
            // The direct joint log-likelihood of rows lo..hi.
            let direct = |lo: usize, hi: usize| -> Result<f64> {
                let window =
                    Batch::new(d, p, &phi2[lo * d..hi * d], &chol2[lo * p * p..hi * p * p])?;
                Ok(
                    post.log_likelihood(&window, &y2[lo * p..hi * p], Method::Direct)?
                        + (hi - lo) as f64 * jac,
                )
            };
            // Growing (t < capacity), then sliding.
            for capacity in [2, w] {
                let mut scorer = WindowScorer::new(&post, capacity, jac, 1.0)?;
                for t in 0..1000 {
                    push(&mut scorer, t)?;
                    let lo = (t + 1).saturating_sub(capacity);
                    let (got, want) = (scorer.log_likelihood()?, direct(lo, t + 1)?);
                    assert_eq!(scorer.len(), t + 1 - lo);
                    assert!(
                        (got - want).abs() < 1e-9 * want.abs().max(1.0),
                        "capacity {capacity}, t={t}: {got} vs {want}"
                    );
                }
            }
            let mut scorer = WindowScorer::new(&post, w, jac, 1.0)?;
            for t in 0..40 {
                push(&mut scorer, t)?;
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
        }
        Ok(())
    }

    /// A joint window pushed through at every [`crate::simd::Level`] (and as built) gives
    /// bitwise the same log-likelihoods, growing and sliding, for feature blocks shorter and
    /// longer than the kernel's lanes.
    #[test]
    fn every_level_gives_the_same_window_bits() -> Result<()> {
        use crate::simd::{Kernel, Level, dispatch_at};
        struct Push<'a> {
            scorer: &'a mut WindowScorer,
            post: &'a Posterior,
            row: (&'a [f64], &'a [f64], &'a [f64]),
        }
        impl Kernel for Push<'_> {
            type Output = Result<()>;
            fn run<const WIDE: bool>(self) -> Result<()> {
                let (phi, noise, resid) = self.row;
                self.scorer.push_body(self.post, phi, noise, resid)
            }
        }
        for (d, p) in [(3, 2), (13, 3)] {
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let post = fitted(&mut rng, 40, d, p)?;
            let (phi2, chol2, y2) = rows(&mut rng, 30, d, p);
            let run = |level: Option<Level>| -> Result<Vec<u64>> {
                let mut scorer = WindowScorer::new(&post, 5, -0.1, 1.3)?;
                let mut bits = Vec::new();
                for t in 0..30 {
                    let (noise, resid) = row_terms(&post, (d, p), (&phi2, &chol2, &y2), t)?;
                    let push = Push {
                        scorer: &mut scorer,
                        post: &post,
                        row: (&phi2[t * d..(t + 1) * d], &noise, &resid),
                    };
                    match level {
                        Some(level) => dispatch_at(level, push)?,
                        None => push.run::<false>()?,
                    }
                    bits.push(scorer.log_likelihood()?.to_bits());
                }
                Ok(bits)
            };
            let built = run(None)?;
            for level in Level::ALL {
                assert_eq!(built, run(Some(level))?, "d = {d}: {}", level.name());
            }
        }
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
        let post = fitted(&mut rng, 20, d, p)?;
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
                let (noise, resid) = row_terms(&post, (d, p), (&phi2, &chol2, &y2), t)?;
                scorer.push(&post, &phi2[t * d..(t + 1) * d], &noise, &resid)?;
                let row = Batch::new(
                    d,
                    p,
                    &phi2[t * d..(t + 1) * d],
                    &chol2[t * p * p..(t + 1) * p * p],
                )?;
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
