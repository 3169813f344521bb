//! Measures a distance-aware predictive (docs/EXPERIMENTS.md, "A distance-aware error term"):
//! per environment of each run folder, the model the memory fits on the environment's first `K`
//! episodes, its predictive covariance C(x) widened to kappa C(x) + a v(x) S_y, where
//!
//! - v(x) in [0, 1] is the posterior variance of a unit Gaussian process with a squared
//!   exponential kernel of length `l` over the z-scored inputs of the block's rows (0 on the
//!   data, 1 far from it): how far x lies from what the block has seen;
//! - S_y is the covariance of the block's targets: far from the data the predictive tends to
//!   kappa C + a S_y, the spread of what the block has seen;
//! - kappa, a and l (all dimensionless) maximise the held-out likelihood of the two-fold
//!   cross-fit of the block (`mneme::model::CrossFit`: alternate episodes, or the halves of one
//!   episode), each fold model with its own v(x) from its own training rows;
//!
//! evaluated on the later episodes of the environment and on the other environments: joint 90%
//! ellipsoid and per-output 90% interval coverage, and the same for kappa alone (a = 0).
//!
//! `cargo run --release -p mneme --example distance_calibration -- K RUN_DIR...`; with
//! `MODEL_TOML=FILE` set, the block models use that model config (a `[memory.model]` table's
//! contents) instead of the runs' own.

use std::io::Write;

mod common;

use anyhow::{Context, Result};
use common::{Study, probe_args};
use faer::Mat;
use faer::linalg::solvers::Solve;
use mneme::model::{CrossFit, Dataset, Normalizer, WorldModel, WorldPredictions, folds};
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

/// The nugget of the unit process, relative to its unit prior variance.
const NUGGET: f64 = 1e-3;

