//! Is a Gaussian process of a block's rows calibrated on the environment's later episodes,
//! where the method's network is not (issue 14, item 2)? Per environment A of each run folder,
//! one process per output on A's first `K` episodes (`mneme::memory::GaussianProcesses`, the
//! merge test's kernel and evidence fit, every row: `max_rows` raised to the block's; `ITERS` in
//! the environment: the Adam steps), and
//! beside it the model the memory fits on the same rows (`memory.model` of the run).
//!
//! `cargo run --release -p mneme --example gp_calibration -- K RUN_DIR...` prints per study and
//! model the joint 90% ellipsoid coverage, the 90% coverage of each output and the NLL per row,
//! on A's later episodes and on the other environments' episodes.

mod common;

use anyhow::{Context, Result};
use common::{fit_of, model_fit, probe_args};
use faer::Mat;
use mneme::memory::{GaussianProcesses, SameFunctionSettings};
use mneme::model::Dataset;
use statrs::distribution::{ContinuousCDF, Normal};

/// Joint 90% coverage ([`fit_of`]), each output's 90% coverage and the NLL per row of `data`
/// under independent Gaussians per output with `mean` and `var`.
fn diagonal_fit(data: &Dataset, mean: &[f64], var: &[f64]) -> Result<(f64, Vec<f64>, f64)> {
    let p = data.output_dim();
    let n = data.rows();
    let joint = fit_of(data.targets(), p, |i| {
        let cov = Mat::from_fn(p, p, |a, b| if a == b { var[i * p + a] } else { 0.0 });
        (mean[i * p..(i + 1) * p].to_vec(), cov)
    })?;
    let z90 = Normal::standard().inverse_cdf(0.95);
    let (mut each, mut nll) = (vec![0usize; p], 0.0);
    for i in 0..n {
        for j in 0..p {
            let t = i * p + j;
            let z2 = (data.targets()[t] - mean[t]).powi(2) / var[t];
            each[j] += usize::from(z2.sqrt() <= z90);
            nll += 0.5 * (z2 + var[t].ln() + (2.0 * std::f64::consts::PI).ln());
        }
    }
    let share = |c: usize| c as f64 / n as f64;
    Ok((
        joint.coverage,
        each.into_iter().map(share).collect(),
        nll / n as f64,
    ))
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("gp_calibration")?;
    let iterations = match std::env::var("ITERS") {
        Ok(v) => v.parse().context("ITERS must be a count")?,
        Err(_) => SameFunctionSettings::default().iterations,
    };
    println!("dir env k model set joint90 per_output90 nll_per_row");
    for (dir, run) in &runs {
        for env in &run.envs() {
            let Some(study) = run.study(env, k)? else {
                continue;
            };
            let settings = SameFunctionSettings {
                max_rows: study.fit.rows(),
                iterations,
                ..SameFunctionSettings::default()
            };
            let gp = GaussianProcesses::fit(&study.fit, &settings)?;
            let Some((_, model)) = run.block(env, k)? else {
                continue;
            };
            for (set, data) in [("later", &study.later), ("other", &study.other)] {
                let (mean, var) = gp.predict(data.inputs())?;
                let (joint, each, nll) = diagonal_fit(data, &mean, &var)?;
                let each: Vec<String> = each.iter().map(|c| format!("{c:.2}")).collect();
                println!(
                    "{dir} {env} {k} gp {set} {joint:.2} {} {nll:.2}",
                    each.join(",")
                );
                let fit = model_fit(&model, data)?;
                println!("{dir} {env} {k} network {set} {:.2}", fit.coverage);
            }
        }
    }
    Ok(())
}
