//! Mahalanobis statistics under a covariance made of per-row noise plus several models'
//! epistemic parts, C = S + sum_k U_k U_k^T with U_k = D_k (Phi_k (x) I) R_k^-T, by Woodbury:
//! r^T C^-1 r = r^T S^-1 r - v^T (I + U^T S^-1 U)^-1 v, v = U^T S^-1 r. The inner matrix is
//! built from weighted cross-Gram matrices Phi_a^T diag(w) Phi_b, so the cost is linear in n.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use super::Posterior;
use super::linalg::{cholesky, solve_lower};
use crate::error::check_len;
use crate::{Error, Result};

/// One model's epistemic contribution on n rows.
#[derive(Clone, Copy, Debug)]
pub struct EpistemicTerm<'a> {
    /// The model's posterior (z-scored units).
    pub posterior: &'a Posterior,
    /// Its features at the n rows, n x d (row-major).
    pub phi: &'a [f64],
    /// Its target scales (z-scored to original units), length p.
    pub scale: &'a [f64],
}

/// r^T (S + sum_k U_k U_k^T)^-1 r for residuals `r` (n x p, original units), where
/// `noise_precision` holds S_i^-1 per row (n x p x p, row-major, original units).
pub fn mahalanobis_low_rank(
    noise_precision: &[f64],
    r: &[f64],
    terms: &[EpistemicTerm<'_>],
) -> Result<f64> {
    let p = terms
        .first()
        .map(|t| t.scale.len())
        .ok_or_else(|| Error::config("mahalanobis", "needs at least one epistemic term"))?;
    let n = r.len() / p;
    check_len("residuals (n x p)", n * p, r.len())?;
    check_len(
        "noise precisions (n x p x p)",
        n * p * p,
        noise_precision.len(),
    )?;
    for t in terms {
        check_len("epistemic term scale", p, t.scale.len())?;
        check_len(
            "epistemic term output dimension",
            p,
            t.posterior.output_dim(),
        )?;
        check_len(
            "epistemic term features (n x d)",
            n * t.posterior.feature_dim(),
            t.phi.len(),
        )?;
    }
    let pp = p * p;
    // W r per row, and r^T S^-1 r.
    let mut wr = vec![0.0; n * p];
    let mut r_s_r = 0.0;
    for i in 0..n {
        for j in 0..p {
            let v: f64 = (0..p)
                .map(|m| noise_precision[i * pp + j * p + m] * r[i * p + m])
                .sum();
            wr[i * p + j] = v;
            r_s_r += r[i * p + j] * v;
        }
    }
    let dims: Vec<usize> = terms.iter().map(|t| t.posterior.feature_dim()).collect();
    let offsets: Vec<usize> = dims
        .iter()
        .scan(0, |acc, &d| {
            let o = *acc;
            *acc += d * p;
            Some(o)
        })
        .collect();
    let total: usize = dims.iter().map(|d| d * p).sum();
    let mats: Vec<Mat<f64>> = terms
        .iter()
        .zip(&dims)
        .map(|(t, &d)| Mat::from_fn(n, d, |i, k| t.phi[i * d + k]))
        .collect();
    // v_a = R_a^-1 (A_a^T D_a W r).
    let mut v = Mat::zeros(total, 1);
    for (a, t) in terms.iter().enumerate() {
        let d = dims[a];
        let mut va = Mat::zeros(d * p, 1);
        for i in 0..n {
            for k in 0..d {
                let phi = t.phi[i * d + k];
                for j in 0..p {
                    va[(k * p + j, 0)] += phi * t.scale[j] * wr[i * p + j];
                }
            }
        }
        solve_lower(t.posterior.factor.l.as_ref(), &mut va);
        for q in 0..d * p {
            v[(offsets[a] + q, 0)] = va[(q, 0)];
        }
    }
    // Inner matrix I + U^T S^-1 U, block (a, b) = R_a^-1 (A_a^T D_a W D_b A_b) R_b^-T.
    let mut inner = Mat::identity(total, total);
    let mut scaled = Mat::zeros(n, 1);
    for a in 0..terms.len() {
        for b in a..terms.len() {
            let (da, db) = (dims[a], dims[b]);
            let mut k_ab = Mat::zeros(da * p, db * p);
            let mut gram = Mat::zeros(da, db);
            if scaled.ncols() != db {
                scaled = Mat::zeros(n, db);
            }
            for j in 0..p {
                for m in 0..p {
                    let (sa, sb) = (terms[a].scale[j], terms[b].scale[m]);
                    for l in 0..db {
                        for i in 0..n {
                            scaled[(i, l)] =
                                mats[b][(i, l)] * sa * noise_precision[i * pp + j * p + m] * sb;
                        }
                    }
                    matmul(
                        gram.as_mut(),
                        Accum::Replace,
                        mats[a].transpose(),
                        scaled.as_ref(),
                        1.0,
                        Par::Seq,
                    );
                    for k in 0..da {
                        for l in 0..db {
                            k_ab[(k * p + j, l * p + m)] = gram[(k, l)];
                        }
                    }
                }
            }
            // X = R_a^-1 K_ab, then block = (R_b^-1 X^T)^T.
            solve_lower(terms[a].posterior.factor.l.as_ref(), &mut k_ab);
            let mut xt = k_ab.transpose().to_owned();
            solve_lower(terms[b].posterior.factor.l.as_ref(), &mut xt);
            for q in 0..da * p {
                for s in 0..db * p {
                    let val = xt[(s, q)];
                    inner[(offsets[a] + q, offsets[b] + s)] += val;
                    if a != b {
                        inner[(offsets[b] + s, offsets[a] + q)] += val;
                    }
                }
            }
        }
    }
    let f = cholesky(inner.as_ref(), "Woodbury inner matrix")?;
    solve_lower(f.l.as_ref(), &mut v);
    let v_m_v: f64 = (0..total).map(|q| v[(q, 0)] * v[(q, 0)]).sum();
    Ok(r_s_r - v_m_v)
}
