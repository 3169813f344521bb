//! The posterior of a block's last-layer weights given the transitions of a window, in
//! covariance form: a Kalman filter over the d p weights beta, started at the block's posterior
//! N(mu, Sigma_0) and conditioned on each transition as it enters the window (or, with the sign
//! of its noise covariance turned, as it leaves).
//!
//! A transition with features phi enters through A = phi (x) I_p (d p x p), so that its
//! displacement is y = A^T beta + e, e ~ N(0, S). With G = Sigma A and H = A^T G:
//! its predictive is N(A^T mu_W, S + H), and conditioning is Sigma <- Sigma - G M G^T,
//! mu_W <- mu_W + G M e for M = (S + H)^-1 and e = y - A^T mu_W (M = (H - S)^-1 to take it
//! out). G costs one pass over Sigma (A is phi times the identity, so column j of G sums the
//! d columns k p + j of Sigma), and the rank-p correction of one transition is folded into
//! Sigma during the next one's pass: one read and one write of the d p x d p matrix per
//! transition, O((d p)^2 p) multiply-adds, whatever the window's length. The information form
//! (a rank-p update of a Cholesky factor, then a triangular solve for the window's quadratic
//! term) reads the factor three times: measured 2-3x slower here (docs/EXPERIMENTS.md, "The
//! window in covariance form").

use std::sync::Arc;

/// A window's posterior over the last layer, as its offset from the block's mean and its
/// covariance. Every level of [`crate::simd`] gives the same bits (multiply-adds are fused
/// explicitly, sums run in a fixed order).
#[derive(Clone, Debug)]
pub(super) struct WindowPosterior {
    d: usize,
    p: usize,
    /// The block posterior's covariance Sigma_0 (d p x d p), where an empty window starts.
    start: Arc<[f64]>,
    /// The covariance before the pending corrections: d p x d p, column-major (symmetric up
    /// to rounding).
    sigma: Vec<f64>,
    /// The columns of V = G M and of G (d p each, side by side) of the conditionings not yet
    /// folded into `sigma`: the covariance is `sigma - V G^T`.
    pending_v: Vec<f64>,
    pending_g: Vec<f64>,
    /// The posterior mean minus the block's (d p).
    offset: Vec<f64>,
}

impl WindowPosterior {
    /// The posterior of an empty window: the block's, whose covariance is `start`
    /// (d p x d p for `d` features and `p` outputs).
    pub(super) fn new(start: Arc<[f64]>, d: usize, p: usize) -> Self {
        Self {
            d,
            p,
            sigma: start.to_vec(),
            start,
            pending_v: Vec::new(),
            pending_g: Vec::new(),
            offset: vec![0.0; d * p],
        }
    }

    /// Back to the empty window.
    pub(super) fn reset(&mut self) {
        self.sigma.copy_from_slice(&self.start);
        self.pending_v.clear();
        self.pending_g.clear();
        self.offset.fill(0.0);
    }

    /// Whether this posterior started from the covariance `start` (the same allocation).
    pub(super) fn starts_from(&self, start: &Arc<[f64]>) -> bool {
        Arc::ptr_eq(&self.start, start)
    }

    /// G = Sigma A for the transitions with features `phis` (each d): p columns of d p per
    /// transition (column j at `g[j * d p..]`). Folds the pending corrections into the stored
    /// covariance in the same pass (one read and one write of it, however many transitions).
    #[inline(always)]
    pub(super) fn project<const R: usize>(&mut self, phis: [&[f64]; R]) -> [Vec<f64>; R] {
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        let mut gs: [Vec<f64>; R] = std::array::from_fn(|_| vec![0.0; dp * p]);
        let pending = (self.pending_v.as_slice(), self.pending_g.as_slice());
        let blocked = dp - dp % COLUMNS;
        for c0 in (0..blocked).step_by(COLUMNS) {
            fold_columns::<COLUMNS, R>(&mut self.sigma, c0, dp, p, phis, pending, &mut gs);
        }
        for c0 in blocked..dp {
            fold_columns::<1, R>(&mut self.sigma, c0, dp, p, phis, pending, &mut gs);
        }
        self.pending_v.clear();
        self.pending_g.clear();
        gs
    }

    /// Brings `g`, projected for the transition with features `phi` before the pending
    /// conditionings, up to date: g - V (G^T A).
    #[inline(always)]
    pub(super) fn adjust(&self, g: &mut [f64], phi: &[f64]) {
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        for (v, gq) in self
            .pending_v
            .chunks_exact(dp)
            .zip(self.pending_g.chunks_exact(dp))
        {
            for j in 0..p {
                // (G_q^T A)_j = sum_k phi_k G_q[k p + j].
                let t = phi
                    .iter()
                    .enumerate()
                    .take(d)
                    .fold(0.0, |acc, (k, &f)| f.mul_add(gq[k * p + j], acc));
                for (o, &vq) in g[j * dp..(j + 1) * dp].iter_mut().zip(v) {
                    *o = (-t).mul_add(vq, *o);
                }
            }
        }
    }

