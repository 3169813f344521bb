//! Predictions and evaluation in original units: NLL, RMSE, interval and ellipsoid coverage.

use std::collections::BTreeMap;

use serde::Serialize;

use super::layout::{tri_index, tri_len};
use super::network::Network;
use super::train::Dataset;
use super::workspace::Workspace;
use crate::Result;

/// Gaussian predictions for `rows` inputs, in original units (f64, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Predictions {
    /// Number of rows.
    pub rows: usize,
    /// Output dimension `p`.
    pub output_dim: usize,
    /// Means, `rows x p`.
    pub mean: Vec<f64>,
    /// Covariances `Sigma(x)`, `rows x p x p`.
    pub covariance: Vec<f64>,
    /// Packed precision factors `C(x)` with `Sigma^-1 = C C^T`, `rows x p(p+1)/2`.
    pub precision_chol: Vec<f64>,
}

/// Predicts `inputs` (row-major, original units) in chunks through `ws`.
pub fn predict(net: &Network, inputs: &[f64], ws: &mut Workspace) -> Result<Predictions> {
    let (dim, p) = (net.input_dim(), net.output_dim());
    let q = tri_len(p);
    if inputs.len() % dim != 0 {
        return Err(crate::Error::dims(
            "prediction inputs (a multiple of the input dimension)",
            dim,
            inputs.len(),
        ));
    }
    if let Some(i) = inputs.iter().position(|v| !v.is_finite()) {
        return Err(crate::Error::non_finite(format!(
            "prediction input row {} column {}",
            i / dim,
            i % dim + 1
        )));
    }
    let x: Vec<f32> = inputs.iter().map(|v| *v as f32).collect();
    let rows = x.len() / dim.max(1);
    let mut out = Predictions {
        rows,
        output_dim: p,
        mean: vec![0.0; rows * p],
        covariance: vec![0.0; rows * p * p],
        precision_chol: vec![0.0; rows * q],
    };
    let norm = net.normalizer();
    let chunk = 4096;
    for start in (0..rows).step_by(chunk) {
        let end = (start + chunk).min(rows);
        let f = net.forward(&x[start * dim..end * dim], ws)?;
        for i in 0..end - start {
            let r = start + i;
            norm.denormalize_target(
                &f.mean[i * p..(i + 1) * p],
                &mut out.mean[r * p..(r + 1) * p],
            );
            let c = &mut out.precision_chol[r * q..(r + 1) * q];
            for (o, v) in c.iter_mut().zip(&f.precision_chol[i * q..(i + 1) * q]) {
                *o = *v as f64;
            }
            norm.precision_chol_to_original(c);
            covariance_from_precision_chol(c, p, &mut out.covariance[r * p * p..(r + 1) * p * p]);
        }
    }
    Ok(out)
}

/// `Sigma = C^-T C^-1` from a packed lower-triangular `C` (forward substitution, f64).
pub fn covariance_from_precision_chol(c: &[f64], p: usize, sigma: &mut [f64]) {
    // L = C^-1, lower triangular, column by column.
    let mut l = vec![0.0; p * p];
    for col in 0..p {
        for i in col..p {
            let mut s = if i == col { 1.0 } else { 0.0 };
            for k in col..i {
                s -= c[tri_index(i, k)] * l[k * p + col];
            }
            l[i * p + col] = s / c[tri_index(i, i)];
        }
    }
    for a in 0..p {
        for b in 0..p {
            sigma[a * p + b] = (a.max(b)..p).map(|k| l[k * p + a] * l[k * p + b]).sum();
        }
    }
}

/// Evaluation of a network on labelled data, in original units; serialises to the keys
/// `mneme eval --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Evaluation {
    /// Number of rows.
    pub rows: usize,
    /// Mean negative log-likelihood per row (nats, original units).
    pub nll: f64,
    /// Root-mean-square error of the mean, per output.
    pub rmse: Vec<f64>,
    /// Empirical coverage of the central 50/90/95% marginal intervals, per output, under keys
    /// `"50"`, `"90"`, `"95"`.
    pub coverage: BTreeMap<String, Vec<f64>>,
    /// Fraction of rows inside the 90% Mahalanobis ellipsoid (chi^2 with p degrees of freedom).
    pub mahalanobis_coverage_90: f64,
}

/// Central-interval levels and their standard-normal half-widths.
const LEVELS: [(&str, f64); 3] = [
    ("50", 0.674_489_750_196_081_7),
    ("90", 1.644_853_626_951_472_2),
    ("95", 1.959_963_984_540_054),
];

/// Negative log-density of `y` under `N(mean, (C C^T)^-1)`, `C` packed; also returns `|C^T r|^2`.
pub fn gaussian_nll_precision_chol(y: &[f64], mean: &[f64], c: &[f64]) -> (f64, f64) {
    let p = y.len();
    let mut quad = 0.0;
    let mut log_det = 0.0;
    for k in 0..p {
        let u: f64 = (k..p).map(|j| c[tri_index(j, k)] * (y[j] - mean[j])).sum();
        quad += u * u;
        log_det += c[tri_index(k, k)].ln();
    }
    (
        0.5 * (p as f64 * (2.0 * std::f64::consts::PI).ln() + quad) - log_det,
        quad,
    )
}

