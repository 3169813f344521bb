//! Measures two Bayes factors for the merge decision (docs/EXPERIMENTS.md, "One last layer
//! against two"): per environment of each run folder, a block of its first `K` episodes against
//! up to 3 later episodes of the environment and the first 2 of every other environment,
//!
//! - `bf_merged`: on the features of a model trained on the block and the candidate together,
//!   log p(candidate | last layer conditioned on the block) - log p(candidate | prior), the
//!   Bayes factor of one last layer for both against one each (`bf_merged_rev`, the same
//!   computed the other way round, checks the identity p(c | b) / p(c) = p(b | c) / p(b));
//! - `bf_block`: the same on the block's own model.
//!
//! All per transition of the candidate, in nats, from the joint predictive (seed eq. 3).
//!
//! `cargo run --release -p mneme --example merge_probe -- K RUN_DIR...` prints one line per
//! pair: the folder, the block's environment, K, the candidate's environment, whether they
//! are the same, the candidate's rows and the three statistics.

use anyhow::{Context, Result, bail};
use mneme::experiment::ExperimentConfig;
use mneme::memory::Memory;
use mneme::model::{Dataset, WorldModel};

/// log p(c | `model`'s last layer conditioned on b alone) - log p(c | its prior), per row of c.
fn bayes_factor(model: &WorldModel, b: &Dataset, c: &Dataset) -> Result<f64> {
    let mut post = model.with_prior_last_layer()?;
    post.condition(b.inputs(), b.targets())?;
    let prior = model.with_prior_last_layer()?;
    let lp = post.log_likelihood(c.inputs(), c.targets())?;
    let l0 = prior.log_likelihood(c.inputs(), c.targets())?;
    Ok((lp - l0) / c.rows() as f64)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(k) = args.first().and_then(|a| a.parse::<usize>().ok()) else {
        bail!("usage: merge_probe K RUN_DIR...");
    };
    println!("dir env k cand same n_c bf_merged bf_merged_rev bf_block");
    for dir in &args[1..] {
        let dir = std::path::Path::new(dir);
        let path = dir.join(mneme::experiment::CONFIG_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
        let config = ExperimentConfig::from_toml(&text, &path.display().to_string())?;
        let summary = mneme::report::read_summary(&dir.join(mneme::report::SUMMARY_FILE))?;
        let episodes = Memory::load(&dir.join(mneme::experiment::MEMORY_DIR))?.episodes()?;
        let env_of = |e: usize| summary.schedule[e].clone();
        let mut envs: Vec<String> = Vec::new();
        for (e, _, _) in &episodes {
            if !envs.contains(&env_of(*e)) {
                envs.push(env_of(*e));
            }
        }
        let cfg = &config.memory.model;
        for env in &envs {
            let mine: Vec<_> = episodes
                .iter()
                .filter(|(e, _, _)| &env_of(*e) == env)
                .collect();
            if mine.len() < k + 1 {
                continue;
            }
            let block = Dataset::concat(&mine[..k].iter().map(|e| &e.2).collect::<Vec<_>>())?
                .context("empty block")?;
            let (bmodel, _, _) = WorldModel::fit_calibrated(
                cfg,
                &block,
                &mine[..k].iter().map(|e| e.2.rows()).collect::<Vec<_>>(),
            )?;
            let mut cands: Vec<&(usize, usize, Dataset)> =
                mine[k..].iter().take(3).copied().collect();
            for other in envs.iter().filter(|o| *o != env) {
                cands.extend(
                    episodes
                        .iter()
                        .filter(|(e, _, _)| &env_of(*e) == other)
                        .take(2),
                );
            }
            for (e, _, c) in cands {
                let union = Dataset::concat(&[&block, c])?.context("empty")?;
                let mut lengths: Vec<usize> = mine[..k].iter().map(|e| e.2.rows()).collect();
                lengths.push(c.rows());
                let (m, _, _) = WorldModel::fit_calibrated(cfg, &union, &lengths)?;
                let bf = bayes_factor(&m, &block, c)?;
                let bf_rev = bayes_factor(&m, c, &block)? * block.rows() as f64 / c.rows() as f64;
                let bf_b = bayes_factor(&bmodel, &block, c)?;
                println!(
                    "{} {env} {k} {} {} {} {bf:.2} {bf_rev:.2} {bf_b:.2}",
                    dir.display(),
                    env_of(*e),
                    env_of(*e) == *env,
                    c.rows()
                );
            }
        }
    }
    Ok(())
}
