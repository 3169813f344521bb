//! Measures the block's predictive on the candidate's rows inside the block's data
//! (docs/EXPERIMENTS.md, "Does pooling help prediction, does a code help, and the predictive
//! where the block has data"): per environment of each
//! run folder, a block of its first `K` episodes (fitted as the memory fits blocks) against up
//! to 3 later episodes of the environment and the first 2 of every other environment. A
//! candidate row is in the block's support when the distance of its input to the nearest block
//! input, each input column divided by its standard deviation over the block's rows, is at most
//! the `Q`-quantile (environment `Q`, default 0.9) of the block rows' own nearest-neighbour
//! distances (each row left out); both are ratios, with no unit.
//!
//! `cargo run --release -p mneme --example support_probe -- K RUN_DIR...` prints one line per
//! pair: the folder, the block's environment, K, the candidate's environment, whether they are
//! the same, the candidate's rows, its rows in support, the joint 90% ellipsoid's coverage of
//! those and of the others, and the mean of r^T C^-1 r / p over those and over the others.

mod common;

use anyhow::{Context, Result};
use common::{model_fit, probe_args, quantile};
use mneme::model::Dataset;

/// Each input column's standard deviation over `d`'s rows (1 where it is 0).
fn column_sd(d: &Dataset) -> Vec<f64> {
    let (n, dx) = (d.rows(), d.input_dim());
    (0..dx)
        .map(|j| {
            let col: Vec<f64> = (0..n).map(|i| d.inputs()[i * dx + j]).collect();
            let m = col.iter().sum::<f64>() / n as f64;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
            if v > 0.0 { v.sqrt() } else { 1.0 }
        })
        .collect()
}

/// The scaled distance from `x` to the nearest row of `block` other than row `skip`.
fn nearest(x: &[f64], block: &Dataset, sd: &[f64], skip: Option<usize>) -> f64 {
    let dx = block.input_dim();
    (0..block.rows())
        .filter(|i| Some(*i) != skip)
        .map(|i| {
            let row = &block.inputs()[i * dx..(i + 1) * dx];
            row.iter()
                .zip(x)
                .zip(sd)
                .map(|((a, b), s)| ((a - b) / s).powi(2))
                .sum::<f64>()
        })
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("support_probe")?;
    let q: f64 = std::env::var("Q")
        .map_or(Ok(0.9), |v| v.parse())
        .context("Q")?;
    println!("dir env k cand same n n_in cov_in cov_out m2p_in m2p_out");
    for (dir, run) in &runs {
        for env in &run.envs() {
            let Some((block, model)) = run.block(env, k)? else {
                continue;
            };
            let sd = column_sd(&block);
            let dx = block.input_dim();
            let mut own: Vec<f64> = (0..block.rows())
                .map(|i| nearest(&block.inputs()[i * dx..(i + 1) * dx], &block, &sd, Some(i)))
                .collect();
            let radius = quantile(&mut own, q);
            for (e, _, c) in run.candidates(env, k, 3, 2) {
                let fit = model_fit(&model, c)?;
                let p = c.output_dim() as f64;
                let q90 = statrs::distribution::ContinuousCDF::inverse_cdf(
                    &statrs::distribution::ChiSquared::new(p)?,
                    0.9,
                );
                let (mut n_in, mut cov, mut m2) = ([0usize; 2], [0usize; 2], [0.0f64; 2]);
                for i in 0..c.rows() {
                    let x = &c.inputs()[i * dx..(i + 1) * dx];
                    let s = usize::from(nearest(x, &block, &sd, None) > radius);
                    n_in[s] += 1;
                    cov[s] += usize::from(fit.m2[i] <= q90);
                    m2[s] += fit.m2[i] / p;
                }
                let share = |a: usize, b: usize| {
                    if b == 0 {
                        f64::NAN
                    } else {
                        a as f64 / b as f64
                    }
                };
                println!(
                    "{dir} {env} {k} {} {} {} {} {:.2} {:.2} {:.2} {:.2}",
                    run.env_of(*e),
                    run.env_of(*e) == env.as_str(),
                    c.rows(),
                    n_in[0],
                    share(cov[0], n_in[0]),
                    share(cov[1], n_in[1]),
                    m2[0] / n_in[0] as f64,
                    m2[1] / n_in[1] as f64,
                );
            }
        }
    }
    Ok(())
}
