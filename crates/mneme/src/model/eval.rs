//! Predictions and evaluation in original units: NLL, RMSE, interval and ellipsoid coverage.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

use super::layout::{tri_index, tri_len};
use super::network::Network;
use super::train::Dataset;
use super::workspace::Workspace;
use super::world::WorldModel;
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

/// Evaluation of Gaussian predictions on labelled data, in original units; serialises to the keys
/// `mneme eval --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Number of rows.
    pub rows: usize,
    /// Mean negative log-likelihood per row (nats, original units) under the full predictive.
    pub nll: f64,
    /// Root-mean-square error of the mean, per output.
    pub rmse: Vec<f64>,
    /// Empirical coverage of the central 50/90/95% marginal intervals, per output, under keys
    /// `"50"`, `"90"`, `"95"`.
    pub coverage: BTreeMap<String, Vec<f64>>,
    /// Fraction of rows inside the 90% Mahalanobis ellipsoid (chi^2 with p degrees of freedom).
    pub mahalanobis_coverage_90: f64,
    /// Mean over rows of trace(aleatoric covariance) / p (original units).
    pub mean_aleatoric_var: f64,
    /// Mean over rows of trace(epistemic covariance) / p (original units; 0 for a network alone).
    pub mean_epistemic_var: f64,
    /// The calibration curve (a reliability diagram's points): at each nominal level of
    /// [`CURVE_LEVELS`], the observed coverage of the central marginal intervals (mean over
    /// outputs) and of the joint ellipsoid. A calibrated predictive lies on the diagonal.
    pub calibration_curve: Vec<CoveragePoint>,
}

/// One point of a calibration curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoveragePoint {
    /// Nominal probability mass of the region, in (0, 1).
    pub level: f64,
    /// Fraction of (row, output) pairs inside their central marginal interval of that mass.
    pub marginal: f64,
    /// Fraction of rows inside their p-dimensional Mahalanobis ellipsoid of that mass.
    pub joint: f64,
}

/// The nominal levels of [`Evaluation::calibration_curve`].
pub const CURVE_LEVELS: [f64; 11] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99];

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

/// Negative log-density of `r = y - mean` under `N(0, cov)` (p x p, row-major) and the
/// Mahalanobis statistic `r^T cov^-1 r`, through a Cholesky factor of `cov`; `None` when `cov`
/// is not positive definite. `l` (p x p) and `u` (p) are scratch.
pub(crate) fn gaussian_nll_cov(
    r: &[f64],
    cov: &[f64],
    l: &mut [f64],
    u: &mut [f64],
) -> Option<(f64, f64)> {
    let p = r.len();
    let mut log_det = 0.0;
    for i in 0..p {
        for j in 0..=i {
            let s = cov[i * p + j] - (0..j).map(|k| l[i * p + k] * l[j * p + k]).sum::<f64>();
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i * p + i] = s.sqrt();
                log_det += 2.0 * s.sqrt().ln();
            } else {
                l[i * p + j] = s / l[j * p + j];
            }
        }
    }
    // Forward substitution L u = r; quad = |u|^2.
    let mut quad = 0.0;
    for i in 0..p {
        let v = (r[i] - (0..i).map(|k| l[i * p + k] * u[k]).sum::<f64>()) / l[i * p + i];
        u[i] = v;
        quad += v * v;
    }
    let nll = 0.5 * (p as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad);
    Some((nll, quad))
}