/// Evaluates `net` on `data` (original units).
pub fn evaluate(net: &Network, data: &Dataset) -> Result<Evaluation> {
    crate::error::check_len(
        "evaluation data input dimension",
        net.input_dim(),
        data.input_dim(),
    )?;
    crate::error::check_len(
        "evaluation data output dimension",
        net.output_dim(),
        data.output_dim(),
    )?;
    if data.rows() == 0 {
        return Err(crate::Error::config("evaluation data", "has no rows"));
    }
    let p = net.output_dim();
    let q = tri_len(p);
    let pred = predict(net, data.inputs(), &mut Workspace::default())?;
    let n = pred.rows;
    let chi2_90 = chi2_quantile(0.9, p);
    let (mut nll, mut inside) = (0.0, 0usize);
    let mut sq = vec![0.0; p];
    let mut hits = vec![vec![0usize; p]; LEVELS.len()];
    for i in 0..n {
        let y = &data.targets()[i * p..(i + 1) * p];
        let m = &pred.mean[i * p..(i + 1) * p];
        let (l, quad) = gaussian_nll_precision_chol(y, m, &pred.precision_chol[i * q..(i + 1) * q]);
        nll += l;
        inside += usize::from(quad <= chi2_90);
        for j in 0..p {
            let r = y[j] - m[j];
            sq[j] += r * r;
            let sd = pred.covariance[i * p * p + j * p + j].sqrt();
            for (h, (_, z)) in hits.iter_mut().zip(LEVELS) {
                h[j] += usize::from(r.abs() <= z * sd);
            }
        }
    }
    let nf = n.max(1) as f64;
    let coverage = LEVELS
        .iter()
        .zip(&hits)
        .map(|((k, _), h)| (k.to_string(), h.iter().map(|c| *c as f64 / nf).collect()))
        .collect();
    Ok(Evaluation {
        rows: n,
        nll: nll / nf,
        rmse: sq.iter().map(|s| (s / nf).sqrt()).collect(),
        coverage,
        mahalanobis_coverage_90: inside as f64 / nf,
    })
}

/// Regularised lower incomplete gamma function `P(a, x)` (series / continued fraction).
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_pre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        sum * ln_pre.exp()
    } else {
        // Lentz's continued fraction for Q(a, x).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..500 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            d = if d.abs() < tiny { tiny } else { d };
            c = b + an / c;
            c = if c.abs() < tiny { tiny } else { c };
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        1.0 - ln_pre.exp() * h
    }
}

/// Lanczos approximation of `ln Gamma(a)`, `a > 0`.
fn ln_gamma(a: f64) -> f64 {
    const G: [f64; 6] = [
        76.18009172947146,
        -86.50532032941677,
        24.01409824083091,
        -1.231739572450155,
        0.1208650973866179e-2,
        -0.5395239384953e-5,
    ];
    let mut y = a;
    let tmp = a + 5.5 - (a + 0.5) * (a + 5.5).ln();
    let mut ser = 1.000000000190015;
    for g in G {
        y += 1.0;
        ser += g / y;
    }
    -tmp + (2.5066282746310005 * ser / a).ln()
}

/// Quantile of the chi-squared distribution with `dof` degrees of freedom (bisection on the CDF).
pub fn chi2_quantile(prob: f64, dof: usize) -> f64 {
    let a = dof as f64 / 2.0;
    let (mut lo, mut hi) = (0.0, dof as f64 + 40.0 * (dof as f64).sqrt() + 40.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if gamma_p(a, mid / 2.0) < prob {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_quantiles_match_tables() {
        // Reference values from standard chi-squared tables (scipy.stats.chi2.ppf).
        for (p, dof, want) in [
            (0.9, 1, 2.705543),
            (0.9, 2, 4.605170),
            (0.9, 6, 10.644641),
            (0.5, 3, 2.365974),
            (0.95, 10, 18.307038),
        ] {
            let got = chi2_quantile(p, dof);
            assert!(
                (got - want).abs() < 1e-5,
                "chi2({dof}) q{p}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn covariance_inverts_precision() {
        let c = [2.0, -0.5, 1.5, 0.3, 0.2, 0.8];
        let mut sigma = [0.0; 9];
        covariance_from_precision_chol(&c, 3, &mut sigma);
        // (C C^T) Sigma = I.
        let full = |i: usize, k: usize| if k <= i { c[tri_index(i, k)] } else { 0.0 };
        for a in 0..3 {
            for b in 0..3 {
                let v: f64 = (0..3)
                    .map(|m| {
                        (0..3).map(|k| full(a, k) * full(m, k)).sum::<f64>() * sigma[m * 3 + b]
                    })
                    .sum();
                assert!((v - if a == b { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }
}
