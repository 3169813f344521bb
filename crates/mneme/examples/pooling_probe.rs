//! Measures whether pooling helps prediction (docs/EXPERIMENTS.md, "Does pooling help
//! prediction, does a code help, and the predictive where the block has data"): per environment of each run folder, a block of its
//! first `K` episodes against up to 3 later episodes of the environment and the first 2 of
//! every other environment. For each candidate c cut into halves (c1, c2) and the block b cut
//! into halves (b1, b2), per fold, the mean per-row log-density of a held-out half under a model
//! trained on the pooled rows minus under one trained on its own other half alone:
//!
//! - `gc_fwd`: ll(c2 | fit(b, c1)) - ll(c2 | fit(c1)); `gc_bwd` the same with c1 held out;
//! - `gb_fwd`: ll(b2 | fit(b1, c)) - ll(b2 | fit(b1)); `gb_bwd` the same with b1 held out.
//!
//! and likewise `mc_*`, `mb_*`: the mean over outputs of log(mse alone / mse pooled) of the
//! predictive means. Positive: the other data set's rows improve the held-out prediction. Both
//! are differences on the same rows with no unit, and the threshold "helps" (0) no constant.
//!
//! With `CODE=1` in the environment it measures instead whether a code telling the data sets
//! apart helps (docs/EXPERIMENTS.md, the same entry): per fold, one network trained on the pooled
//! rows with each row's input extended by its data set's one-hot code, another on the same rows
//! without; on the held-out half (with its data set's code) the coded model's mean per-row
//! log-density minus the uncoded one's (`lc_*`, `lb_*`), and the mean over outputs of log(mse
//! uncoded / mse coded) (`mc_*`, `mb_*`). Positive: telling them apart predicts better.
//!
//! `cargo run --release -p mneme --example pooling_probe -- K RUN_DIR...` prints one line per
//! pair: the folder, the block's environment, K, the candidate's environment, whether they are
//! the same, then the four log-density statistics and the four mse ones (nats per transition).

mod common;

use anyhow::{Context, Result};
use common::{mean_ll, mse, probe_args};
use mneme::model::{Dataset, ModelConfig, WorldModel};

/// ll(`held` | fit(`pool` and `own`)) - ll(`held` | fit(`own`)), per row of `held`, and the
/// mean over outputs of log(mse alone / mse pooled).
fn gain(cfg: &ModelConfig, pool: &Dataset, own: &Dataset, held: &Dataset) -> Result<(f64, f64)> {
    let both = Dataset::concat(&[pool, own])?.context("empty")?;
    let (m_both, _) = WorldModel::fit(cfg, &both)?;
    let (m_own, _) = WorldModel::fit(cfg, own)?;
    let (a, b) = (mse(&m_own, held)?, mse(&m_both, held)?);
    let lr = a.iter().zip(&b).map(|(a, b)| (a / b).ln()).sum::<f64>() / a.len() as f64;
    Ok((mean_ll(&m_both, held)? - mean_ll(&m_own, held)?, lr))
}

/// Trained on `other` (code 0) and `own` (code 1), evaluated on `held` (code 1): the coded
/// model's mean log-density minus the uncoded one's, and mean log(mse uncoded / mse coded).
fn code_gain(
    cfg: &ModelConfig,
    other: &Dataset,
    own: &Dataset,
    held: &Dataset,
) -> Result<(f64, f64)> {
    let plain = Dataset::concat(&[other, own])?.context("empty")?;
    let coded = Dataset::concat(&[&other.with_one_hot(0, 2)?, &own.with_one_hot(1, 2)?])?
        .context("empty")?;
    let held_coded = held.with_one_hot(1, 2)?;
    let (m_plain, _) = WorldModel::fit(cfg, &plain)?;
    let (m_coded, _) = WorldModel::fit(cfg, &coded)?;
    let (a, b) = (mse(&m_plain, held)?, mse(&m_coded, &held_coded)?);
    let lr = a.iter().zip(&b).map(|(a, b)| (a / b).ln()).sum::<f64>() / a.len() as f64;
    Ok((
        mean_ll(&m_coded, &held_coded)? - mean_ll(&m_plain, held)?,
        lr,
    ))
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("pooling_probe")?;
    let code = std::env::var("CODE").is_ok_and(|v| v == "1");
    let statistic = if code { code_gain } else { gain };
    if code {
        println!("dir env k cand same lc_fwd lc_bwd lb_fwd lb_bwd mc_fwd mc_bwd mb_fwd mb_bwd");
    } else {
        println!("dir env k cand same gc_fwd gc_bwd gb_fwd gb_bwd mc_fwd mc_bwd mb_fwd mb_bwd");
    }
    for (dir, run) in &runs {
        let cfg = &run.config.memory.model;
        for env in &run.envs() {
            if run.of_env(env).len() < k + 1 {
                continue;
            }
            let block = run.first_rows(env, k)?;
            let [b1, b2] = mneme::memory::halves(&block)?;
            for (e, _, c) in run.candidates(env, k, 3, 2) {
                let [c1, c2] = mneme::memory::halves(c)?;
                let g = [
                    statistic(cfg, &block, &c1, &c2)?,
                    statistic(cfg, &block, &c2, &c1)?,
                    statistic(cfg, c, &b1, &b2)?,
                    statistic(cfg, c, &b2, &b1)?,
                ];
                println!(
                    "{dir} {env} {k} {} {} {:.2} {:.2} {:.2} {:.2} {:.3} {:.3} {:.3} {:.3}",
                    run.env_of(*e),
                    run.env_of(*e) == env.as_str(),
                    g[0].0,
                    g[1].0,
                    g[2].0,
                    g[3].0,
                    g[0].1,
                    g[1].1,
                    g[2].1,
                    g[3].1,
                );
            }
        }
    }
    Ok(())
}