impl Evaluation {
    /// Evaluates Gaussian predictions against `targets` (all in original units, row-major):
    /// `mean` (n x p), `aleatoric` and optionally `epistemic` covariances (n x p x p each). The
    /// NLL, coverage and Mahalanobis statistic use their sum, the full predictive.
    ///
    /// ```
    /// use mneme::model::Evaluation;
    /// // Two rows of one output: N(0, 1) and N(0, 0.5 + 0.5).
    /// let e = Evaluation::from_gaussian(&[0.0, 0.0], &[1.0, 0.5], Some(&[0.0, 0.5]), &[0.1, 3.0], 1)?;
    /// assert_eq!(e.coverage["95"], vec![0.5]); // 3.0 is outside +-1.96
    /// assert!((e.mean_epistemic_var - 0.25).abs() < 1e-12);
    /// # Ok::<(), mneme::Error>(())
    /// ```
    pub fn from_gaussian(
        mean: &[f64],
        aleatoric: &[f64],
        epistemic: Option<&[f64]>,
        targets: &[f64],
        p: usize,
    ) -> Result<Self> {
        if p == 0 {
            return Err(crate::Error::config("evaluation", "no outputs"));
        }
        let n = targets.len() / p;
        crate::error::check_len("evaluation targets (n x p)", n * p, targets.len())?;
        crate::error::check_len("evaluation means (n x p)", n * p, mean.len())?;
        crate::error::check_len(
            "aleatoric covariances (n x p x p)",
            n * p * p,
            aleatoric.len(),
        )?;
        if let Some(e) = epistemic {
            crate::error::check_len("epistemic covariances (n x p x p)", n * p * p, e.len())?;
        }
        if n == 0 {
            return Err(crate::Error::config("evaluation data", "has no rows"));
        }
        let chi2_90 = chi2_quantile(0.9, p);
        let unit =
            Normal::new(0.0, 1.0).map_err(|e| crate::Error::config("evaluation", e.to_string()))?;
        let curve: Vec<(f64, f64)> = CURVE_LEVELS
            .iter()
            .map(|&q| (unit.inverse_cdf(0.5 + 0.5 * q), chi2_quantile(q, p)))
            .collect();
        let mut curve_hits = vec![(0usize, 0usize); CURVE_LEVELS.len()];
        let (mut nll, mut inside) = (0.0, 0usize);
        let (mut tr_alea, mut tr_epi) = (0.0, 0.0);
        let mut sq = vec![0.0; p];
        let mut hits = vec![vec![0usize; p]; LEVELS.len()];
        let (mut cov, mut l) = (vec![0.0; p * p], vec![0.0; p * p]);
        let (mut r, mut u) = (vec![0.0; p], vec![0.0; p]);
        for i in 0..n {
            let y = &targets[i * p..(i + 1) * p];
            let m = &mean[i * p..(i + 1) * p];
            cov.copy_from_slice(&aleatoric[i * p * p..(i + 1) * p * p]);
            tr_alea += (0..p).map(|j| cov[j * p + j]).sum::<f64>();
            if let Some(e) = epistemic {
                let e = &e[i * p * p..(i + 1) * p * p];
                tr_epi += (0..p).map(|j| e[j * p + j]).sum::<f64>();
                for (c, v) in cov.iter_mut().zip(e) {
                    *c += v;
                }
            }
            for ((r, a), b) in r.iter_mut().zip(y).zip(m) {
                *r = a - b;
            }
            let (l_i, quad) = gaussian_nll_cov(&r, &cov, &mut l, &mut u).ok_or_else(|| {
                crate::Error::non_finite(format!(
                    "predictive covariance of evaluation row {i} (not positive definite)"
                ))
            })?;
            nll += l_i;
            inside += usize::from(quad <= chi2_90);
            for ((marginal, joint), &(z, chi2)) in curve_hits.iter_mut().zip(&curve) {
                *joint += usize::from(quad <= chi2);
                *marginal += (0..p)
                    .filter(|&j| r[j].abs() <= z * cov[j * p + j].sqrt())
                    .count();
            }
            for j in 0..p {
                sq[j] += r[j] * r[j];
                let sd = cov[j * p + j].sqrt();
                for (h, (_, z)) in hits.iter_mut().zip(LEVELS) {
                    h[j] += usize::from(r[j].abs() <= z * sd);
                }
            }
        }
        let nf = n as f64;
        let coverage = LEVELS
            .iter()
            .zip(&hits)
            .map(|((k, _), h)| (k.to_string(), h.iter().map(|c| *c as f64 / nf).collect()))
            .collect();
        Ok(Self {
            rows: n,
            nll: nll / nf,
            rmse: sq.iter().map(|s| (s / nf).sqrt()).collect(),
            coverage,
            mahalanobis_coverage_90: inside as f64 / nf,
            mean_aleatoric_var: tr_alea / (nf * p as f64),
            mean_epistemic_var: tr_epi / (nf * p as f64),
            calibration_curve: CURVE_LEVELS
                .iter()
                .zip(&curve_hits)
                .map(|(&level, &(m, j))| CoveragePoint {
                    level,
                    marginal: m as f64 / (nf * p as f64),
                    joint: j as f64 / nf,
                })
                .collect(),
        })
    }
}

