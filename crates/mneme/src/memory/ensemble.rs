//! The window likelihood of an ensemble block (`memory.ensemble` = N > 1, the `ensemble_memory`
//! baseline): the moment-matched Gaussian of the members over the window's W transitions, at
//! the same cost per step whatever W is.
//!
//! Member k is one hypothesis for the whole window (as in trajectory sampling), so with
//! m_t the members' average mean at step t, A_t their average aleatoric covariance and
//! g_kt = m_kt - m_t member k's deviation, the window's joint Gaussian has mean (m_t)_t and
//! covariance blockdiag(A_t) + 1/N sum_k g_k g_k^T (g_k stacked over the steps): rank N beyond
//! the block diagonal. Like the method's joint window ([`WindowScorer`](super::WindowScorer),
//! whose shared coordinates are the last layer's d p weights) it is the evidence of a linear
//! model in N shared coordinates u ~ N(0, I_N), y_t = m_t + G_t^T u + e_t with column k of
//! G_t^T being g_kt / sqrt(N), e_t ~ N(0, A_t); with N small, it is kept in information form
//! ([`Information`], an N x N factor): Woodbury and the determinant lemma give the log-density
//! from its running sums, and a transition entering or leaving the window is a rank-p update or
//! downdate.

use std::collections::VecDeque;

use faer::linalg::cholesky::llt::update::rank_r_update_clobber;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Col, Mat, Par};

use super::window::{forward, forward_in_place, log_det_of, small_cholesky, window_log_density};
use crate::model::{EnsembleMoments, Workspace, WorldModel};
use crate::{Error, Result};

/// One transition in an ensemble window.
#[derive(Clone, Debug)]
struct Entry {
    /// W_t = G_t L_t^-T (N x p), to take it out of the sums when it leaves.
    w: Mat<f64>,
    /// z_t = L_t^-1 r_t.
    z: Vec<f64>,
    /// log |A_t|.
    log_det: f64,
    /// |z_t|^2.
    quad: f64,
}

/// Sliding-window log-likelihood of an ensemble block: the members' moment-matched Gaussian
/// over the last W transitions, original units.
///
/// ```
/// use mneme::memory::EnsembleWindow;
/// // Two members that predict means 1 and -1 (so the ensemble mean 0), aleatoric variance 1.
/// let mut w = EnsembleWindow::new(2, 1, 10)?;
/// w.push(&[0.0], &[1.0], &[1.0, -1.0], &[0.5])?;
/// // One step: N(0.5; 0, 1 + 1).
/// let want = -0.5 * ((2.0 * std::f64::consts::PI * 2.0).ln() + 0.25 / 2.0);
/// assert!((w.log_likelihood()? - want).abs() < 1e-12);
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct EnsembleWindow {
    capacity: usize,
    members: usize,
    p: usize,
    entries: VecDeque<Entry>,
    /// Lambda and b over the N members.
    info: Information,
    /// sum_t of the entries' `log_det` and `quad`.
    log_det: f64,
    quad: f64,
}

impl EnsembleWindow {
    /// A window of up to `capacity` (>= 1) transitions of an ensemble of `members` (>= 1)
    /// models with `output_dim` (>= 1) outputs.
    pub fn new(members: usize, output_dim: usize, capacity: usize) -> Result<Self> {
        if capacity == 0 {
            return Err(Error::config("memory.window", "must be at least 1"));
        }
        if members == 0 || output_dim == 0 {
            return Err(Error::config(
                "ensemble window",
                format!("needs members and outputs, got {members} and {output_dim}"),
            ));
        }
        Ok(Self {
            capacity,
            members,
            p: output_dim,
            entries: VecDeque::with_capacity(capacity.min(1 << 12)),
            info: Information::new(members),
            log_det: 0.0,
            quad: 0.0,
        })
    }

