//! Calibration of the world model's predictive on data it was not trained on (DESIGN.md §4a).
//!
//! A network fitted by likelihood explains its own training rows better than rows it has not
//! seen: in sample its covariance head learns the training residuals, and the last layer's
//! epistemic term grows little away from the data. On later episodes of the same dynamics the
//! uncalibrated predictive is therefore far too confident (measured on the arm: joint 90%
//! ellipsoid coverage 0.24, see docs/EXPERIMENTS.md). This module measures that on held-out
//! rows by cross-fitting and corrects it with one dimensionless factor kappa on the whole
//! predictive covariance (aleatoric and epistemic alike):
//!
//! - the data are split into two folds — alternate episodes when there are two or more, else
//!   the two halves of the one episode in time — and a model is trained on each fold's
//!   complement, with its own seed;
//! - each held-out row gives its squared Mahalanobis distance m^2 = r^T S^-1 r under the model
//!   that did not see it (S the full per-row predictive covariance, p outputs);
//! - kappa makes the scaled predictive fit those distances (see [`Calibration`]); the model
//!   fitted on all the data gets it ([`WorldModel::set_calibration_scale`]).
//!
//! kappa is the noise scale of the Bayesian last layer's likelihood and prior together
//! (Sigma(x) -> kappa Sigma(x), U (x) V -> kappa U (x) V): the posterior mean is unchanged, its
//! covariance and every predictive covariance scale by kappa, so conditioning, sampling and the
//! window likelihood stay one consistent model. Being a ratio of squared distances it does not
//! change when the data's units do.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use super::eval::chi2_quantile;
use super::{Dataset, ModelConfig, TrainReport, WorldModel};
use crate::{Error, Result};

/// How the predictive's scale is set from held-out rows.
///
/// The default is [`Calibration::None`] for now: on the arm (`mneme calibrate` over seeds 0-9,
/// docs/EXPERIMENTS.md) the likelihood scale lifts the joint 90% ellipsoid coverage of later
/// same-dynamics episodes from 0.19 to 0.51 pooled (0.04-1.00 per environment) and the
/// per-output 90% coverage from 0.38-0.73 to 0.63-0.96, while 0.10 of the other environments'
/// transitions fall inside; the memory's merge tests were measured and chosen without it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Calibration {
    /// No calibration (kappa = 1): the predictive as fitted.
    #[default]
    None,
    /// kappa = mean(m^2) / p: the maximum-likelihood scale of the Gaussian predictive on the
    /// held-out rows.
    Likelihood,
    /// kappa = median(m^2) / chi^2_p(0.5): the scale whose p-dimensional ellipsoids hold half
    /// of the held-out rows, robust to the few rows where a model is far off.
    Median,
}

impl Calibration {
    /// The setting's name, as in a config file (`none`, `likelihood`, `median`).
    pub fn name(self) -> &'static str {
        match self {
            Calibration::None => "none",
            Calibration::Likelihood => "likelihood",
            Calibration::Median => "median",
        }
    }

    /// The method a report draws against the uncalibrated predictive: the configured one, or
    /// [`Calibration::Likelihood`] when none is configured.
    pub fn shown(self) -> Self {
        if self == Calibration::None {
            Calibration::Likelihood
        } else {
            self
        }
    }
}

/// The rows of each of the two cross-fitting folds of a data set of `episodes` (lengths in rows,
/// in order): alternate episodes when there are two or more, else the first and second half of
/// the one episode. Errors when a fold would hold fewer than 2 rows.
pub fn folds(episodes: &[usize]) -> Result<[Vec<Range<usize>>; 2]> {
    let rows: usize = episodes.iter().sum();
    let mut out: [Vec<Range<usize>>; 2] = [Vec::new(), Vec::new()];
    if episodes.len() >= 2 {
        let mut start = 0;
        for (i, &n) in episodes.iter().enumerate() {
            out[i % 2].push(start..start + n);
            start += n;
        }
    } else {
        let half = rows / 2;
        out[0].push(0..half);
        out[1].push(half..rows);
    }
    let count = |f: &[Range<usize>]| f.iter().map(|r| r.len()).sum::<usize>();
    if out.iter().any(|f| count(f) < 2) {
        return Err(Error::config(
            "calibration",
            format!(
                "cross-fitting needs at least 2 rows in each fold, got {rows} rows in {} episode(s)",
                episodes.len()
            ),
        ));
    }
    Ok(out)
}

