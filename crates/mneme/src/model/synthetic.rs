//! Synthetic calibration: data with a known mean and a known input-dependent, correlated
//! covariance; the trained network must recover both (tolerances stated in the tests).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::config::ModelConfig;
use super::eval::{covariance_from_precision_chol, predict};
use super::train::{Dataset, train};
use super::workspace::Workspace;

/// The generating model: x in [-2, 2]^2, two outputs.
pub(crate) fn true_mean(x: &[f64]) -> [f64; 2] {
    [(1.5 * x[0]).sin() + 0.5 * x[1], 0.5 * x[0].cos() * x[1]]
}

/// Covariance `[[s1^2, rho s1 s2], [rho s1 s2, s2^2]]` with input-dependent scales and correlation.
pub(crate) fn true_cov(x: &[f64]) -> [f64; 4] {
    let s1 = 0.1 + 0.08 * (1.0 + x[0].sin());
    let s2 = 0.08 + 0.04 * x[1] * x[1];
    let rho = 0.8 * (0.8 * x[0]).tanh();
    [s1 * s1, rho * s1 * s2, rho * s1 * s2, s2 * s2]
}

pub(crate) fn sample(n: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let x = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
        let m = true_mean(&x);
        let s = true_cov(&x);
        let l11 = s[0].sqrt();
        let l21 = s[2] / l11;
        let l22 = (s[3] - l21 * l21).sqrt();
        let (e1, e2): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
        xs.extend_from_slice(&x);
        ys.extend_from_slice(&[m[0] + l11 * e1, m[1] + l21 * e1 + l22 * e2]);
    }
    Dataset::new(xs, ys, 2, 2).unwrap_or_else(|e| panic!("{e}"))
}

/// Gaussian NLL of `y` under a 2x2 covariance.
fn nll2(y: &[f64], m: &[f64], s: &[f64]) -> f64 {
    let det = s[0] * s[3] - s[1] * s[2];
    let (r0, r1) = (y[0] - m[0], y[1] - m[1]);
    let quad = (s[3] * r0 * r0 - 2.0 * s[1] * r0 * r1 + s[0] * r1 * r1) / det;
    0.5 * (2.0 * (2.0 * std::f64::consts::PI).ln() + det.ln() + quad)
}

/// KL(N(0, a) || N(0, b)) for 2x2 covariances.
fn kl2(a: &[f64], b: &[f64]) -> f64 {
    let det_b = b[0] * b[3] - b[1] * b[2];
    let det_a = a[0] * a[3] - a[1] * a[2];
    let tr = (b[3] * a[0] - 2.0 * b[1] * a[1] + b[0] * a[3]) / det_b;
    0.5 * (tr - 2.0 + (det_b / det_a).ln())
}

/// Calibration figures of a trained model on fresh test data.
#[derive(Debug)]
pub(crate) struct Calibration {
    /// RMSE of the predicted mean against the noise-free mean, over both outputs.
    pub mean_rmse_vs_true: f64,
    /// Average noise standard deviation, for scale.
    pub noise_sd: f64,
    /// Mean KL(true || predicted) of the covariance.
    pub mean_kl: f64,
    /// Mean relative Frobenius error of the covariance.
    pub mean_frob_rel: f64,
    /// Held-out NLL of the model minus that of the true model (nats per row).
    pub nll_gap: f64,
}

pub(crate) fn calibrate(cfg: &ModelConfig, n_train: usize, n_test: usize) -> Calibration {
    let data = sample(n_train, 11);
    let (net, report) = train(&data, cfg, |_| {}).unwrap_or_else(|e| panic!("{e}"));
    let test = sample(n_test, 12);
    let pred =
        predict(&net, test.inputs(), &mut Workspace::default()).unwrap_or_else(|e| panic!("{e}"));
    let (mut se, mut sd, mut kl, mut frob, mut gap) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut sigma = [0.0; 4];
    for i in 0..n_test {
        let x = &test.inputs()[2 * i..2 * i + 2];
        let y = &test.targets()[2 * i..2 * i + 2];
        let m = true_mean(x);
        let s = true_cov(x);
        let pm = &pred.mean[2 * i..2 * i + 2];
        covariance_from_precision_chol(&pred.precision_chol[3 * i..3 * i + 3], 2, &mut sigma);
        se += (pm[0] - m[0]).powi(2) + (pm[1] - m[1]).powi(2);
        sd += 0.5 * (s[0].sqrt() + s[3].sqrt());
        kl += kl2(&s, &sigma);
        let diff: f64 = (0..4).map(|k| (sigma[k] - s[k]).powi(2)).sum();
        let norm: f64 = s.iter().map(|v| v * v).sum();
        frob += (diff / norm).sqrt();
        gap += nll2(y, pm, &sigma) - nll2(y, &m, &s);
    }
    let nf = n_test as f64;
    let c = Calibration {
        mean_rmse_vs_true: (se / (2.0 * nf)).sqrt(),
        noise_sd: sd / nf,
        mean_kl: kl / nf,
        mean_frob_rel: frob / nf,
        nll_gap: gap / nf,
    };
    eprintln!(
        "calibration n_train={n_train}: {c:?}; epochs {} (best {})",
        report.epochs, report.best_epoch
    );
    c
}

/// Default settings but the large-data training step (batch 128, step 1e-3: the defaults are set
/// for the 100-1000 transitions of a memory block, and at 4000 rows they gave an NLL gap of
/// 0.083), 4000 training rows. Measured with seed 0: mean RMSE 0.020 against the
/// noise-free mean (noise sd 0.157), KL 0.010, relative Frobenius error 0.12, NLL gap 0.035
/// nats/row. The bounds leave room for platform rounding while still failing a model that
/// ignores the correlation (the true covariance with rho set to 0 has mean KL 0.175, computed by
/// quadrature) or the heteroskedasticity.
#[test]
fn recovers_mean_and_correlated_heteroskedastic_covariance() {
    let mut cfg = ModelConfig::default();
    cfg.train.batch_size = 128;
    cfg.train.learning_rate = 1e-3;
    let c = calibrate(&cfg, 4000, 4000);
    assert!(c.mean_rmse_vs_true < 0.2 * c.noise_sd, "{c:?}");
    assert!(c.mean_kl < 0.03, "{c:?}");
    assert!(c.mean_frob_rel < 0.2, "{c:?}");
    assert!(
        c.nll_gap < 0.06,
        "held-out NLL gap to the true model: {c:?}"
    );
}