    /// H = A^T G (p x p row-major: the transition's epistemic covariance) and A^T (mu_W - mu)
    /// (p: the window's correction of the block's predicted mean) for the transition with
    /// features `phi` and projection `g` ([`Self::project`], up to date).
    #[inline(always)]
    pub(super) fn view(&self, g: &[f64], phi: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        let mut h = vec![0.0; p * p];
        let mut mean = vec![0.0; p];
        for j in 0..p {
            for (k, &f) in phi.iter().enumerate().take(d) {
                for m in 0..p {
                    h[j * p + m] = f.mul_add(g[m * dp + k * p + j], h[j * p + m]);
                }
                mean[j] = f.mul_add(self.offset[k * p + j], mean[j]);
            }
        }
        (h, mean)
    }

    /// Conditions on the transition whose up-to-date projection is `g`, with `m` = M (p x p
    /// row-major: (S + H)^-1 to add the transition, (H - S)^-1 to take it out) and `e` its
    /// residual from the window's mean: the covariance loses G M G^T (folded in by the next
    /// projection), the mean gains G M e.
    #[inline(always)]
    pub(super) fn condition(&mut self, g: Vec<f64>, m: &[f64], e: &[f64]) {
        let (dp, p) = (self.d * self.p, self.p);
        let mut v = vec![0.0; dp * p];
        for c in 0..p {
            let out = &mut v[c * dp..(c + 1) * dp];
            for l in 0..p {
                let w = m[l * p + c];
                for (o, &gl) in out.iter_mut().zip(&g[l * dp..(l + 1) * dp]) {
                    *o = w.mul_add(gl, *o);
                }
            }
        }
        for (c, &ec) in e.iter().enumerate().take(p) {
            for (o, &vc) in self.offset.iter_mut().zip(&v[c * dp..(c + 1) * dp]) {
                *o = ec.mul_add(vc, *o);
            }
        }
        self.pending_v.extend(v);
        self.pending_g.extend(g);
    }
}

/// Columns of the covariance folded together: they share the loads of the pending
/// corrections' columns.
const COLUMNS: usize = 4;

/// Elements of a column handled together (two AVX2 registers, one AVX-512 register).
const LANES: usize = 8;

/// Columns `c0..c0 + C` of the covariance (column c = k p + j): the pending corrections
/// folded in (column c loses sum_m V_m G_m[c]), then added, times phi_k of each of the `R`
/// transitions, to column j of its projection. Every element gets the same operations in the
/// same order whether it falls in a block of [`LANES`] or in the tail, and each projection's
/// columns take the covariance's columns in increasing c.
#[inline(always)]
fn fold_columns<const C: usize, const R: usize>(
    sigma: &mut [f64],
    c0: usize,
    dp: usize,
    p: usize,
    phis: [&[f64]; R],
    (v, old): (&[f64], &[f64]),
    gs: &mut [Vec<f64>; R],
) {
    let cols = &mut sigma[c0 * dp..(c0 + C) * dp];
    let blocked = dp - dp % LANES;
    // The corrections' coefficients -G_m[c] of these columns, per correction column m.
    let coef: Vec<[f64; C]> = (0..old.len() / dp)
        .map(|m| {
            let mut a = [0.0; C];
            for (q, aq) in a.iter_mut().enumerate() {
                *aq = -old[m * dp + c0 + q];
            }
            a
        })
        .collect();
    // Column c0 + q adds phi_k times itself to column j of each projection (c0 + q = k p + j).
    let mut f = [[0.0; C]; R];
    let mut j = [0; C];
    for q in 0..C {
        for (fr, phi) in f.iter_mut().zip(&phis) {
            fr[q] = phi[(c0 + q) / p];
        }
        j[q] = (c0 + q) % p;
    }
    let mut acc = [[0.0; LANES]; C];
    let mut vm = [0.0; LANES];
    for i0 in (0..blocked).step_by(LANES) {
        for (q, row) in acc.iter_mut().enumerate() {
            row.copy_from_slice(&cols[q * dp + i0..q * dp + i0 + LANES]);
        }
        for (m, a) in coef.iter().enumerate() {
            vm.copy_from_slice(&v[m * dp + i0..m * dp + i0 + LANES]);
            for (row, &aq) in acc.iter_mut().zip(a) {
                for (x, &y) in row.iter_mut().zip(&vm) {
                    *x = aq.mul_add(y, *x);
                }
            }
        }
        for (q, row) in acc.iter().enumerate() {
            cols[q * dp + i0..q * dp + i0 + LANES].copy_from_slice(row);
            for (g, fr) in gs.iter_mut().zip(&f) {
                let out = &mut g[j[q] * dp + i0..j[q] * dp + i0 + LANES];
                for (o, &x) in out.iter_mut().zip(row) {
                    *o = fr[q].mul_add(x, *o);
                }
            }
        }
    }
    for q in 0..C {
        for i in blocked..dp {
            let mut x = cols[q * dp + i];
            for (m, a) in coef.iter().enumerate() {
                x = a[q].mul_add(v[m * dp + i], x);
            }
            cols[q * dp + i] = x;
            for (g, fr) in gs.iter_mut().zip(&f) {
                g[j[q] * dp + i] = fr[q].mul_add(x, g[j[q] * dp + i]);
            }
        }
    }
}