/// The unit process's posterior variance at `query` given `train` (both n x d, original units,
/// z-scored with `z`'s input statistics), for length `l`.
fn gp_variance(train: &[f64], query: &[f64], d: usize, z: &Normalizer, l: f64) -> Result<Vec<f64>> {
    let norm = |x: &[f64]| -> Vec<f64> {
        x.chunks(d)
            .flat_map(|r| {
                r.iter()
                    .enumerate()
                    .map(|(j, v)| (v - z.x_mean[j]) / z.x_std[j])
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let (t, q) = (norm(train), norm(query));
    let (n, m) = (t.len() / d, q.len() / d);
    let k = |a: &[f64], b: &[f64]| {
        let s: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
        (-0.5 * s / (l * l)).exp()
    };
    let kk = Mat::from_fn(n, n, |i, j| {
        k(&t[i * d..(i + 1) * d], &t[j * d..(j + 1) * d]) + if i == j { NUGGET } else { 0.0 }
    });
    let llt = kk
        .llt(faer::Side::Lower)
        .map_err(|e| anyhow::anyhow!("kernel matrix: {e:?}"))?;
    let kq = Mat::from_fn(n, m, |i, j| {
        k(&t[i * d..(i + 1) * d], &q[j * d..(j + 1) * d])
    });
    let sol = llt.solve(&kq);
    Ok((0..m)
        .map(|j| {
            let s: f64 = (0..n).map(|i| kq[(i, j)] * sol[(i, j)]).sum();
            (1.0 - s).clamp(0.0, 1.0)
        })
        .collect())
}

/// The covariance of `y` (n x p), row-major p x p.
fn target_cov(y: &[f64], p: usize) -> Vec<f64> {
    let n = (y.len() / p) as f64;
    let mean: Vec<f64> = (0..p)
        .map(|j| y.iter().skip(j).step_by(p).sum::<f64>() / n)
        .collect();
    let mut c = vec![0.0; p * p];
    for r in y.chunks(p) {
        for a in 0..p {
            for b in 0..p {
                c[a * p + b] += (r[a] - mean[a]) * (r[b] - mean[b]) / n;
            }
        }
    }
    c
}

/// Row i's widened covariance kappa C + a v S_y and residual.
fn row(
    pred: &WorldPredictions,
    y: &[f64],
    v: &[f64],
    sy: &[f64],
    i: usize,
    kappa: f64,
    a: f64,
) -> (Mat<f64>, Vec<f64>) {
    let p = pred.output_dim;
    let cov = Mat::from_fn(p, p, |r, c| {
        let t = i * p * p + r * p + c;
        kappa * (pred.aleatoric[t] + pred.epistemic[t]) + a * v[i] * sy[r * p + c]
    });
    let res = (0..p)
        .map(|j| y[i * p + j] - pred.mean[i * p + j])
        .collect();
    (cov, res)
}

/// Sum of Gaussian log densities (without the constant) of `pred`'s rows widened as in [`row`].
fn log_lik(pred: &WorldPredictions, y: &[f64], v: &[f64], sy: &[f64], kappa: f64, a: f64) -> f64 {
    let mut total = 0.0;
    for i in 0..pred.rows {
        let (cov, r) = row(pred, y, v, sy, i, kappa, a);
        let Ok(llt) = cov.llt(faer::Side::Lower) else {
            return f64::NEG_INFINITY;
        };
        let l = llt.L();
        let logdet: f64 = (0..r.len()).map(|j| l[(j, j)].ln()).sum::<f64>() * 2.0;
        let rm = Mat::from_fn(r.len(), 1, |j, _| r[j]);
        let s = llt.solve(&rm);
        let m2: f64 = (0..r.len()).map(|j| r[j] * s[(j, 0)]).sum();
        total += -0.5 * (m2 + logdet);
    }
    total
}

/// (joint 90% ellipsoid coverage, per-output 90% coverage).
fn coverage(
    pred: &WorldPredictions,
    y: &[f64],
    v: &[f64],
    sy: &[f64],
    kappa: f64,
    a: f64,
) -> Result<(f64, Vec<f64>)> {
    let p = pred.output_dim;
    let q90 = ChiSquared::new(p as f64)?.inverse_cdf(0.9);
    let z90 = Normal::standard().inverse_cdf(0.95);
    let (mut inside, mut per) = (0usize, vec![0usize; p]);
    for i in 0..pred.rows {
        let (cov, r) = row(pred, y, v, sy, i, kappa, a);
        let llt = cov
            .llt(faer::Side::Lower)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let rm = Mat::from_fn(p, 1, |j, _| r[j]);
        let s = llt.solve(&rm);
        let m2: f64 = (0..p).map(|j| r[j] * s[(j, 0)]).sum();
        inside += usize::from(m2 <= q90);
        for j in 0..p {
            per[j] += usize::from(r[j].abs() <= z90 * cov[(j, j)].sqrt());
        }
    }
    let n = pred.rows as f64;
    Ok((
        inside as f64 / n,
        per.iter().map(|&c| c as f64 / n).collect(),
    ))
}

/// The inputs of `data`'s rows in `ranges`.
fn inputs_in(data: &Dataset, ranges: &[std::ops::Range<usize>]) -> Vec<f64> {
    let dx = data.input_dim();
    ranges
        .iter()
        .flat_map(|r| data.inputs()[r.start * dx..r.end * dx].iter().copied())
        .collect()
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("distance_calibration")?;
    let override_config = match std::env::var("MODEL_TOML") {
        Ok(path) => Some(mneme::model::ModelConfig::from_toml(
            &std::fs::read_to_string(&path).with_context(|| path.clone())?,
            &path,
        )?),
        Err(_) => None,
    };
    let lengths_grid = [0.5, 1.0, 2.0, 4.0, 8.0];
    let kappas: Vec<f64> = (0..25).map(|i| 10f64.powf(-1.0 + i as f64 / 8.0)).collect();
    let amps: Vec<f64> = std::iter::once(0.0)
        .chain((0..25).map(|i| 10f64.powf(-4.0 + i as f64 / 6.0)))
        .collect();
    let mut out = std::io::stdout().lock();
    // Pooled over studies, by rows: [rows, joint, per-output...] for later/other x kappa/full.
    let mut pooled = vec![vec![0.0; 8]; 4];
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for (dir, run) in &runs {
        let model_config = override_config.as_ref().unwrap_or(&run.config.memory.model);
        for env in run.envs() {
            let Some(Study {
                fit,
                lengths,
                later,
                other,
            }) = run.study(&env, k)?
            else {
                continue;
            };
            let (dx, p) = (fit.input_dim(), fit.output_dim());
            let z = Normalizer::fit(fit.inputs(), dx, fit.targets(), p);
            let sy = target_cov(fit.targets(), p);
            // The block's cross-fit, as `memory.model.calibration` fits it; each fold model's
            // v(x) from the rows it was trained on (the other fold's).
            let cross = CrossFit::new(model_config, &fit, &lengths)?;
            let fr = folds(&lengths)?;
            let mut fold_data = Vec::new();
            for (f, (held, m)) in cross.folds.iter().enumerate() {
                let trained_on = inputs_in(&fit, &fr[1 - f]);
                let pred = m.predict(held.inputs())?;
                let vs: Vec<Vec<f64>> = lengths_grid
                    .iter()
                    .map(|&l| gp_variance(&trained_on, held.inputs(), dx, &z, l))
                    .collect::<Result<_>>()?;
                fold_data.push((pred, held.targets().to_vec(), vs));
            }
            let score = |li: usize, kappa: f64, a: f64| -> f64 {
                fold_data
                    .iter()
                    .map(|(pred, y, vs)| log_lik(pred, y, &vs[li], &sy, kappa, a))
                    .sum()
            };
            let best = |amps: &[f64]| {
                let mut best = (f64::NEG_INFINITY, 0, 1.0, 0.0);
                for li in 0..lengths_grid.len() {
                    for &kappa in &kappas {
                        for &a in amps {
                            let s = score(li, kappa, a);
                            if s > best.0 {
                                best = (s, li, kappa, a);
                            }
                        }
                    }
                }
                best
            };
            let (_, li, kappa, a) = best(&amps);
            let (_, _, kappa0, _) = best(&[0.0]);
            let l = lengths_grid[li];
            let (model, _) = WorldModel::fit(model_config, &fit)?;
            let mut line =
                format!("{dir} {env} l {l} kappa {kappa:.2} a {a:.4} (kappa alone {kappa0:.2})");
            for (slot, data) in [(0, &later), (2, &other)] {
                let pred = model.predict(data.inputs())?;
                let v = gp_variance(fit.inputs(), data.inputs(), dx, &z, l)?;
                let vmed = {
                    let mut s = v.clone();
                    s.sort_by(f64::total_cmp);
                    s[s.len() / 2]
                };
                for (off, (kp, am)) in [(kappa0, 0.0), (kappa, a)].into_iter().enumerate() {
                    let (joint, per) = coverage(&pred, data.targets(), &v, &sy, kp, am)?;
                    let acc = &mut pooled[slot + off];
                    let n = data.rows() as f64;
                    acc[0] += n;
                    acc[1] += n * joint;
                    for (s, q) in acc[2..].iter_mut().zip(&per) {
                        *s += n * q;
                    }
                    line += &format!(
                        " | {}{} {joint:.2} [{}]",
                        if slot == 0 { "later" } else { "other" },
                        if off == 0 { "/kappa" } else { "/dist" },
                        fmt(&per)
                    );
                }
                line += &format!(" v~{vmed:.2}");
            }
            writeln!(out, "{line}")?;
        }
    }
    for (name, acc) in ["later/kappa", "later/dist", "other/kappa", "other/dist"]
        .iter()
        .zip(&pooled)
    {
        let share: Vec<f64> = acc[1..].iter().map(|v| v / acc[0]).collect();
        writeln!(
            out,
            "pooled {name} {:.2} [{}] rows {}",
            share[0],
            fmt(&share[1..]),
            acc[0]
        )?;
    }
    Ok(())
}
