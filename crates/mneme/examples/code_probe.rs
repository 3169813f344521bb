//! Measures whether a block code helps prediction (docs/EXPERIMENTS.md, "Does a code telling
//! the block's rows from the candidate's help predict held-out rows?"): per environment of each
//! run folder, a block b of its first `K` episodes against up to 3 later episodes of the
//! environment and the first 2 of every other environment. For each candidate c cut into halves
//! (c1, c2) and b into halves (b1, b2), per fold, one network trained on the pooled rows with
//! each row's input extended by its data set's one-hot code, another on the same rows without:
//! on the held-out half (with its data set's code), the mean per-row log-density under the coded
//! model minus under the uncoded one (`lc_*`, `lb_*`), and the mean over outputs of
//! log(mse uncoded / mse coded) of the predictive means (`mc_*`, `mb_*`).
//!
//! Positive: telling the data sets apart predicts better, so their dynamics differ. The
//! statistics have no unit, and the threshold (0) no constant.
//!
//! `cargo run --release -p mneme --example code_probe -- K RUN_DIR...` prints one line per pair:
//! the folder, the block's environment, K, the candidate's environment, whether they are the
//! same, then lc_fwd lc_bwd lb_fwd lb_bwd mc_fwd mc_bwd mb_fwd mb_bwd.

mod common;

use anyhow::{Context, Result};
use common::{mean_ll, mse, probe_args};
use mneme::model::{Dataset, ModelConfig, WorldModel};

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
    let (k, runs) = probe_args("code_probe")?;
    println!("dir env k cand same lc_fwd lc_bwd lb_fwd lb_bwd mc_fwd mc_bwd mb_fwd mb_bwd");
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
                    code_gain(cfg, &block, &c1, &c2)?,
                    code_gain(cfg, &block, &c2, &c1)?,
                    code_gain(cfg, c, &b1, &b2)?,
                    code_gain(cfg, c, &b2, &b1)?,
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
