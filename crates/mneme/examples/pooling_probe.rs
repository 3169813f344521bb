//! Measures whether pooling helps prediction (docs/EXPERIMENTS.md, "Does the block's data help
//! predict the candidate's held-out half?"): per environment of each run folder, a block of its
//! first `K` episodes against up to 3 later episodes of the environment and the first 2 of
//! every other environment. For each candidate c cut into halves (c1, c2) and the block b cut
//! into halves (b1, b2), per fold, the mean per-row log-density of a held-out half under a model
//! trained on the pooled rows minus under one trained on its own other half alone:
//!
//! - `gc_fwd`: ll(c2 | fit(b, c1)) - ll(c2 | fit(c1)); `gc_bwd` the same with c1 held out;
//! - `gb_fwd`: ll(b2 | fit(b1, c)) - ll(b2 | fit(b1)); `gb_bwd` the same with b1 held out.
//!
//! Positive: the other data set's rows improve the held-out prediction. The difference of two
//! log-densities of the same rows has no unit, and the threshold "helps" (0) no constant.
//!
//! `cargo run --release -p mneme --example pooling_probe -- K RUN_DIR...` prints one line per
//! pair: the folder, the block's environment, K, the candidate's environment, whether they are
//! the same, then gc_fwd gc_bwd gb_fwd gb_bwd (nats per transition).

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

fn main() -> Result<()> {
    let (k, runs) = probe_args("pooling_probe")?;
    println!("dir env k cand same gc_fwd gc_bwd gb_fwd gb_bwd mc_fwd mc_bwd mb_fwd mb_bwd");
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
                    gain(cfg, &block, &c1, &c2)?,
                    gain(cfg, &block, &c2, &c1)?,
                    gain(cfg, c, &b1, &b2)?,
                    gain(cfg, c, &b2, &b1)?,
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
