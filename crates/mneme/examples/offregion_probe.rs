//! Coverage off the training region when the features are the trained network's own
//! (docs/EXPERIMENTS.md, "Off the training region"): y = 0.8 x + noise of standard deviation
//! 0.05 exp(0.5 x), 1500 training rows with x in [-1, 1], the default network; scored on 4000
//! rows with x in [1, 1.5] (`off`) and 4000 fresh rows in [-1, 1] (`in`), uncalibrated, with
//! the two-fold likelihood scale (`memory.model.calibration = "likelihood"`) and with the same
//! scale from a K-fold cross-fit. Five seeds (data and network).
//!
//! `cargo run --release -p mneme --example offregion_probe -- K` prints one line per seed: the
//! central 50/90/95% coverage of each predictive, and each kappa.

use anyhow::{Context, Result};
use mneme::model::{Calibration, CrossFit, Dataset, ModelConfig, WorldModel, scale_from_scores};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

fn sample(n: usize, lo: f64, hi: f64, seed: u64) -> Result<Dataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<f64> = (0..n).map(|_| rng.random_range(lo..hi)).collect();
    let y = x
        .iter()
        .map(|&v| 0.8 * v + 0.05 * (0.5 * v).exp() * rng.sample::<f64, _>(StandardNormal))
        .collect();
    Ok(Dataset::new(x, y, 1, 1)?)
}

fn coverage(m: &WorldModel, d: &Dataset) -> Result<String> {
    let e = m.evaluate(d)?;
    let c = |l: &str| e.coverage[l][0];
    Ok(format!("{:.3} {:.3} {:.3}", c("50"), c("90"), c("95")))
}

/// The likelihood kappa of a `k`-fold cross-fit over contiguous blocks of rows.
fn k_fold_kappa(cfg: &ModelConfig, data: &Dataset, k: usize, seed: u64) -> Result<f64> {
    let n = data.rows();
    let mut scores = Vec::new();
    for f in 0..k {
        let (a, b) = (f * n / k, (f + 1) * n / k);
        let held = data.slice_rows(a..b)?;
        let rest = Dataset::concat(&[&data.slice_rows(0..a)?, &data.slice_rows(b..n)?])?
            .context("empty fold")?;
        let mut c = cfg.clone();
        c.train.seed = seed.wrapping_mul(31).wrapping_add(f as u64);
        let (m, _) = WorldModel::fit(&c, &rest)?;
        scores.extend(m.row_mahalanobis(held.inputs(), held.targets())?);
    }
    Ok(scale_from_scores(&scores, 1, Calibration::Likelihood)?)
}

fn main() -> Result<()> {
    let k: usize = std::env::args()
        .nth(1)
        .context("usage: offregion_probe K")?
        .parse()
        .context("K must be a count of folds")?;
    println!("seed | none: off / in | 2-fold kappa: off / in | {k}-fold kappa: off / in");
    for s in 0..5u64 {
        let mut cfg = ModelConfig::default();
        cfg.train.seed = 7 + s;
        let data = sample(1500, -1.0, 1.0, 100 + s)?;
        let (off, inside) = (
            sample(4000, 1.0, 1.5, 200 + s)?,
            sample(4000, -1.0, 1.0, 300 + s)?,
        );
        let (mut model, _) = WorldModel::fit(&cfg, &data)?;
        let mut line = format!(
            "{s} | {} / {}",
            coverage(&model, &off)?,
            coverage(&model, &inside)?
        );
        let two = CrossFit::new(&cfg, &data, &[data.rows()])?.scale(Calibration::Likelihood, 1)?;
        for kappa in [two, k_fold_kappa(&cfg, &data, k, 1000 + s)?] {
            model.set_calibration_scale(kappa)?;
            line += &format!(
                " | {kappa:.3}: {} / {}",
                coverage(&model, &off)?,
                coverage(&model, &inside)?
            );
        }
        println!("{line}");
    }
    Ok(())
}
