//! Would a last layer that is affine in the action predict unseen episodes better
//! (docs/EXPERIMENTS.md, "A last layer affine in the action")? Per environment of each run
//! folder, the network of the environment's first 3 episodes (as the memory trains a block's),
//! and three Bayesian last layers on its features, all fitted on those rows with the network's
//! noise covariance and the evidence's prior precision:
//!
//! - `base`: the features phi(x) (the method's last layer);
//! - `small`: phi(x) and the products u_j * [the angle inputs, 1];
//! - `full`: phi(x) and the products u_j * phi(x);
//! - `affine`: phi(s, 0) and u_j * phi(s, 0), the features at the same state with no action: a
//!   model affine in the action, y = a(s) + B(s) u, on the network's features.
//!
//! Each is scored on the environment's later episodes and on the other environments: joint
//! 90% ellipsoid coverage, and the root mean square of the later rows' errors per output.
//!
//! `cargo run --release -p mneme --example affine_probe -- RUN_DIR...` (the arm's model input:
//! `[cos q2, cos q3, sin q2, sin q3, qd1, qd2, qd3, u1, u2, u3]`).

use std::path::Path;

mod common;

use anyhow::Result;
use common::{Fit, RunEpisodes, Study, fit_of};
use faer::Mat;
use mneme::model::blr::{Batch, BlrConfig, Posterior};
use mneme::model::{Dataset, WorldModel};

/// The angle inputs and the actions of the arm's model input.
const ANGLES: std::ops::Range<usize> = 0..4;
const ACTIONS: std::ops::Range<usize> = 7..10;

/// The last layer's features of `kind` at `data`'s rows, with the Cholesky factors of the
/// network's noise precisions (original units).
fn rows(model: &WorldModel, data: &Dataset, kind: &str) -> Result<(usize, Vec<f64>, Vec<f64>)> {
    let (phi, prec) = model.features_and_noise_precision(data.inputs())?;
    let (n, p, dx) = (data.rows(), data.output_dim(), data.input_dim());
    // The features at the same states with no action, for the affine kind.
    let mut resting = data.inputs().to_vec();
    for row in resting.chunks_exact_mut(dx) {
        row[ACTIONS].fill(0.0);
    }
    let (phi0, _) = model.features_and_noise_precision(&resting)?;
    let d0 = phi.len() / n;
    let mut out = Vec::new();
    for i in 0..n {
        let f = &phi[i * d0..(i + 1) * d0];
        let f0 = &phi0[i * d0..(i + 1) * d0];
        let x = &data.inputs()[i * dx..(i + 1) * dx];
        out.extend_from_slice(if kind == "affine" { f0 } else { f });
        for &u in &x[ACTIONS] {
            match kind {
                "small" => {
                    out.extend(x[ANGLES].iter().map(|a| u * a));
                    out.push(u);
                }
                "full" => out.extend(f.iter().map(|v| u * v)),
                "affine" => out.extend(f0.iter().map(|v| u * v)),
                _ => {}
            }
        }
    }
    let mut chol = Vec::with_capacity(n * p * p);
    for i in 0..n {
        let m = Mat::from_fn(p, p, |a, b| prec[i * p * p + a * p + b]);
        let l = m
            .llt(faer::Side::Lower)
            .map_err(|e| anyhow::anyhow!("noise precision of row {i}: {e:?}"))?;
        let l = l.L();
        for a in 0..p {
            for b in 0..p {
                chol.push(if b <= a { l[(a, b)] } else { 0.0 });
            }
        }
    }
    Ok((out.len() / n, out, chol))
}

/// How `post`'s predictive on the features of `kind` fits `data`.
fn score(post: &Posterior, model: &WorldModel, data: &Dataset, kind: &str) -> Result<Fit> {
    let (d, phi, chol) = rows(model, data, kind)?;
    let p = data.output_dim();
    let preds = post.predict(&Batch::new(d, p, &phi, &chol)?)?;
    fit_of(data.targets(), p, |i| {
        let pr = &preds[i];
        let cov = Mat::from_fn(p, p, |a, b| {
            pr.aleatoric[a * p + b] + pr.epistemic[a * p + b]
        });
        (pr.mean.clone(), cov)
    })
}

fn main() -> Result<()> {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(!dirs.is_empty(), "usage: affine_probe RUN_DIR...");
    let kinds = ["base", "small", "full", "affine"];
    // Pooled: [later rows, later inside, other rows, other inside, rmse ratio sums per output].
    let mut pooled = vec![vec![0.0; 4 + 6]; kinds.len()];
    let mut studies = 0.0;
    for dir in &dirs {
        let run = RunEpisodes::load(Path::new(dir))?;
        for env in run.envs() {
            let Some(Study {
                fit, later, other, ..
            }) = run.study(&env, 3)?
            else {
                continue;
            };
            let (model, _) = WorldModel::fit(&run.config.memory.model, &fit)?;
            let mut base_rmse = Vec::new();
            let mut line = format!("{dir} {env}");
            for (k, kind) in kinds.iter().enumerate() {
                let (d, phi, chol) = rows(&model, &fit, kind)?;
                let batch = Batch::new(d, fit.output_dim(), &phi, &chol)?;
                let post = Posterior::fit(&batch, fit.targets(), None, &BlrConfig::default())?;
                let later_fit = score(&post, &model, &later, kind)?;
                let (lc, rmse) = (later_fit.coverage, later_fit.rmse);
                let oc = score(&post, &model, &other, kind)?.coverage;
                if k == 0 {
                    base_rmse = rmse.clone();
                }
                let ratio: Vec<f64> = rmse.iter().zip(&base_rmse).map(|(a, b)| a / b).collect();
                let acc = &mut pooled[k];
                acc[0] += later.rows() as f64;
                acc[1] += lc * later.rows() as f64;
                acc[2] += other.rows() as f64;
                acc[3] += oc * other.rows() as f64;
                for (a, r) in acc[4..].iter_mut().zip(&ratio) {
                    *a += r;
                }
                line += &format!(
                    " | {kind} (d {d}, alpha {:.2e}) later {lc:.2} other {oc:.2} rmse/base [{}]",
                    post.alpha(),
                    ratio
                        .iter()
                        .map(|r| format!("{r:.2}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
            }
            studies += 1.0;
            println!("{line}");
        }
    }
    for (kind, acc) in kinds.iter().zip(&pooled) {
        println!(
            "pooled {kind}: later {:.2} other {:.2} mean rmse/base per output [{}]",
            acc[1] / acc[0],
            acc[3] / acc[2],
            acc[4..]
                .iter()
                .map(|r| format!("{:.2}", r / studies))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    Ok(())
}
