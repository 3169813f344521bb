//! Posterior weight samples for trajectory sampling: beta^(k) = mu + R^-T z_k.

use faer::Mat;
use rand::Rng;
use rand_distr::StandardNormal;

use super::Posterior;
use super::linalg::solve_lower_transpose;

impl Posterior {
    /// Draws `k` weight vectors from the posterior (k x d p, row-major; each row is vec(B^T)).
    /// Lambda = R R^T, so R^-T z has covariance Lambda^-1.
    pub fn sample_weights(&self, k: usize, rng: &mut impl Rng) -> Vec<f64> {
        let dp = self.d * self.p;
        let mut z = Mat::from_fn(dp, k, |_, _| 0.0);
        for c in 0..k {
            for r in 0..dp {
                z[(r, c)] = rng.sample(StandardNormal);
            }
        }
        solve_lower_transpose(self.factor.l.as_ref(), &mut z);
        let mut out = vec![0.0; k * dp];
        for c in 0..k {
            for r in 0..dp {
                out[c * dp + r] = self.mean[r] + z[(r, c)];
            }
        }
        out
    }
}
