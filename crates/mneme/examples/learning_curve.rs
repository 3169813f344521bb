//! How a block's model of its unseen trajectories improves with its data (docs/EXPERIMENTS.md,
//! "A block's model against its data"): per environment of a run folder with many episodes
//! per environment (the 500-episode random run), the model the memory fits on the
//! environment's first K episodes (its `memory.model`, uncalibrated), for K in 1, 3, 10, 30,
//! scored on the environment's 10 episodes after the first 30 (`later`, the same rows for
//! every K) and on the first 10 episodes of every other environment (`other`): joint 90%
//! ellipsoid coverage, each output's RMSE and 90% coverage on the later rows, and `need` (the
//! factor on the covariance at which the later rows reach 0.80 coverage over the one at which
//! the other rows reach 0.10: below 1, one calibration scale meets both of issue 14's targets),
//! and per episode the share of its transitions inside the joint 90% ellipsoid (the lowest of
//! the later episodes, the highest of the others'). For K >= 3 also
//! a forward scale: a model of the first K/2 episodes scores the rest of the K (the block's
//! latest episodes, as the later ones are), and the likelihood and the median kappa of those
//! scores are applied to the model of all K: joint 90% coverage of later / other rows and the
//! later rows' 90% coverage per output.
//!
//! With `--shared`, the block borrows the others' data as a memory with features shared by its
//! blocks would: one network trained on A's first K episodes and the first 30 of every other
//! environment, each row's input extended by its environment's one-hot code, and A's last layer
//! fitted on A's K episodes alone on those features, through the network with A's code held
//! fixed (`Network::with_inputs_fixed`: the block's network as a memory would hold it; the
//! later and other rows are scored through it too). `--shared-uncoded`: the same without the
//! codes (one feature map for every environment, only the last layers tell them apart). No
//! forward scale in these modes.
//!
//! `cargo run --release -p mneme --example learning_curve -- RUN_DIR [--shared | --shared-uncoded]`

mod common;

use std::path::Path;

use anyhow::{Context, Result};
use common::{RunEpisodes, fit_of, predictive_row, quantile};
use mneme::model::{Calibration, Dataset, WorldModel, scale_from_scores};
use statrs::distribution::{ChiSquared, ContinuousCDF};

fn concat(parts: &[&Dataset]) -> Result<Dataset> {
    Dataset::concat(parts)?.context("no rows")
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = args
        .first()
        .context("usage: learning_curve RUN_DIR [--shared | --shared-uncoded]")?;
    let uncoded = args.iter().any(|a| a == "--shared-uncoded");
    let shared = uncoded || args.iter().any(|a| a == "--shared");
    let run = RunEpisodes::load(Path::new(dir))?;
    let cfg = &run.config.memory.model;
    println!(
        "env K rows | later cov, other cov, need | rmse later (dq1-3 dqd1-3) | later 90% per output | episodes: lowest later, highest other"
    );
    for env in run.envs() {
        let mine = run.of_env(&env);
        if mine.len() < 40 {
            continue;
        }
        let envs = run.envs();
        let others: Vec<&String> = envs.iter().filter(|o| **o != env).collect();
        let blocks = envs.len();
        // Code 0 is A's; the others' codes follow in order.
        let code = |d: &Dataset, k: usize| {
            if shared && !uncoded {
                Ok(d.with_one_hot(k, blocks)?)
            } else {
                Ok(d.clone())
            }
        };
        let later = concat(&mine[30..40].iter().map(|e| &e.2).collect::<Vec<_>>())?;
        let other_parts: Vec<&Dataset> = others
            .iter()
            .flat_map(|o| run.of_env(o).into_iter().take(10).map(|e| &e.2))
            .collect();
        let other = concat(&other_parts)?;
        let borrowed = others
            .iter()
            .enumerate()
            .map(|(j, o)| {
                let eps: Vec<&Dataset> = run.of_env(o).into_iter().take(30).map(|e| &e.2).collect();
                code(&concat(&eps)?, j + 1)
            })
            .collect::<Result<Vec<_>>>()?;
        // A's code held fixed in the shared network: the block's network as a memory holds it.
        let dim = later.input_dim();
        let fixed: Vec<(usize, f64)> = (0..blocks)
            .map(|j| (dim + j, if j == 0 { 1.0 } else { 0.0 }))
            .collect();
        for k in [1usize, 3, 10, 30] {
            let fit = concat(&mine[..k].iter().map(|e| &e.2).collect::<Vec<_>>())?;
            let model = if shared {
                let mut parts: Vec<&Dataset> = borrowed.iter().collect();
                let coded_fit = code(&fit, 0)?;
                parts.push(&coded_fit);
                let (net, _) = WorldModel::fit(cfg, &concat(&parts)?)?;
                let block = if uncoded {
                    net.network().clone()
                } else {
                    net.network().with_inputs_fixed(&fixed)?
                };
                WorldModel::from_network(block, &fit, net.blr_config())?
            } else {
                WorldModel::fit(cfg, &fit)?.0
            };
            let p = fit.output_dim();
            let (pl, po) = (
                model.predict(later.inputs())?,
                model.predict(other.inputs())?,
            );
            let mut fl = fit_of(later.targets(), p, |i| predictive_row(&pl, i))?;
            let mut fo = fit_of(other.targets(), p, |i| predictive_row(&po, i))?;
            // Per episode (100 transitions each), the share of its rows inside the joint 90%
            // ellipsoid: the lowest over the later episodes, the highest over the others.
            let q90 = ChiSquared::new(p as f64)?.inverse_cdf(0.9);
            let per_episode = |m2: &[f64]| -> Vec<f64> {
                m2.chunks(100)
                    .map(|c| c.iter().filter(|&&d| d <= q90).count() as f64 / c.len() as f64)
                    .collect()
            };
            let later_min = per_episode(&fl.m2).into_iter().fold(1.0, f64::min);
            let other_max = per_episode(&fo.m2).into_iter().fold(0.0, f64::max);
            let need = quantile(&mut fl.m2, 0.8) / quantile(&mut fo.m2, 0.1);
            let rmse: Vec<String> = fl.rmse.iter().map(|r| format!("{r:.2e}")).collect();
            // The forward scale: a model of the first half of the K episodes scores the second.
            let forward = if k >= 3 && !shared {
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
            let per_output: Vec<String> = model.evaluate(&later)?.coverage["90"]
                .iter()
                .map(|c| format!("{c:.2}"))
                .collect();
            println!(
                "{env} {k} {} | {:.2} {:.2} {need:.2} | {} | [{}] | episodes {later_min:.2} {other_max:.2}{forward}",
                fit.rows(),
                fl.coverage,
                fo.coverage,
                rmse.join(" "),
                per_output.join(" ")
            );
        }
    }
    Ok(())
}
