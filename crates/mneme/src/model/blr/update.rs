//! Exact online conditioning of a fitted posterior on further rows (DESIGN.md §3 in information
//! form): each row adds `(phi phi^T) (x) P` to the precision, a rank-p update of its Cholesky
//! factor (`P = C C^T`, so the term is `sum_c (phi (x) c_c)(phi (x) c_c)^T`), and
//! `phi (x) P (y - B0^T phi)` to the information vector. O((d p)^2 p) per row, no refactoring.

use faer::linalg::cholesky::llt::update::rank_r_update_clobber;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use super::Posterior;
use super::linalg::{cholesky, solve_lower, solve_lower_transpose};
use crate::error::{check_finite, check_len};
use crate::{Error, Result};

impl Posterior {
    /// Conditions the posterior in place on one more row: features `phi` (d), the row's lower
    /// precision factor `prec_chol` (p x p row-major, `P = C C^T`) and target `y` (p), in the
    /// z-scored units of the fit. The prior (alpha, V0, prior mean) is the fitted one, so
    /// conditioning on rows one at a time gives the posterior of the fitted data plus those rows
    /// at that prior (up to rounding). [`Posterior::log_evidence`] and
    /// [`Posterior::data_rank`] keep describing the fitted data alone.
    pub fn condition_row(&mut self, phi: &[f64], prec_chol: &[f64], y: &[f64]) -> Result<()> {
        let (d, p) = (self.d, self.p);
        let dp = d * p;
        check_len("conditioning features", d, phi.len())?;
        check_len(
            "conditioning precision factor (p x p)",
            p * p,
            prec_chol.len(),
        )?;
        check_len("conditioning target", p, y.len())?;
        for (what, v) in [
            ("conditioning features", phi),
            ("conditioning precision factor", prec_chol),
            ("conditioning target", y),
        ] {
            check_finite(what, v)?;
        }
        self.covariance = std::sync::OnceLock::new();
        // The row's term is W W^T with W = phi (x) C (d p x p): W[(k p + j, c)] = phi_k C_jc.
        let c = |j: usize, m: usize| if m <= j { prec_chol[j * p + m] } else { 0.0 };
        let w = Mat::from_fn(dp, p, |i, col| phi[i / p] * c(i % p, col));
        // The information vector b = Lambda (mu - beta0) of the data so far, plus the row's
        // phi (x) P r = W C^T r, r = y - B0^T phi.
        let delta = Mat::from_fn(dp, 1, |i, _| self.mean[i] - self.prior_mean[i]);
        let mut b = Mat::zeros(dp, 1);
        matmul(
            b.as_mut(),
            Accum::Replace,
            self.lambda.as_ref(),
            delta.as_ref(),
            1.0,
            Par::Seq,
        );
        let r: Vec<f64> = (0..p)
            .map(|j| {
                y[j] - (0..d)
                    .map(|k| phi[k] * self.prior_mean[k * p + j])
                    .sum::<f64>()
            })
            .collect();
        let ct_r = Mat::from_fn(p, 1, |m, _| (m..p).map(|j| c(j, m) * r[j]).sum::<f64>());
        matmul(
            b.as_mut(),
            Accum::Add,
            w.as_ref(),
            ct_r.as_ref(),
            1.0,
            Par::Seq,
        );
        let mut clobbered = w.clone();
        let mut ones = Mat::from_fn(p, 1, |_, _| 1.0);
        if rank_r_update_clobber(
            self.factor.l.as_mut(),
            clobbered.as_mut(),
            ones.col_mut(0).as_diagonal_mut(),
        )
        .is_err()
        {
            // Only rounding can make a positive semi-definite update fail; the precision is
            // untouched, so its factor is restored from it.
            self.factor = cholesky(self.lambda.as_ref(), "posterior precision Lambda")?;
            return Err(Error::NotPositiveDefinite {
                what: "posterior precision after conditioning".into(),
            });
        }
        matmul(
            self.lambda.as_mut(),
            Accum::Add,
            w.as_ref(),
            w.transpose(),
            1.0,
            Par::Seq,
        );
        let mut delta = b;
        solve_lower(self.factor.l.as_ref(), &mut delta);
        solve_lower_transpose(self.factor.l.as_ref(), &mut delta);
        for (i, m) in self.mean.iter_mut().enumerate() {
            *m = self.prior_mean[i] + delta[(i, 0)];
        }
        Ok(())
    }
}
