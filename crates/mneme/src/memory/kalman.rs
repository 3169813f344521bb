//! The posterior of a block's last-layer weights given the transitions of a window, in
//! covariance form: a Kalman filter over the d p weights beta, started at the block's posterior
//! N(mu, Sigma_0) and conditioned on each transition as it enters the window (or, with the sign
//! of its noise covariance turned, as it leaves).
//!
//! A transition with features phi enters through A = phi (x) I_p (d p x p), so that its
//! displacement is y = A^T beta + e, e ~ N(0, S). With G = Sigma A and H = A^T G: its
//! predictive is N(A^T mu_W, S + H), and conditioning is Sigma <- Sigma - G M G^T,
//! mu_W <- mu_W + G M e for M = (S + H)^-1 and e = y - A^T mu_W (M = (H - S)^-1 to take it
//! out). G costs one pass over Sigma's lower triangle (with the weights ordered output-major,
//! column j of A is phi in one contiguous block of rows), and each transition's rank-p
//! correction is folded into Sigma during the next transition's pass: one read and one write
//! of d p (d p + 1) / 2 numbers per step, O((d p)^2 p) multiply-adds, whatever the window's
//! length; a sliding window projects the entering and the leaving transition in the same
//! pass. The information form it replaces (a rank-p update of a Cholesky factor of the
//! whitened precision, the leaving transition's columns recomputed by a triangular solve,
//! another solve for the quadratic term) read the d p x d p factor about five times per step
//! (docs/EXPERIMENTS.md, "The window in covariance form").

use std::sync::Arc;

/// A window's posterior over the last layer, as its offset from the block's mean and its
/// covariance. Inside, the weights are ordered output-major (index j d + k for output j and
/// feature k, so that A's column j is phi in rows j d..(j + 1) d) and the covariance keeps only
/// its lower triangle. Every level of [`crate::simd`] gives the same bits (multiply-adds are
/// fused explicitly, sums run in a fixed order).
#[derive(Clone, Debug)]
pub(super) struct WindowPosterior {
    d: usize,
    p: usize,
    /// The block posterior's covariance Sigma_0 (d p x d p, the posterior's order k p + j),
    /// where an empty window starts.
    start: Arc<[f64]>,
    /// The lower triangle of the covariance before the pending corrections, by columns
    /// (column c holds rows c..d p).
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
    /// (d p x d p for `d` features and `p` outputs, in the posterior's order k p + j).
    pub(super) fn new(start: Arc<[f64]>, d: usize, p: usize) -> Self {
        let dp = d * p;
        let mut posterior = Self {
            d,
            p,
            sigma: vec![0.0; dp * (dp + 1) / 2],
            start,
            pending_v: Vec::new(),
            pending_g: Vec::new(),
            offset: vec![0.0; dp],
        };
        posterior.reset();
        posterior
    }

    /// Back to the empty window.
    pub(super) fn reset(&mut self) {
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        // Output-major index u = j d + k is the posterior's k p + j.
        let outer = |u: usize| (u % d) * p + u / d;
        let mut at = 0;
        for c in 0..dp {
            let column = outer(c);
            for i in c..dp {
                self.sigma[at] = self.start[outer(i) * dp + column];
                at += 1;
            }
        }
        self.pending_v.clear();
        self.pending_g.clear();
        self.offset.fill(0.0);
    }

    /// Whether this posterior started from the covariance `start` (the same allocation).
    pub(super) fn starts_from(&self, start: &Arc<[f64]>) -> bool {
        Arc::ptr_eq(&self.start, start)
    }

