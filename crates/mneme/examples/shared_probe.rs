//! Would features trained on all of the memory's data predict a block's unseen episodes better
//! (docs/EXPERIMENTS.md, "Features shared across blocks")? Per run folder, one network trained
//! on the first 3 episodes of every environment together, each row's input extended by a
//! one-hot code of its block (as the memory would label its blocks; here the environments'
//! first episodes); then, per environment A, the Bayesian last layer fitted on A's rows alone
//! on those features (code A), against the method's model of A's rows alone. Both are scored on
//! A's later episodes and on the other environments' episodes (code A: "explained by block A"):
//! joint 90% ellipsoid coverage, the later rows' root mean square error per output over the
//! method's, and `need`: the factor on the covariance at which the later rows reach 0.80
//! coverage over the one at which the other environments' rows reach 0.10 (below 1, one
//! calibration scale meets both of issue 14's targets).
//!
//! `cargo run --release -p mneme --example shared_probe -- RUN_DIR...`

use std::path::Path;

mod common;

use anyhow::{Context, Result};
use common::{RunEpisodes, Study, model_fit, quantile};
use mneme::model::{Dataset, WorldModel};

fn main() -> Result<()> {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(!dirs.is_empty(), "usage: shared_probe RUN_DIR...");
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    // Pooled: [later rows, inside] and [other rows, inside] for own and shared; ratio sums.
    let (mut pool, mut ratios, mut studies) = (vec![0.0; 8], vec![0.0; 6], 0.0);
    for dir in &dirs {
        let run = RunEpisodes::load(Path::new(dir))?;
        let cfg = &run.config.memory.model;
        let mut studies_of_run = Vec::new();
        for env in run.envs() {
            if let Some(study) = run.study(&env, 3)? {
                studies_of_run.push((env, study));
            }
        }
        let blocks = studies_of_run.len();
        let all = studies_of_run
            .iter()
            .enumerate()
            .map(|(k, (_, study))| study.fit.with_one_hot(k, blocks))
            .collect::<mneme::Result<Vec<_>>>()?;
        let (shared, _) = WorldModel::fit(
            cfg,
            &Dataset::concat(&all.iter().collect::<Vec<_>>())?.context("no rows")?,
        )?;
        for (
            k,
            (
                env,
                Study {
                    fit, later, other, ..
                },
            ),
        ) in studies_of_run.iter().enumerate()
        {
            let (own, _) = WorldModel::fit(cfg, fit)?;
            let block =
                WorldModel::from_network(shared.network().clone(), &all[k], shared.blr_config())?;
            let (mut own_l, mut own_o) = (model_fit(&own, later)?, model_fit(&own, other)?);
            let mut sh_l = model_fit(&block, &later.with_one_hot(k, blocks)?)?;
            let mut sh_o = model_fit(&block, &other.with_one_hot(k, blocks)?)?;
            let (own_later, own_other) = (own_l.coverage, own_o.coverage);
            let (sh_later, sh_other) = (sh_l.coverage, sh_o.coverage);
            let (own_rmse, sh_rmse) = (own_l.rmse.clone(), sh_l.rmse.clone());
            // The covariance factor at which the later rows reach 0.80 coverage over the one at
            // which the other rows reach 0.10: below 1, one scale meets both.
            let own_need = quantile(&mut own_l.m2, 0.8) / quantile(&mut own_o.m2, 0.1);
            let sh_need = quantile(&mut sh_l.m2, 0.8) / quantile(&mut sh_o.m2, 0.1);
            let ratio: Vec<f64> = sh_rmse.iter().zip(&own_rmse).map(|(a, b)| a / b).collect();
            println!(
                "{dir} {env} own: later {own_later:.2} other {own_other:.2} need {own_need:.2} | shared: later {sh_later:.2} other {sh_other:.2} need {sh_need:.2} rmse/own [{}]",
                fmt(&ratio)
            );
            let (nl, no) = (later.rows() as f64, other.rows() as f64);
            for (i, v) in [
                nl,
                nl * own_later,
                no,
                no * own_other,
                nl,
                nl * sh_later,
                no,
                no * sh_other,
            ]
            .into_iter()
            .enumerate()
            {
                pool[i] += v;
            }
            for (a, r) in ratios.iter_mut().zip(&ratio) {
                *a += r;
            }
            studies += 1.0;
        }
    }
    println!(
        "pooled own: later {:.2} other {:.2} | shared: later {:.2} other {:.2} | mean rmse/own [{}]",
        pool[1] / pool[0],
        pool[3] / pool[2],
        pool[5] / pool[4],
        pool[7] / pool[6],
        fmt(&ratios.iter().map(|r| r / studies).collect::<Vec<_>>())
    );
    Ok(())
}
