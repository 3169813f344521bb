//! PROBE (issue 14): is the predictive over-confident on unseen episodes because the covariance
//! head learns the residuals of the rows the mean was trained on? Per environment study of each
//! run folder (the environment's first `K` episodes), three predictives of the later episodes
//! and of the other environments' transitions: the model as the memory fits it; the same with
//! the likelihood scale kappa of its two-fold cross-fit; and the same network with its
//! covariance head trained again on the cross-fit's residuals (each row's residual under the
//! fold model that did not see it; `mneme::model::refit_covariance`), then its Bayesian last
//! layer fitted again on the block's rows.
//!
//! `cargo run --release -p mneme --example residual_head_probe -- K RUN_DIR...` prints each
//! study's joint 90% ellipsoid coverage (later / other) and then the coverages pooled by rows.

mod common;

use anyhow::Result;
use common::{model_fit, probe_args};
use mneme::model::{Calibration, CrossFit, WorldModel, folds, refit_covariance};

fn main() -> Result<()> {
    let (k, runs) = probe_args("residual_head_probe")?;
    let names = ["as fitted", "kappa", "refitted head"];
    // Per predictive: [later rows covered, later rows, other rows covered, other rows].
    let mut pooled = [[0.0f64; 4]; 3];
    for (dir, run) in &runs {
        let cfg = &run.config.memory.model;
        for env in run.envs() {
            let Some(study) = run.study(&env, k)? else {
                continue;
            };
            let (fit, p) = (&study.fit, study.fit.output_dim());
            let (base, _) = WorldModel::fit(cfg, fit)?;
            let cross = CrossFit::new(cfg, fit, &study.lengths)?;
            let mut scaled = base.clone();
            scaled.set_calibration_scale(cross.scale(Calibration::Likelihood, p)?)?;
            // Every row's residual under the fold model that did not see it, in row order.
            let mut residuals = vec![0.0; fit.rows() * p];
            for (ranges, (held, model)) in folds(&study.lengths)?.iter().zip(&cross.folds) {
                let mean = model.predict_mean(held.inputs())?;
                let rows = ranges.iter().flat_map(|r| r.clone());
                for (h, i) in rows.enumerate() {
                    for j in 0..p {
                        residuals[i * p + j] = fit.targets()[i * p + j] - mean[h * p + j];
                    }
                }
            }
            let (net, _) = refit_covariance(base.network(), fit.inputs(), &residuals, cfg)?;
            let refitted = WorldModel::from_network(net, fit, base.blr_config())?;
            let mut line = format!("{dir} {env}:");
            for (m, (name, model)) in names.iter().zip([&base, &scaled, &refitted]).enumerate() {
                let (later, other) = (
                    model_fit(model, &study.later)?.coverage,
                    model_fit(model, &study.other)?.coverage,
                );
                let (nl, no) = (study.later.rows() as f64, study.other.rows() as f64);
                for (t, v) in pooled[m].iter_mut().zip([later * nl, nl, other * no, no]) {
                    *t += v;
                }
                line += &format!("  {name} {later:.2} / {other:.2}");
            }
            println!("{line}");
        }
    }
    println!("pooled, joint 90% ellipsoid, later / other:");
    for (name, [cl, nl, co, no]) in names.iter().zip(pooled) {
        println!("  {name}: {:.2} / {:.2}", cl / nl, co / no);
    }
    Ok(())
}