/// The rows of `data` in `ranges`, and the rest.
fn split(data: &Dataset, ranges: &[Range<usize>]) -> Result<(Dataset, Dataset)> {
    let (dx, dy) = (data.input_dim(), data.output_dim());
    let mut inside = vec![false; data.rows()];
    for r in ranges {
        inside[r.clone()].iter_mut().for_each(|v| *v = true);
    }
    let mut parts = [(Vec::new(), Vec::new()), (Vec::new(), Vec::new())];
    for (i, &is_in) in inside.iter().enumerate() {
        let (x, y) = &mut parts[usize::from(!is_in)];
        x.extend_from_slice(&data.inputs()[i * dx..(i + 1) * dx]);
        y.extend_from_slice(&data.targets()[i * dy..(i + 1) * dy]);
    }
    let [(xa, ya), (xb, yb)] = parts;
    Ok((Dataset::new(xa, ya, dx, dy)?, Dataset::new(xb, yb, dx, dy)?))
}

/// Two models trained on complementary parts of a data set, each with the part it did not see.
#[derive(Clone, Debug)]
pub struct CrossFit {
    /// Per fold: the held-out rows, and the model trained on the other rows.
    pub folds: [(Dataset, WorldModel); 2],
    /// Every held-out row's squared Mahalanobis distance under the uncalibrated model that did
    /// not see it (fold 0's rows first).
    pub scores: Vec<f64>,
}

impl CrossFit {
    /// Trains one model per fold of `folds(episodes)` on the other fold's rows. The fold
    /// models' seeds derive from `config.train.seed`.
    pub fn new(config: &ModelConfig, data: &Dataset, episodes: &[usize]) -> Result<Self> {
        let total: usize = episodes.iter().sum();
        crate::error::check_len("episode lengths (sum)", data.rows(), total)?;
        let [a, b] = folds(episodes)?;
        let fit_fold = |k: usize, ranges: &[Range<usize>]| -> Result<(Dataset, WorldModel)> {
            let (held, rest) = split(data, ranges)?;
            let mut cfg = config.clone();
            cfg.train.seed = fold_seed(config.train.seed, k);
            let (model, _) = WorldModel::fit(&cfg, &rest)?;
            Ok((held, model))
        };
        let folds = [fit_fold(0, &a)?, fit_fold(1, &b)?];
        let mut scores = Vec::with_capacity(data.rows());
        for (held, model) in &folds {
            scores.extend(model.row_mahalanobis(held.inputs(), held.targets())?);
        }
        Ok(Self { folds, scores })
    }

    /// kappa of `method` from the held-out scores of `p`-output rows (1 for
    /// [`Calibration::None`]).
    pub fn scale(&self, method: Calibration, p: usize) -> Result<f64> {
        scale_from_scores(&self.scores, p, method)
    }
}

/// The training seed of cross-fitting fold `k`'s model (trained on the other fold, `1 - k`) for
/// a model trained with `seed`: the model trained on fold j's rows gets `seed ^
/// (0x5eed_f01d_0001 + j)`.
fn fold_seed(seed: u64, k: usize) -> u64 {
    seed ^ (0x5eed_f01d_0001 + (1 - k) as u64)
}