    /// Adds the transition `(x, y)` (model input, state displacement; original units) under
    /// `members`, the ensemble this window was made for; `ws` is the networks' scratch.
    pub fn push_transition(
        &mut self,
        members: &[&WorldModel],
        x: &[f64],
        y: &[f64],
        ws: &mut Workspace,
    ) -> Result<()> {
        let m = EnsembleMoments::new(members, x, ws)?;
        if m.rows != 1 {
            return Err(Error::dims("ensemble window input (one row)", 1, m.rows));
        }
        self.push(&m.mean, &m.aleatoric, &m.deviations, y)
    }

    /// Adds a transition from the ensemble's moments there: the average mean (p), the average
    /// aleatoric covariance (p x p), each member's mean minus the average (N x p) and the
    /// observed displacement `y` (p), original units; drops the oldest beyond capacity. Fails,
    /// leaving the window as it was, on a value that is not finite or an average aleatoric
    /// covariance that is not positive definite.
    pub fn push(
        &mut self,
        mean: &[f64],
        aleatoric: &[f64],
        deviations: &[f64],
        y: &[f64],
    ) -> Result<()> {
        let (p, n) = (self.p, self.members);
        crate::error::check_len("ensemble window mean", p, mean.len())?;
        crate::error::check_len("ensemble window target", p, y.len())?;
        crate::error::check_len("ensemble window covariance", p * p, aleatoric.len())?;
        crate::error::check_len("ensemble window deviations", n * p, deviations.len())?;
        crate::error::check_finite("ensemble window mean", mean)?;
        crate::error::check_finite("ensemble window target", y)?;
        crate::error::check_finite("ensemble window covariance", aleatoric)?;
        crate::error::check_finite("ensemble window deviations", deviations)?;
        let l = small_cholesky(aleatoric, p)?;
        let r: Vec<f64> = y.iter().zip(mean).map(|(a, b)| a - b).collect();
        let z = forward(&l, &r, p);
        // G_t (N x p), column j at g[j N..]: member k's deviation in output j over sqrt(N).
        let root = (n as f64).sqrt();
        let g: Vec<f64> = (0..n * p)
            .map(|t| deviations[(t % n) * p + t / n] / root)
            .collect();
        let entry = Entry {
            w: columns(&g, &l, p),
            log_det: log_det_of(&l, p),
            quad: z.iter().map(|v| v * v).sum(),
            z,
        };
        if let Err(e) = self.info.add(entry.w.clone(), &entry.z) {
            // The update may have clobbered the factor: restore the window as it was.
            self.rebuild()?;
            return Err(e);
        }
        self.log_det += entry.log_det;
        self.quad += entry.quad;
        self.entries.push_back(entry);
        if self.entries.len() > self.capacity {
            if let Some(old) = self.entries.pop_front() {
                self.log_det -= old.log_det;
                self.quad -= old.quad;
                if self.info.remove(old.w, &old.z).is_err() {
                    self.rebuild()?;
                }
            }
        }
        Ok(())
    }

    /// Lambda and b afresh from the window's transitions (after a lost downdate).
    fn rebuild(&mut self) -> Result<()> {
        self.info.reset();
        for e in &self.entries {
            self.info.add(e.w.clone(), &e.z)?;
        }
        Ok(())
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
        self.info.reset();
        self.log_det = 0.0;
        self.quad = 0.0;
    }

    /// Joint log-likelihood of the window under the moment-matched Gaussian, original units
    /// (0 for an empty window).
    pub fn log_likelihood(&self) -> Result<f64> {
        let n = self.entries.len();
        if n == 0 {
            return Ok(0.0);
        }
        let (shared_quad, shared_log_det) = self.info.terms();
        window_log_density(
            n,
            self.p,
            1.0,
            self.log_det + shared_log_det,
            self.quad - shared_quad,
            0.0,
        )
    }
}

