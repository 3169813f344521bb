//! Measures whether the held-out merge test's tolerance can come from the block's own episodes
//! (docs/EXPERIMENTS.md, "The block's own episodes as the reference"): per environment of each
//! run folder, a block of its first `K` episodes against up to 3 later episodes of the
//! environment and the first 2 of every other environment.
//!
//! - `ref_j` (one per block episode j): the held-out test's statistic of episode j against the
//!   block fitted without it — per fold, the mean per-row log-density of j's held-out half under
//!   that model minus under the model of j's other half; the smaller of the two folds. What the
//!   statistic is for an episode known to be of the block's dynamics.
//! - `stat`: the same for the candidate against the block of all K episodes;
//! - `adapted`: `stat` with the block's last layer first conditioned on the candidate's other
//!   half (as the memory adapts a block within an episode).
//!
//! `cargo run --release -p mneme --example reference_probe -- K RUN_DIR...` prints one line per
//! pair: the folder, the block's environment, K, the candidate's environment, whether they are
//! the same, `stat`, `adapted`, then `ref_1 .. ref_K` (nats per transition).

mod common;

use std::collections::HashMap;

use anyhow::{Context, Result};
use common::{Halves, mean_ll, probe_args};
use mneme::model::{Dataset, WorldModel};

/// `block` with its last layer conditioned on `d`.
fn adapted(block: &WorldModel, d: &Dataset) -> Result<WorldModel> {
    let mut m = block.clone();
    m.condition(d.inputs(), d.targets())?;
    Ok(m)
}

/// The held-out statistic of an episode (its `halves`) against `block`: the smaller over the
/// two folds of the held-out half's mean log-density under `block` minus under the other
/// half's model; and the same with the block's last layer first conditioned on the other half.
fn statistic(block: &WorldModel, halves: &Halves) -> Result<(f64, f64)> {
    let ([first, second], [m_first, m_second]) = (&halves.data, &halves.models);
    let (ref_fwd, ref_bwd) = (mean_ll(m_first, second)?, mean_ll(m_second, first)?);
    let fwd = mean_ll(block, second)? - ref_fwd;
    let bwd = mean_ll(block, first)? - ref_bwd;
    let afwd = mean_ll(&adapted(block, first)?, second)? - ref_fwd;
    let abwd = mean_ll(&adapted(block, second)?, first)? - ref_bwd;
    Ok((fwd.min(bwd), afwd.min(abwd)))
}

/// Episode `e`'s half-models (its rows `d`) from `cache`, fitted with `cfg` the first time.
fn halves_of<'a>(
    cache: &'a mut HashMap<usize, Halves>,
    cfg: &mneme::model::ModelConfig,
    e: usize,
    d: &Dataset,
) -> Result<&'a Halves> {
    if let std::collections::hash_map::Entry::Vacant(slot) = cache.entry(e) {
        slot.insert(Halves::fit(cfg, d)?);
    }
    Ok(&cache[&e])
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("reference_probe")?;
    println!("dir env k cand same stat adapted refs...");
    for (dir, run) in &runs {
        let cfg = &run.config.memory.model;
        // Each episode's half-models, fitted once however many blocks it is tested against.
        let mut halves: HashMap<usize, Halves> = HashMap::new();
        for env in &run.envs() {
            let Some((_, bmodel)) = run.block(env, k)? else {
                continue;
            };
            let mine = run.of_env(env);
            let mut refs = Vec::new();
            if k >= 2 {
                for j in 0..k {
                    let rest: Vec<&Dataset> =
                        (0..k).filter(|&i| i != j).map(|i| &mine[i].2).collect();
                    let data = Dataset::concat(&rest)?.context("empty block")?;
                    let lengths: Vec<usize> = rest.iter().map(|d| d.rows()).collect();
                    let (without, _, _) = WorldModel::fit_calibrated(cfg, &data, &lengths)?;
                    refs.push(
                        statistic(
                            &without,
                            halves_of(&mut halves, cfg, mine[j].0, &mine[j].2)?,
                        )?
                        .0,
                    );
                }
            }
            let refs = refs
                .iter()
                .map(|r| format!("{r:.2}"))
                .collect::<Vec<_>>()
                .join(" ");
            for (e, _, c) in run.candidates(env, k, 3, 2) {
                let (stat, adapted) = statistic(&bmodel, halves_of(&mut halves, cfg, *e, c)?)?;
                println!(
                    "{dir} {env} {k} {} {} {stat:.2} {adapted:.2} {refs}",
                    run.env_of(*e),
                    run.env_of(*e) == env.as_str(),
                );
            }
        }
    }
    Ok(())
}