/// kappa of `method` from squared Mahalanobis distances `scores` of p-dimensional rows.
pub fn scale_from_scores(scores: &[f64], p: usize, method: Calibration) -> Result<f64> {
    if method == Calibration::None {
        return Ok(1.0);
    }
    if scores.is_empty() || p == 0 {
        return Err(Error::config(
            "calibration",
            "no held-out rows to calibrate on",
        ));
    }
    if scores.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
        return Err(Error::non_finite("held-out Mahalanobis distance"));
    }
    let kappa = match method {
        Calibration::None => 1.0,
        Calibration::Likelihood => scores.iter().sum::<f64>() / (scores.len() * p) as f64,
        Calibration::Median => {
            let mut s = scores.to_vec();
            s.sort_by(f64::total_cmp);
            let n = s.len();
            let median = if n % 2 == 1 {
                s[n / 2]
            } else {
                0.5 * (s[n / 2 - 1] + s[n / 2])
            };
            median / chi2_quantile(0.5, p)
        }
    };
    // A fold model as good as exact on its held-out rows would give kappa = 0; the scale never
    // narrows the predictive below what was fitted to less than a millionth.
    Ok(kappa.max(1e-6))
}

impl WorldModel {
    /// [`WorldModel::fit`] followed by calibration on held-out rows: a [`CrossFit`] over
    /// `episodes` (the data's episodes' lengths in rows, in order; one entry for one contiguous
    /// episode) and kappa of `config.calibration`. Returns the calibrated model, its training
    /// report and the cross-fit (its fold models calibrated with the same kappa), or `None` for
    /// the cross-fit when calibration is off.
    pub fn fit_calibrated(
        config: &ModelConfig,
        data: &Dataset,
        episodes: &[usize],
    ) -> Result<(Self, TrainReport, Option<CrossFit>)> {
        let (mut model, report) = Self::fit(config, data)?;
        if config.calibration == Calibration::None {
            return Ok((model, report, None));
        }
        let mut cross = CrossFit::new(config, data, episodes)?;
        let kappa = cross.scale(config.calibration, data.output_dim())?;
        model.set_calibration_scale(kappa)?;
        for (_, m) in &mut cross.folds {
            m.set_calibration_scale(kappa)?;
        }
        Ok((model, report, Some(cross)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::synthetic::sample;

    #[test]
    #[allow(clippy::single_range_in_vec_init)] // a fold of one range is a Vec of one range
    fn folds_alternate_episodes_or_halve_one() -> Result<()> {
        assert_eq!(folds(&[10])?, [vec![0..5], vec![5..10]]);
        assert_eq!(folds(&[3, 4, 5])?, [vec![0..3, 7..12], vec![3..7]]);
        assert!(folds(&[3]).is_err(), "a fold of one row cannot be scored");
        assert!(folds(&[5, 1]).is_err());
        Ok(())
    }

    #[test]
    fn scales_follow_their_definitions() -> Result<()> {
        let scores = [1.0, 2.0, 9.0, 4.0];
        assert_eq!(scale_from_scores(&scores, 2, Calibration::None)?, 1.0);
        assert!((scale_from_scores(&scores, 2, Calibration::Likelihood)? - 2.0).abs() < 1e-12);
        let median = scale_from_scores(&scores, 2, Calibration::Median)?;
        assert!(
            (median - 3.0 / chi2_quantile(0.5, 2)).abs() < 1e-12,
            "{median}"
        );
        assert!(scale_from_scores(&[], 2, Calibration::Median).is_err());
        assert!(scale_from_scores(&[f64::NAN], 2, Calibration::Likelihood).is_err());
        Ok(())
    }

    fn small_config() -> ModelConfig {
        let mut cfg = ModelConfig::default();
        cfg.network.hidden_width = 16;
        cfg.train.max_epochs = 40;
        cfg.train.seed = 5;
        cfg
    }

    /// kappa scales every predictive covariance and nothing else: means, the joint density as
    /// a Gaussian of kappa times the joint covariance, the window likelihood, the Mahalanobis
    /// statistics, and a save/load round trip.
    #[test]
    fn kappa_scales_the_whole_predictive() -> Result<()> {
        let data = sample(200, 3);
        let (base, _) = WorldModel::fit(&small_config(), &data)?;
        let kappa = 2.5;
        let mut scaled = base.clone();
        scaled.set_calibration_scale(kappa)?;
        assert!(scaled.set_calibration_scale(0.0).is_err());
        let test = sample(6, 4);
        let (a, b) = (base.predict(test.inputs())?, scaled.predict(test.inputs())?);
        assert_eq!(a.mean, b.mean);
        for (x, y) in a
            .aleatoric
            .iter()
            .zip(&b.aleatoric)
            .chain(a.epistemic.iter().zip(&b.epistemic))
        {
            assert!((kappa * x - y).abs() <= 1e-12 * y.abs().max(1e-300));
        }
        // Joint log-density against the dense Gaussian of the scaled joint covariance.
        let joint = scaled.joint_predictive(test.inputs())?;
        let np = joint.mean.len();
        let cov = faer::Mat::from_fn(np, np, |i, j| joint.cov[i * np + j]);
        let llt = cov
            .llt(faer::Side::Lower)
            .map_err(|_| Error::non_finite("joint covariance"))?;
        let r = faer::Mat::from_fn(np, 1, |i, _| test.targets()[i] - joint.mean[i]);
        let w = faer::prelude::Solve::solve(&llt, &r);
        let quad: f64 = (0..np).map(|i| r[(i, 0)] * w[(i, 0)]).sum();
        let log_det: f64 = (0..np).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
        let want = -0.5 * (np as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad);
        let got = scaled.log_likelihood(test.inputs(), test.targets())?;
        assert!(
            (got - want).abs() < 1e-6 * want.abs().max(1.0),
            "{got} vs {want}"
        );
        // Mahalanobis statistics fall by kappa.
        let (ma, mb) = (
            base.row_mahalanobis(test.inputs(), test.targets())?,
            scaled.row_mahalanobis(test.inputs(), test.targets())?,
        );
        for (x, y) in ma.iter().zip(&mb) {
            assert!((x / kappa - y).abs() <= 1e-9 * x.abs().max(1e-12));
        }
        // Saved and loaded, kappa and every density come back.
        let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        scaled.save(dir.path())?;
        let loaded = WorldModel::load(dir.path())?;
        assert_eq!(loaded.calibration_scale(), kappa);
        assert_eq!(
            loaded
                .log_likelihood(test.inputs(), test.targets())?
                .to_bits(),
            got.to_bits()
        );
        Ok(())
    }

    /// On data the model represents well (the synthetic heteroskedastic system, 2000 rows),
    /// the cross-fitted scale stays near 1 and the calibrated intervals hold their nominal
    /// coverage on fresh data to within 0.04.
    #[test]
    fn calibration_keeps_a_calibrated_model_calibrated() -> Result<()> {
        let mut cfg = ModelConfig::default();
        cfg.train.seed = 3;
        for method in [Calibration::Likelihood, Calibration::Median] {
            cfg.calibration = method;
            let (model, _, cross) = WorldModel::fit_calibrated(&cfg, &sample(2000, 21), &[2000])?;
            assert!(cross.is_some());
            let kappa = model.calibration_scale();
            let e = model.evaluate(&sample(4000, 22))?;
            eprintln!(
                "{method:?}: kappa {kappa:.3}, coverage {:?}, ellipsoid {}",
                e.coverage, e.mahalanobis_coverage_90
            );
            assert!((0.7..1.4).contains(&kappa), "{method:?}: kappa {kappa}");
            for (level, nominal) in [("50", 0.5), ("90", 0.9), ("95", 0.95)] {
                for got in &e.coverage[level] {
                    assert!((got - nominal).abs() <= 0.04, "{method:?} {level}: {got}");
                }
            }
            assert!((e.mahalanobis_coverage_90 - 0.9).abs() <= 0.04);
        }
        Ok(())
    }
}