/// The running sums of a window's information form over k latent coordinates u ~ N(0, I_k)
/// that every transition of the window shares (y_t = mean_t + G_t^T u + e_t, e_t ~ N(0, S_t)):
/// the lower Cholesky factor of Lambda = I + sum_t W_t W_t^T and b = sum_t W_t z_t, with
/// W_t = G_t L_t^-T (k x p) and z_t = L_t^-1 r_t for S_t = L_t L_t^T. The coordinates are the
/// ensemble's N members.
#[derive(Clone, Debug)]
struct Information {
    factor: Mat<f64>,
    b: Vec<f64>,
}

impl Information {
    /// Sums over no transition: Lambda = I_k, b = 0.
    fn new(k: usize) -> Self {
        Self {
            factor: Mat::identity(k, k),
            b: vec![0.0; k],
        }
    }

    /// Back to no transition.
    fn reset(&mut self) {
        let k = self.b.len();
        self.factor = Mat::identity(k, k);
        self.b.fill(0.0);
    }

    /// A transition's W_t and z_t into Lambda and b (b first: the update consumes W). On an
    /// error the factor may be clobbered: rebuild.
    #[inline(always)]
    fn add(&mut self, w: Mat<f64>, z: &[f64]) -> Result<()> {
        for (bi, wz) in self.b.iter_mut().zip(times(&w, z)) {
            *bi += wz;
        }
        self.update(w, 1.0)
    }

    /// A transition's W_t and z_t out of Lambda and b. An error (a downdate lost to rounding)
    /// leaves the factor clobbered: rebuild.
    #[inline(always)]
    fn remove(&mut self, w: Mat<f64>, z: &[f64]) -> Result<()> {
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
    fn terms(&self) -> (f64, f64) {
        let k = self.b.len();
        let mut y = Mat::from_fn(k, 1, |i, _| self.b[i]);
        solve_lower_triangular_in_place(self.factor.as_ref(), y.as_mut(), Par::Seq);
        (
            (0..k).map(|i| y[(i, 0)] * y[(i, 0)]).sum::<f64>(),
            2.0 * (0..k).map(|i| self.factor[(i, i)].ln()).sum::<f64>(),
        )
    }
}

/// W_t = G_t L_t^-T (k x p) from G_t (`g`, k x p with column j at `g[j k..]`) and the p x p
/// lower factor L_t.
#[inline(always)]
fn columns(g: &[f64], l: &[f64], p: usize) -> Mat<f64> {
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

/// W z for W (k x p) and z (p).
#[inline(always)]
fn times<'a>(w: &'a Mat<f64>, z: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
    (0..w.nrows()).map(move |k| (0..w.ncols()).map(|j| w[(k, j)] * z[j]).sum())
}

#[cfg(test)]
mod tests {
    use faer::Side;
    use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    use super::*;

    /// One step's moments: mean, a random positive-definite average covariance, deviations of
    /// N members summing to zero, and a target.
    type Step = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

    fn step(rng: &mut ChaCha8Rng, n: usize, p: usize) -> Step {
        let mean: Vec<f64> = (0..p).map(|_| rng.sample(StandardNormal)).collect();
        let mut l = vec![0.0; p * p];
        for j in 0..p {
            for m in 0..j {
                l[j * p + m] = 0.3 * rng.sample::<f64, _>(StandardNormal);
            }
            l[j * p + j] = rng.random_range(0.3..1.5);
        }
        let cov: Vec<f64> = (0..p * p)
            .map(|t| {
                (0..p)
                    .map(|k| l[(t / p) * p + k] * l[(t % p) * p + k])
                    .sum()
            })
            .collect();
        let mut dev: Vec<f64> = (0..n * p).map(|_| rng.sample(StandardNormal)).collect();
        for j in 0..p {
            let avg = (0..n).map(|k| dev[k * p + j]).sum::<f64>() / n as f64;
            for k in 0..n {
                dev[k * p + j] -= avg;
            }
        }
        let y = (0..p)
            .map(|_| 2.0 * rng.sample::<f64, _>(StandardNormal))
            .collect();
        (mean, cov, dev, y)
    }

