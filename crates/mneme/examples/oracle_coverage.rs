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
use common::{RunEpisodes, Study, fit_of, predictive_row, quantile};
use mneme::env::Simulator;
use mneme::env::arm::{Arm3, ArmConfig, Variant};
use mneme::model::{Calibration, WorldModel};
use mneme::report::StepRecord;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Episode `e`'s true displacements (n x p, `rows` rows) under `sim`: the simulator stepped
/// from each recorded state with its action.
fn true_displacements(
    sim: &Arm3,
    steps: &HashMap<(usize, usize), &StepRecord>,
    e: usize,
    rows: usize,
) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for t in 0..rows {
        let step = steps
            .get(&(e, t))
            .with_context(|| format!("no step {t} of episode {e}"))?;
        let mut next = vec![0.0; step.state.len()];
        sim.transition(&step.state, &step.action, &mut next)?;
        out.extend(next.iter().zip(&step.state).map(|(a, b)| a - b));
    }
    Ok(out)
}

fn main() -> Result<()> {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(!dirs.is_empty(), "usage: oracle_coverage RUN_DIR...");
    let (mut pooled_model, mut pooled_true, mut pooled_later, mut rows_other, mut rows_later) =
        (0.0, 0.0, 0.0, 0usize, 0usize);
    for dir in &dirs {
        let run = RunEpisodes::load(Path::new(dir))?;
        let steps = mneme::report::read_steps_csv(&Path::new(dir).join(mneme::report::STEPS_FILE))?;
        let by_step: HashMap<(usize, usize), &StepRecord> = steps
            .steps
            .iter()
            .map(|s| ((s.episode, s.step), s))
            .collect();
        let mut cfg = run.config.memory.model.clone();
        cfg.calibration = Calibration::Likelihood;
        for env in run.envs() {
            let Some(Study { fit, lengths, .. }) = run.study(&env, 3)? else {
                continue;
            };
            let (model, _, _) = WorldModel::fit_calibrated(&cfg, &fit, &lengths)?;
            let variant: Variant = env.parse()?;
            let sim = Arm3::new(ArmConfig {
                variant,
                ..run.config.arm.clone()
            })?;
            let p = fit.output_dim();
            let q90 = ChiSquared::new(p as f64)?.inverse_cdf(0.9);
            let inside = |m2: &[f64]| m2.iter().filter(|&&d| d <= q90).count();
            // Squared distances: the later rows' under the model's mean, the other rows' under
            // the model's and under the true mean.
            let (mut later, mut other_model, mut other_true) = (Vec::new(), Vec::new(), Vec::new());
            for (e, _, data) in run
                .episodes
                .iter()
                .filter(|(e, _, _)| run.env_of(*e) != env)
            {
                let pred = model.predict(data.inputs())?;
                let truth = true_displacements(&sim, &by_step, *e, data.rows())?;
                let y = data.targets();
                other_model.extend(fit_of(y, p, |t| predictive_row(&pred, t))?.m2);
                let around_truth = fit_of(y, p, |t| {
                    (
                        truth[t * p..(t + 1) * p].to_vec(),
                        predictive_row(&pred, t).1,
                    )
                })?;
                other_true.extend(around_truth.m2);
            }
            // The check that steps and rows line up: A's own rows are A's simulator's steps.
            let mut misfit = 0.0f64;
            for (e, _, data) in &run.of_env(&env)[3..] {
                let truth = true_displacements(&sim, &by_step, *e, data.rows())?;
                for (y, t) in data.targets().iter().zip(&truth) {
                    misfit = misfit.max((y - t).abs());
                }
                let pred = model.predict(data.inputs())?;
                later.extend(fit_of(data.targets(), p, |t| predictive_row(&pred, t))?.m2);
            }
            let (in_later, in_model, in_true) =
                (inside(&later), inside(&other_model), inside(&other_true));
            let (n_later, n_other) = (later.len(), other_model.len());
            let share = |k: f64, n: usize| k / n.max(1) as f64;
            // The width factor at which the later rows reach 0.80 coverage, and at which the
            // other rows reach 0.10 around the true mean: the first above the second means no
            // scale of this covariance meets both.
            let needed = quantile(&mut later, 0.8) / quantile(&mut other_true, 0.1);
            let (in_later, in_model, in_true) = (in_later as f64, in_model as f64, in_true as f64);
            println!(
                "{dir} {env} kappa {:.2} later {:.2} other: model {:.2}, true mean {:.2} ({n_other} rows; simulator misfit on A's rows {misfit:.1e}); width for later 0.80 over width for other 0.10: {needed:.2}",
                model.calibration_scale(),
                share(in_later, n_later),
                share(in_model, n_other),
                share(in_true, n_other)
            );
            pooled_model += in_model;
            pooled_true += in_true;
            pooled_later += in_later;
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
