//! Rows the Bayesian last layer consumes: features and per-row noise precision factors.

use crate::error::check_len;
use crate::{Error, Result};

/// n rows of features `phi` (n x d, row-major, f64) with the Cholesky factor `C_i` (lower, p x p,
/// row-major) of each row's noise precision `P_i = C_i C_i^T` from the covariance head.
#[derive(Clone, Copy, Debug)]
pub struct Batch<'a> {
    pub(crate) n: usize,
    pub(crate) d: usize,
    pub(crate) p: usize,
    pub(crate) phi: &'a [f64],
    pub(crate) prec_chol: &'a [f64],
}

impl<'a> Batch<'a> {
    /// Validates lengths, finiteness and a positive diagonal of every precision factor.
    pub fn new(d: usize, p: usize, phi: &'a [f64], prec_chol: &'a [f64]) -> Result<Self> {
        if d == 0 || p == 0 {
            return Err(Error::dims("feature and output dimensions (d, p)", 1, 0));
        }
        let n = phi.len() / d;
        check_len("features (n x d)", n * d, phi.len())?;
        check_len(
            "noise precision factors (n x p x p)",
            n * p * p,
            prec_chol.len(),
        )?;
        if let Some(i) = phi.iter().position(|v| !v.is_finite()) {
            return Err(Error::non_finite(format!("features, row {}", i / d)));
        }
        for (i, c) in prec_chol.chunks_exact(p * p).enumerate() {
            let bad_diag = (0..p).any(|j| c[j * p + j] <= 0.0);
            if bad_diag || c.iter().any(|v| !v.is_finite()) {
                return Err(Error::non_finite(format!(
                    "noise precision factor of row {i} (needs a finite, positive diagonal)"
                )));
            }
        }
        Ok(Self {
            n,
            d,
            p,
            phi,
            prec_chol,
        })
    }

    /// Number of rows n.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Features of row i.
    pub(crate) fn phi_row(&self, i: usize) -> &[f64] {
        &self.phi[i * self.d..(i + 1) * self.d]
    }

    /// Precision factor C_i of row i (row-major, lower).
    pub(crate) fn chol_row(&self, i: usize) -> &[f64] {
        let pp = self.p * self.p;
        &self.prec_chol[i * pp..(i + 1) * pp]
    }

    /// Precision P_i = C_i C_i^T of row i, row-major into `out` (p x p).
    pub(crate) fn precision_row(&self, i: usize, out: &mut [f64]) {
        let (p, c) = (self.p, self.chol_row(i));
        for j in 0..p {
            for m in 0..=j {
                let v: f64 = (0..=m).map(|k| c[j * p + k] * c[m * p + k]).sum();
                out[j * p + m] = v;
                out[m * p + j] = v;
            }
        }
    }

    /// Noise covariance Sigma_i = P_i^-1 = C_i^-T C_i^-1 of row i, row-major into `out`.
    pub(crate) fn covariance_row(&self, i: usize, out: &mut [f64]) {
        let (p, c) = (self.p, self.chol_row(i));
        // Inverse of the lower-triangular factor by forward substitution (p is small).
        let mut inv = vec![0.0; p * p];
        for col in 0..p {
            for r in col..p {
                let rhs = if r == col { 1.0 } else { 0.0 };
                let s: f64 = (col..r).map(|k| c[r * p + k] * inv[k * p + col]).sum();
                inv[r * p + col] = (rhs - s) / c[r * p + r];
            }
        }
        for j in 0..p {
            for m in 0..=j {
                let v: f64 = (j..p).map(|k| inv[k * p + j] * inv[k * p + m]).sum();
                out[j * p + m] = v;
                out[m * p + j] = v;
            }
        }
    }

    /// Sum over rows of log|P_i|.
    pub(crate) fn log_det_precision(&self) -> f64 {
        let p = self.p;
        (0..self.n)
            .map(|i| {
                let c = self.chol_row(i);
                2.0 * (0..p).map(|j| c[j * p + j].ln()).sum::<f64>()
            })
            .sum()
    }
}