fn check_data(input_dim: usize, output_dim: usize, data: &Dataset) -> Result<()> {
    crate::error::check_len(
        "evaluation data input dimension",
        input_dim,
        data.input_dim(),
    )?;
    crate::error::check_len(
        "evaluation data output dimension",
        output_dim,
        data.output_dim(),
    )?;
    if data.rows() == 0 {
        return Err(crate::Error::config("evaluation data", "has no rows"));
    }
    Ok(())
}

/// Evaluates the network alone (its covariance head as the whole predictive) on `data`
/// (original units).
pub fn evaluate(net: &Network, data: &Dataset) -> Result<Evaluation> {
    check_data(net.input_dim(), net.output_dim(), data)?;
    let pred = predict(net, data.inputs(), &mut Workspace::default())?;
    Evaluation::from_gaussian(
        &pred.mean,
        &pred.covariance,
        None,
        data.targets(),
        net.output_dim(),
    )
}

impl WorldModel {
    /// Evaluates the full predictive (aleatoric + epistemic, per row) on `data`, original units.
    pub fn evaluate(&self, data: &Dataset) -> Result<Evaluation> {
        check_data(self.input_dim(), self.output_dim(), data)?;
        let pred = self.predict(data.inputs())?;
        Evaluation::from_gaussian(
            &pred.mean,
            &pred.aleatoric,
            Some(&pred.epistemic),
            data.targets(),
            self.output_dim(),
        )
    }
}

/// Quantile of the chi-squared distribution with `dof` degrees of freedom (statrs); NaN for
/// `dof = 0` or `prob` outside [0, 1].
pub fn chi2_quantile(prob: f64, dof: usize) -> f64 {
    match ChiSquared::new(dof as f64) {
        Ok(d) if (0.0..=1.0).contains(&prob) => d.inverse_cdf(prob),
        _ => f64::NAN,
    }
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

    #[test]
    fn covariance_nll_equals_precision_factor_nll() {
        // The network-only evaluation goes through the covariance; it must agree with the
        // precision-factor density it replaced.
        let c = [2.0, -0.5, 1.5, 0.3, 0.2, 0.8];
        let mut sigma = vec![0.0; 9];
        covariance_from_precision_chol(&c, 3, &mut sigma);
        let (y, m) = ([0.3, -1.0, 2.0], [0.1, 0.2, -0.4]);
        let (want, want_quad) = gaussian_nll_precision_chol(&y, &m, &c);
        let r: Vec<f64> = y.iter().zip(&m).map(|(a, b)| a - b).collect();
        let (got, quad) = gaussian_nll_cov(&r, &sigma, &mut [0.0; 9], &mut [0.0; 3])
            .unwrap_or((f64::NAN, f64::NAN));
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        assert!((quad - want_quad).abs() < 1e-12);
        let e = Evaluation::from_gaussian(&m, &sigma, None, &y, 3).map(|e| e.nll);
        assert!(matches!(e, Ok(v) if (v - want).abs() < 1e-12));
        assert!(
            gaussian_nll_cov(
                &r,
                &[1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                &mut [0.0; 9],
                &mut [0.0; 3]
            )
            .is_none()
        );
    }

    #[test]
    fn epistemic_part_widens_the_predictive() {
        // One output, residual 1.5: inside the 90% interval of N(0, 1 + 0.5) but not of N(0, 1).
        let alone = Evaluation::from_gaussian(&[0.0], &[1.0], None, &[1.7], 1);
        let full = Evaluation::from_gaussian(&[0.0], &[1.0], Some(&[0.5]), &[1.7], 1);
        let (Ok(alone), Ok(full)) = (alone, full) else {
            panic!("evaluation failed");
        };
        assert_eq!(alone.coverage["90"], vec![0.0]);
        assert_eq!(full.coverage["90"], vec![1.0]);
        let want = 0.5 * ((2.0 * std::f64::consts::PI * 1.5).ln() + 1.7 * 1.7 / 1.5);
        assert!((full.nll - want).abs() < 1e-12);
        assert_eq!(
            (full.mean_aleatoric_var, full.mean_epistemic_var),
            (1.0, 0.5)
        );
    }
}
