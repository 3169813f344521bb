//! Small f64 linear-algebra helpers over faer: Cholesky with a jitter ladder, log-determinants.

use faer::{Mat, MatRef, Side};

use crate::{Error, Result};

/// A lower Cholesky factor `L` of `A + jitter I`.
#[derive(Clone, Debug)]
pub(crate) struct Factor {
    /// The factor, lower triangular.
    pub l: Mat<f64>,
    /// What had to be added to the diagonal (0 when `A` factored as is).
    pub jitter: f64,
}

/// Relative jitters tried in turn, times the mean absolute diagonal.
const JITTER_LADDER: [f64; 6] = [0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4];

/// Cholesky of a symmetric matrix (lower triangle read), adding the smallest jitter from the
/// ladder that makes it factor; logs a warning when any was needed.
pub(crate) fn cholesky(a: MatRef<'_, f64>, what: &str) -> Result<Factor> {
    let n = a.nrows();
    let scale = (0..n).map(|i| a[(i, i)].abs()).sum::<f64>() / n.max(1) as f64;
    let scale = if scale > 0.0 && scale.is_finite() {
        scale
    } else {
        1.0
    };
    for eps in JITTER_LADDER {
        let jitter = eps * scale;
        let mut m = a.to_owned();
        for i in 0..n {
            m[(i, i)] += jitter;
        }
        if let Ok(llt) = m.llt(Side::Lower) {
            if jitter > 0.0 {
                tracing::warn!(
                    "{what} ({n}x{n}) is not numerically positive definite: \
                     factored with jitter {jitter:.3e} on the diagonal"
                );
            }
            return Ok(Factor {
                l: llt.L().to_owned(),
                jitter,
            });
        }
    }
    Err(Error::NotPositiveDefinite { what: what.into() })
}

/// log|A| from a lower Cholesky factor of A.
pub(crate) fn log_det(l: MatRef<'_, f64>) -> f64 {
    2.0 * (0..l.nrows()).map(|i| l[(i, i)].ln()).sum::<f64>()
}

/// Solves `L x = b` in place (L lower triangular).
pub(crate) fn solve_lower(l: MatRef<'_, f64>, b: &mut Mat<f64>) {
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, b.as_mut(), faer::Par::Seq);
}

/// Solves `L^T x = b` in place (L lower triangular).
pub(crate) fn solve_lower_transpose(l: MatRef<'_, f64>, b: &mut Mat<f64>) {
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        l.transpose(),
        b.as_mut(),
        faer::Par::Seq,
    );
}

/// A column vector as a faer matrix.
pub(crate) fn column(v: &[f64]) -> Mat<f64> {
    Mat::from_fn(v.len(), 1, |i, _| v[i])
}
