//! The evidence log p(Y | alpha) for every prior precision alpha from one eigendecomposition.
//!
//! With prior beta ~ N(beta0, alpha^-1 I (x) V0) and data term A = Phi_I^T S^-1 Phi_I,
//! b = Phi_I^T S^-1 r (r = y - Phi_I beta0), the determinant lemma and Woodbury give
//!   -2 log p(Y) = np log 2pi - sum_i log|P_i| + r^T S^-1 r - dp log alpha
//!                 + sum_i log(lambda_i + alpha) - sum_i c_i^2 / (lambda_i + alpha),
//! where lambda are the eigenvalues of W^T A W (W = I (x) L0, V0 = L0 L0^T) and c = Q^T W^T b.

use faer::{Mat, MatRef, Side};

use crate::{Error, Result};

/// The evidence as a function of alpha.
#[derive(Clone, Debug)]
pub(crate) struct EvidenceCurve {
    lambda: Vec<f64>,
    c2: Vec<f64>,
    /// np log 2pi - sum log|P_i| + r^T S^-1 r: the part that does not depend on alpha.
    constant: f64,
    /// Eigenvalues at or below this relative level count as rank deficiency.
    pub rank: usize,
}

impl EvidenceCurve {
    /// Whitens the data term by the prior's output covariance factor and diagonalises it.
    pub fn new(
        a: &Mat<f64>,
        b: &[f64],
        l0: MatRef<'_, f64>,
        d: usize,
        constant: f64,
    ) -> Result<Self> {
        let p = l0.nrows();
        let dp = d * p;
        let w = Mat::from_fn(dp, dp, |r, c| {
            if r / p == c / p {
                l0[(r % p, c % p)]
            } else {
                0.0
            }
        });
        let whitened = w.transpose() * a * &w;
        let eig =
            whitened
                .self_adjoint_eigen(Side::Lower)
                .map_err(|e| Error::NotPositiveDefinite {
                    what: format!("evidence eigendecomposition failed: {e:?}"),
                })?;
        let lambda_max = (0..dp).map(|i| eig.S()[i]).fold(0.0, f64::max);
        let floor = 1e-10 * lambda_max.max(f64::MIN_POSITIVE);
        let lambda: Vec<f64> = (0..dp).map(|i| eig.S()[i].max(0.0)).collect();
        let rank = lambda.iter().filter(|&&l| l > floor).count();
        let wb = w.transpose() * Mat::from_fn(dp, 1, |i, _| b[i]);
        let c = eig.U().transpose() * &wb;
        let c2 = (0..dp).map(|i| c[(i, 0)] * c[(i, 0)]).collect();
        Ok(Self {
            lambda,
            c2,
            constant,
            rank,
        })
    }

    /// log p(Y | alpha).
    pub fn log_evidence(&self, alpha: f64) -> f64 {
        let dp = self.lambda.len() as f64;
        let mut s = self.constant - dp * alpha.ln();
        for (l, c2) in self.lambda.iter().zip(&self.c2) {
            s += (l + alpha).ln() - c2 / (l + alpha);
        }
        -0.5 * s
    }

    /// The alpha in `[lo, hi]` that maximises the evidence: a log-spaced grid, then golden-section
    /// refinement around the best grid point.
    pub fn maximise(&self, lo: f64, hi: f64) -> f64 {
        let (tl, th) = (lo.ln(), hi.ln());
        let steps = 60;
        let at = |k: usize| tl + (th - tl) * k as f64 / steps as f64;
        let f = |t: f64| self.log_evidence(t.exp());
        let best = (0..=steps)
            .max_by(|&i, &j| f(at(i)).total_cmp(&f(at(j))))
            .unwrap_or(0);
        let (mut a, mut b) = (at(best.saturating_sub(1)), at((best + 1).min(steps)));
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..60 {
            if f1 > f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - g * (b - a);
                f1 = f(x1);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + g * (b - a);
                f2 = f(x2);
            }
        }
        (0.5 * (a + b)).exp()
    }
}
