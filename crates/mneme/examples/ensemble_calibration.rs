//! Measures the calibration of an ensemble of world models (docs/EXPERIMENTS.md, "Ensembles of
//! feature networks"): per environment of each run folder, `M` models trained with different
//! seeds on the environment's first 3 episodes, their moment-matched Gaussian (mean of the
//! members' means; mean of their covariances plus the spread of their means) evaluated on the
//! later episodes and on the other environments: joint 90% ellipsoid and per-output 90% interval
//! coverage. With `--kappa`, every member's covariance is scaled by the likelihood kappa of one
//! model's two-fold cross-fit (`memory.model.calibration = "likelihood"`).
//!
//! `cargo run --release -p mneme --example ensemble_calibration -- M [--kappa] RUN_DIR...`
//! prints one line per environment study, then the coverages pooled over every study's rows.

use std::io::Write;

mod common;

use anyhow::{Result, bail};
use common::RunEpisodes;
use faer::linalg::solvers::Solve;
use mneme::model::{Calibration, CrossFit, Dataset, WorldModel};
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

/// Coverage of the moment-matched predictive of `models` on `data`: (joint 90% ellipsoid,
/// per-output central 90% intervals).
fn coverage(models: &[WorldModel], data: &Dataset) -> Result<(f64, Vec<f64>)> {
    let p = data.output_dim();
    let q90 = ChiSquared::new(p as f64)?.inverse_cdf(0.9);
    let z90 = Normal::standard().inverse_cdf(0.95);
    let preds = models
        .iter()
        .map(|m| m.predict(data.inputs()))
        .collect::<mneme::Result<Vec<_>>>()?;
    let m = models.len() as f64;
    let (mut inside, mut per) = (0usize, vec![0usize; p]);
    for i in 0..data.rows() {
        let mut mean = vec![0.0; p];
        for pr in &preds {
            for j in 0..p {
                mean[j] += pr.mean[i * p + j] / m;
            }
        }
        let mut cov = faer::Mat::<f64>::zeros(p, p);
        for pr in &preds {
            for a in 0..p {
                for b in 0..p {
                    let t = i * p * p + a * p + b;
                    let spread = (pr.mean[i * p + a] - mean[a]) * (pr.mean[i * p + b] - mean[b]);
                    cov[(a, b)] += (pr.aleatoric[t] + pr.epistemic[t] + spread) / m;
                }
            }
        }
        let r = faer::Mat::from_fn(p, 1, |j, _| data.targets()[i * p + j] - mean[j]);
        let llt = cov
            .llt(faer::Side::Lower)
            .map_err(|e| anyhow::anyhow!("row {i}: covariance not positive definite: {e:?}"))?;
        let solved = llt.solve(&r);
        let m2: f64 = (0..p).map(|j| r[(j, 0)] * solved[(j, 0)]).sum();
        if m2 <= q90 {
            inside += 1;
        }
        for j in 0..p {
            if (data.targets()[i * p + j] - mean[j]).abs() <= z90 * cov[(j, j)].sqrt() {
                per[j] += 1;
            }
        }
    }
    let n = data.rows() as f64;
    Ok((
        inside as f64 / n,
        per.iter().map(|&c| c as f64 / n).collect(),
    ))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(members) = args.first().and_then(|a| a.parse::<usize>().ok()) else {
        bail!("usage: ensemble_calibration M [--kappa] RUN_DIR...");
    };
    let kappa = args.iter().any(|a| a == "--kappa");
    let mut out = std::io::stdout().lock();
    // Pooled over studies: [rows, joint, per-output...] summed by rows, later then other.
    let mut pooled = [vec![0.0; 8], vec![0.0; 8]];
    let mut pool = |k: usize, rows: usize, joint: f64, per: &[f64]| {
        let acc = &mut pooled[k];
        acc[0] += rows as f64;
        acc[1] += rows as f64 * joint;
        for (a, v) in acc[2..].iter_mut().zip(per) {
            *a += rows as f64 * v;
        }
    };
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for dir in args[1..].iter().filter(|a| *a != "--kappa") {
        let run = RunEpisodes::load(std::path::Path::new(dir))?;
        let (config, episodes) = (&run.config, &run.episodes);
        for env in run.envs() {
            let (mine, other): (Vec<_>, Vec<_>) =
                episodes.iter().partition(|(e, _, _)| run.env_of(*e) == env);
            if mine.len() < 4 {
                continue;
            }
            let concat = |eps: &[&(usize, usize, Dataset)]| {
                Dataset::concat(&eps.iter().map(|e| &e.2).collect::<Vec<_>>())
            };
            let (Some(fit), Some(later), Some(other)) =
                (concat(&mine[..3])?, concat(&mine[3..])?, concat(&other)?)
            else {
                continue;
            };
            let model_config = &config.memory.model;
            let scale = if kappa {
                let lengths: Vec<usize> = mine[..3].iter().map(|e| e.2.rows()).collect();
                CrossFit::new(model_config, &fit, &lengths)?
                    .scale(Calibration::Likelihood, fit.output_dim())?
            } else {
                1.0
            };
            let mut models = Vec::with_capacity(members);
            for k in 0..members {
                let mut cfg = model_config.clone();
                cfg.train.seed = 1000 + k as u64;
                let (mut m, _) = WorldModel::fit(&cfg, &fit)?;
                m.set_calibration_scale(scale)?;
                models.push(m);
            }
            let (later_joint, later_per) = coverage(&models, &later)?;
            let (other_joint, other_per) = coverage(&models, &other)?;
            pool(0, later.rows(), later_joint, &later_per);
            pool(1, other.rows(), other_joint, &other_per);
            writeln!(
                out,
                "{} {env} kappa {scale:.2} later {later_joint:.2} [{}] other {other_joint:.2} [{}] rows {} {}",
                dir,
                fmt(&later_per),
                fmt(&other_per),
                later.rows(),
                other.rows()
            )?;
        }
    }
    let share = |acc: &[f64]| -> Vec<f64> { acc[1..].iter().map(|v| v / acc[0]).collect() };
    let (later, other) = (share(&pooled[0]), share(&pooled[1]));
    writeln!(
        out,
        "pooled later {:.2} [{}] other {:.2} [{}]",
        later[0],
        fmt(&later[1..]),
        other[0],
        fmt(&other[1..])
    )?;
    Ok(())
}
