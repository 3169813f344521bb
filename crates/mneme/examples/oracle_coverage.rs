//! How much of the other environments' coverage comes from the predictive's width alone
//! (docs/EXPERIMENTS.md, "The other environments' coverage with the true mean"): per
//! environment A of each run folder, the model of A's first 3 episodes with the likelihood
//! calibration (`memory.model.calibration = "likelihood"`), and on every transition of the
//! other environments the joint 90% ellipsoid coverage of
//!
//! - the model itself (mean and covariance as fitted and calibrated), and
//! - its covariance around the *true* mean of A: the simulator of environment A stepped from
//!   the transition's state with its action, so that only the physical difference between the
//!   environments at that state and action is left to fall outside.
//!
//! The second is what a model exactly right in A with today's calibrated width would let in.
//! The later episodes of A, for reference, are covered with the model's own mean.
//!
//! `cargo run --release -p mneme --example oracle_coverage -- RUN_DIR...`

use std::collections::HashMap;
use std::path::Path;

mod common;

use anyhow::{Context, Result};
use common::{RunEpisodes, mahalanobis2, quantile};
use faer::Mat;
use mneme::env::Simulator;
use mneme::env::arm::{Arm3, ArmConfig, Variant};
use mneme::model::{Calibration, Dataset, WorldModel};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The squared Mahalanobis distance of `r` under the p x p covariance at row `i` of `cov`
/// (n x p x p).
fn m2(cov: &[f64], i: usize, r: &[f64]) -> Result<f64> {
    let p = r.len();
    mahalanobis2(&Mat::from_fn(p, p, |a, b| cov[i * p * p + a * p + b]), r)
}

fn main() -> Result<()> {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(!dirs.is_empty(), "usage: oracle_coverage RUN_DIR...");
    let (mut pooled_model, mut pooled_true, mut pooled_later, mut rows_other, mut rows_later) =
        (0.0, 0.0, 0.0, 0usize, 0usize);
    for dir in &dirs {
        let run = RunEpisodes::load(Path::new(dir))?;
        let steps = mneme::report::read_steps_csv(&Path::new(dir).join(mneme::report::STEPS_FILE))?;
        let by_step: HashMap<(usize, usize), &mneme::report::StepRecord> = steps
            .steps
            .iter()
            .map(|s| ((s.episode, s.step), s))
            .collect();
        let mut cfg = run.config.memory.model.clone();
        cfg.calibration = Calibration::Likelihood;
        for env in run.envs() {
            let mine = run.of_env(&env);
            if mine.len() < 4 {
                continue;
            }
            let parts: Vec<&Dataset> = mine[..3].iter().map(|e| &e.2).collect();
            let fit = Dataset::concat(&parts)?.context("empty block")?;
            let lengths: Vec<usize> = parts.iter().map(|d| d.rows()).collect();
            let (model, _, _) = WorldModel::fit_calibrated(&cfg, &fit, &lengths)?;
            let variant: Variant = env.parse()?;
            let sim = Arm3::new(ArmConfig {
                variant,
                ..run.config.arm.clone()
            })?;
            let q90 = ChiSquared::new(fit.output_dim() as f64)?.inverse_cdf(0.9);
            let p = fit.output_dim();
            let (mut in_model, mut in_true, mut n_other) = (0usize, 0usize, 0usize);
            // Squared distances over the 90% radius: the later rows' under the model's mean,
            // the other rows' under the true mean.
            let (mut later, mut other_true) = (Vec::new(), Vec::new());
            let mut next = vec![0.0; p];
            for (e, _, data) in run
                .episodes
                .iter()
                .filter(|(e, _, _)| run.env_of(*e) != env)
            {
                let pred = model.predict(data.inputs())?;
                let cov: Vec<f64> = pred
                    .aleatoric
                    .iter()
                    .zip(&pred.epistemic)
                    .map(|(a, b)| a + b)
                    .collect();
                for t in 0..data.rows() {
                    let step = by_step
                        .get(&(*e, t))
                        .with_context(|| format!("{dir}: no step {t} of episode {e}"))?;
                    let y = &data.targets()[t * p..(t + 1) * p];
                    sim.transition(&step.state, &step.action, &mut next)?;
                    let truth: Vec<f64> =
                        next.iter().zip(&step.state).map(|(a, b)| a - b).collect();
                    let r_model: Vec<f64> = (0..p).map(|j| y[j] - pred.mean[t * p + j]).collect();
                    let r_true: Vec<f64> = (0..p).map(|j| y[j] - truth[j]).collect();
                    in_model += usize::from(m2(&cov, t, &r_model)? <= q90);
                    let d = m2(&cov, t, &r_true)?;
                    in_true += usize::from(d <= q90);
                    other_true.push(d / q90);
                    n_other += 1;
                }
            }
            // The check that steps and rows line up: A's own rows are A's simulator's steps.
            let (mut in_later, mut n_later, mut misfit) = (0usize, 0usize, 0.0f64);
            for (e, _, data) in &mine[3..] {
                let pred = model.predict(data.inputs())?;
                for t in 0..data.rows() {
                    let step = by_step
                        .get(&(*e, t))
                        .with_context(|| format!("{dir}: no step {t} of episode {e}"))?;
                    sim.transition(&step.state, &step.action, &mut next)?;
                    for j in 0..p {
                        let truth = next[j] - step.state[j];
                        misfit = misfit.max((data.targets()[t * p + j] - truth).abs());
                    }
                    let cov: Vec<f64> = (0..p * p)
                        .map(|k| pred.aleatoric[t * p * p + k] + pred.epistemic[t * p * p + k])
                        .collect();
                    let r: Vec<f64> = (0..p)
                        .map(|j| data.targets()[t * p + j] - pred.mean[t * p + j])
                        .collect();
                    let d = m2(&cov, 0, &r)?;
                    in_later += usize::from(d <= q90);
                    later.push(d / q90);
                    n_later += 1;
                }
            }
            let share = |k: usize, n: usize| k as f64 / n.max(1) as f64;
            // The width factor at which the later rows reach 0.80 coverage, and at which the
            // other rows reach 0.10 around the true mean: the first above the second means no
            // scale of this covariance meets both.
            let needed = quantile(&mut later, 0.8) / quantile(&mut other_true, 0.1);
            println!(
                "{dir} {env} kappa {:.2} later {:.2} other: model {:.2}, true mean {:.2} ({n_other} rows; simulator misfit on A's rows {misfit:.1e}); width for later 0.80 over width for other 0.10: {needed:.2}",
                model.calibration_scale(),
                share(in_later, n_later),
                share(in_model, n_other),
                share(in_true, n_other)
            );
            pooled_model += in_model as f64;
            pooled_true += in_true as f64;
            pooled_later += in_later as f64;
            rows_other += n_other;
            rows_later += n_later;
        }
    }
    println!(
        "pooled later {:.2} ({rows_later} rows) other: model {:.2}, true mean {:.2} ({rows_other} rows)",
        pooled_later / rows_later.max(1) as f64,
        pooled_model / rows_other.max(1) as f64,
        pooled_true / rows_other.max(1) as f64
    );
    Ok(())
}
