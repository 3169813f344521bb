//! How a block's model of its unseen trajectories improves with its data (docs/EXPERIMENTS.md,
//! "A block's model against its data"): per environment of a run folder with many episodes
//! per environment (the 500-episode random run), the model the memory fits on the
//! environment's first K episodes (its `memory.model`, uncalibrated), for K in 1, 3, 10, 30,
//! scored on the environment's 10 episodes after the first 30 (`later`, the same rows for
//! every K) and on the first 10 episodes of every other environment (`other`): joint 90%
//! ellipsoid coverage, each output's RMSE on the later rows, and `need` (the factor on the
//! covariance at which the later rows reach 0.80 coverage over the one at which the other rows
//! reach 0.10: below 1, one calibration scale meets both of issue 14's targets). For K >= 3 also
//! a forward scale: a model of the first K/2 episodes scores the rest of the K (the block's
//! latest episodes, as the later ones are), and the likelihood and the median kappa of those
//! scores are applied to the model of all K: joint 90% coverage of later / other rows and the
//! later rows' 90% coverage per output.
//!
//! `cargo run --release -p mneme --example learning_curve -- RUN_DIR`

mod common;

use std::path::Path;

use anyhow::{Context, Result};
use common::{RunEpisodes, fit_of, predictive_row, quantile};
use mneme::model::{Calibration, Dataset, WorldModel, scale_from_scores};

fn concat(parts: &[&Dataset]) -> Result<Dataset> {
    Dataset::concat(parts)?.context("no rows")
}

fn main() -> Result<()> {
    let dir = std::env::args()
        .nth(1)
        .context("usage: learning_curve RUN_DIR")?;
    let run = RunEpisodes::load(Path::new(&dir))?;
    let cfg = &run.config.memory.model;
    println!("env K rows | later cov, other cov, need | rmse later (dq1-3 dqd1-3)");
    for env in run.envs() {
        let mine = run.of_env(&env);
        if mine.len() < 40 {
            continue;
        }
        let later = concat(&mine[30..40].iter().map(|e| &e.2).collect::<Vec<_>>())?;
        let other_parts: Vec<&Dataset> = run
            .envs()
            .iter()
            .filter(|o| **o != env)
            .flat_map(|o| run.of_env(o).into_iter().take(10).map(|e| &e.2))
            .collect();
        let other = concat(&other_parts)?;
        for k in [1usize, 3, 10, 30] {
            let fit = concat(&mine[..k].iter().map(|e| &e.2).collect::<Vec<_>>())?;
            let (model, _) = WorldModel::fit(cfg, &fit)?;
            let p = fit.output_dim();
            let (pl, po) = (
                model.predict(later.inputs())?,
                model.predict(other.inputs())?,
            );
            let mut fl = fit_of(later.targets(), p, |i| predictive_row(&pl, i))?;
            let mut fo = fit_of(other.targets(), p, |i| predictive_row(&po, i))?;
            let need = quantile(&mut fl.m2, 0.8) / quantile(&mut fo.m2, 0.1);
            let rmse: Vec<String> = fl.rmse.iter().map(|r| format!("{r:.2e}")).collect();
            // The forward scale: a model of the first half of the K episodes scores the second.
            let forward = if k >= 3 {
                let early = concat(&mine[..k / 2].iter().map(|e| &e.2).collect::<Vec<_>>())?;
                let late = concat(&mine[k / 2..k].iter().map(|e| &e.2).collect::<Vec<_>>())?;
                let (m_early, _) = WorldModel::fit(cfg, &early)?;
                let scores = m_early.row_mahalanobis(late.inputs(), late.targets())?;
                let mut out = String::new();
                for method in [Calibration::Likelihood, Calibration::Median] {
                    let kappa = scale_from_scores(&scores, p, method)?;
                    let mut m = model.clone();
                    m.set_calibration_scale(kappa)?;
                    let (a, b) = (m.evaluate(&later)?, m.evaluate(&other)?);
                    out += &format!(
                        " | {} {kappa:.2}: {:.2} {:.2} [{}]",
                        method.name(),
                        a.mahalanobis_coverage_90,
                        b.mahalanobis_coverage_90,
                        a.coverage["90"]
                            .iter()
                            .map(|c| format!("{c:.2}"))
                            .collect::<Vec<_>>()
                            .join(" ")
                    );
                }
                out
            } else {
                String::new()
            };
            println!(
                "{env} {k} {} | {:.2} {:.2} {need:.2} | {}{forward}",
                fit.rows(),
                fl.coverage,
                fo.coverage,
                rmse.join(" ")
            );
        }
    }
    Ok(())
}