    /// The dense log-density of steps `window` under the joint Gaussian built directly: mean
    /// the stacked means, covariance blockdiag(A_t) + 1/N sum_k g_k g_k^T (W p x W p).
    fn dense(window: &[Step], n: usize, p: usize) -> f64 {
        let w = window.len();
        let dim = w * p;
        let mut c = Mat::<f64>::zeros(dim, dim);
        let mut r = Mat::<f64>::zeros(dim, 1);
        for (t, (mean, cov, _, y)) in window.iter().enumerate() {
            for j in 0..p {
                r[(t * p + j, 0)] = y[j] - mean[j];
                for m in 0..p {
                    c[(t * p + j, t * p + m)] += cov[j * p + m];
                }
            }
        }
        for k in 0..n {
            let g: Vec<f64> = window
                .iter()
                .flat_map(|(_, _, dev, _)| dev[k * p..(k + 1) * p].to_vec())
                .collect();
            for a in 0..dim {
                for b in 0..dim {
                    c[(a, b)] += g[a] * g[b] / n as f64;
                }
            }
        }
        let llt = c.llt(Side::Lower).expect("positive definite");
        solve_lower_triangular_in_place(llt.L(), r.as_mut(), faer::Par::Seq);
        let log_det: f64 = (0..dim).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
        let quad: f64 = (0..dim).map(|i| r[(i, 0)].powi(2)).sum();
        -0.5 * (dim as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad)
    }

    /// The running sums give the dense joint Gaussian's log-density while the window grows
    /// and while it slides (40 downdates), and again after a clear; a step whose covariance is
    /// not positive definite is refused and leaves the window as it was.
    #[test]
    fn ensemble_window_equals_the_dense_joint_gaussian() -> Result<()> {
        let (n, p, cap) = (5, 3, 6);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let steps: Vec<Step> = (0..46).map(|_| step(&mut rng, n, p)).collect();
        let mut w = EnsembleWindow::new(n, p, cap)?;
        let close = |got: f64, want: f64| (got - want).abs() < 1e-9 * want.abs().max(1.0);
        for (t, (mean, cov, dev, y)) in steps.iter().enumerate() {
            w.push(mean, cov, dev, y)?;
            let lo = (t + 1).saturating_sub(cap);
            assert_eq!(w.len(), t + 1 - lo);
            let (got, want) = (w.log_likelihood()?, dense(&steps[lo..=t], n, p));
            assert!(close(got, want), "t={t}: {got} vs {want}");
        }
        // The members' spread matters: without it the density differs.
        let no_spread: Vec<Step> = steps[40..]
            .iter()
            .map(|(m, c, d, y)| (m.clone(), c.clone(), vec![0.0; d.len()], y.clone()))
            .collect();
        assert!(!close(w.log_likelihood()?, dense(&no_spread, n, p)));
        w.clear();
        assert_eq!((w.len(), w.log_likelihood()?), (0, 0.0));
        for (mean, cov, dev, y) in &steps[..3] {
            w.push(mean, cov, dev, y)?;
        }
        assert!(close(w.log_likelihood()?, dense(&steps[..3], n, p)));
        let before = (w.len(), w.log_likelihood()?);
        let (mean, _, dev, y) = &steps[3];
        let bad: Vec<f64> = (0..p * p)
            .map(|t| if t == 0 { -1.0 } else { 0.0 })
            .collect();
        assert!(w.push(mean, &bad, dev, y).is_err());
        let nan = vec![f64::NAN; p];
        assert!(w.push(&nan, &steps[3].1, dev, y).is_err());
        assert_eq!((w.len(), w.log_likelihood()?), before);
        assert!(EnsembleWindow::new(n, p, 0).is_err());
        Ok(())
    }
}