    /// G = Sigma A for the transitions with features `phis` (each d): p columns of d p per
    /// transition (column j at `g[j * d p..]`, rows in the inner order). Folds the pending
    /// corrections into the stored covariance in the same pass (one read and one write of its
    /// lower triangle, however many transitions).
    #[inline(always)]
    pub(super) fn project<const R: usize>(&mut self, phis: [&[f64]; R]) -> [Vec<f64>; R] {
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        let mut gs: [Vec<f64>; R] = std::array::from_fn(|_| vec![0.0; dp * p]);
        let (v, old) = (self.pending_v.as_slice(), self.pending_g.as_slice());
        let mut coef = vec![0.0; old.len() / dp];
        let mut at = 0;
        for c in 0..dp {
            let column = &mut self.sigma[at..at + dp - c];
            at += dp - c;
            for (m, a) in coef.iter_mut().enumerate() {
                *a = -old[m * dp + c];
            }
            fold_column(column, c, dp, &coef, v);
            let (jc, kc) = (c / d, c % d);
            for (g, phi) in gs.iter_mut().zip(&phis) {
                // Rows i >= c of column c: G[i, j_c] += Sigma[i, c] phi_(k_c) ...
                let f = phi[kc];
                for (o, &x) in g[jc * dp + c..(jc + 1) * dp].iter_mut().zip(column.iter()) {
                    *o = f.mul_add(x, *o);
                }
                // ... and, Sigma being symmetric, G[c, j] += sum over rows i > c of block j
                // of Sigma[i, c] phi_(i - j d).
                for j in jc..p {
                    let lo = (c + 1).max(j * d);
                    let rows = &column[lo - c..(j + 1) * d - c];
                    g[j * dp + c] += dot(rows, &phi[lo - j * d..]);
                }
            }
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
                // (G_q^T A)_j = sum_k phi_k G_q[j d + k].
                let t = dot(&gq[j * d..(j + 1) * d], phi);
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
            for m in 0..p {
                h[j * p + m] = dot(&g[m * dp + j * d..m * dp + (j + 1) * d], phi);
            }
            mean[j] = dot(&self.offset[j * d..(j + 1) * d], phi);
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

/// Elements handled together (two AVX2 registers, one AVX-512 register).
const LANES: usize = 8;

/// Rows c..d p of covariance column c (`column`) with the pending corrections folded in: row
/// i loses sum_m V_m[i] G_m[c] (`coef[m]` = -G_m[c], V_m at `v[m * d p..]`). Every element
/// gets the same operations in the same order whether it falls in a block of [`LANES`] or in
/// the tail.
#[inline(always)]
fn fold_column(column: &mut [f64], c: usize, dp: usize, coef: &[f64], v: &[f64]) {
    if coef.is_empty() {
        return;
    }
    let n = column.len();
    let blocked = n - n % LANES;
    let mut acc = [0.0; LANES];
    for i0 in (0..blocked).step_by(LANES) {
        acc.copy_from_slice(&column[i0..i0 + LANES]);
        for (m, &a) in coef.iter().enumerate() {
            let vm = &v[m * dp + c + i0..m * dp + c + i0 + LANES];
            for (x, &y) in acc.iter_mut().zip(vm) {
                *x = a.mul_add(y, *x);
            }
        }
        column[i0..i0 + LANES].copy_from_slice(&acc);
    }
    for (i, x) in column.iter_mut().enumerate().skip(blocked) {
        for (m, &a) in coef.iter().enumerate() {
            *x = a.mul_add(v[m * dp + c + i], *x);
        }
    }
}

/// sum_i a_i b_i over the shorter of the two, in [`LANES`] partial sums then the tail: the same
/// order at every level.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let blocked = n - n % LANES;
    let mut acc = [0.0; LANES];
    for i0 in (0..blocked).step_by(LANES) {
        for ((s, &x), &y) in acc
            .iter_mut()
            .zip(&a[i0..i0 + LANES])
            .zip(&b[i0..i0 + LANES])
        {
            *s = x.mul_add(y, *s);
        }
    }
    let mut sum = acc.iter().sum::<f64>();
    for i in blocked..n {
        sum = a[i].mul_add(b[i], sum);
    }
    sum
}
