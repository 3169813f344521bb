//! How large a block's shortfall against the block-features reference is, next to a scale the
//! episode itself gives (docs/EXPERIMENTS.md, "The unit-free test as the default: measured,
//! not kept"). Runs the pendulum example's schedule with every episode kept as its own block
//! (the seed's chi-square test, which inserts every episode, each block its own network), then
//! for every ordered pair (block A, later episode C) and each half H of C: the reference R is
//! A's network with a Bayesian last layer fitted on C's other half, the null N the same with
//! that last layer's prior (it has seen nothing of C). Per pair, over both halves: the
//! shortfall S = mean_H[log p_R - log p_A] and the gain G = mean_H[log p_R - log p_N], both in
//! nats per transition; S / G is dimensionless. Prints S, G and S / G per pair, grouped by
//! whether A and C share the regime.
//!
//! `cargo run --release -p mneme --example shortfall_scale_probe -- [SEEDS...]` (default 0).

#[path = "pendulum.rs"]
#[allow(dead_code)] // the probe uses the pendulum's `run_with` only
mod pendulum;

use mneme::memory::{HeldOutReference, MemoryConfig, MergeTest, halves};
use mneme::model::WorldModel;

/// Mean per-row log-density of `held` under `model`.
fn mean_density(model: &WorldModel, held: &mneme::model::Dataset) -> mneme::Result<f64> {
    let rows = model.row_log_likelihoods(held.inputs(), held.targets(), None)?;
    Ok(rows.iter().sum::<f64>() / rows.len() as f64)
}

/// (S, G) of block `a` (its model and network) on episode `c`'s data, averaged over the folds.
fn shortfall_and_gain(a: &WorldModel, c: &mneme::model::Dataset) -> mneme::Result<(f64, f64)> {
    let [first, second] = halves(c)?;
    let (mut s, mut g) = (0.0, 0.0);
    for (given, held) in [(&first, &second), (&second, &first)] {
        let reference = WorldModel::from_network(a.network().clone(), given, a.blr_config())?;
        let null = reference.with_prior_last_layer()?;
        let r = mean_density(&reference, held)?;
        s += (r - mean_density(a, held)?) / 2.0;
        g += (r - mean_density(&null, held)?) / 2.0;
    }
    Ok((s, g))
}

fn main() -> mneme::Result<()> {
    let seeds: Vec<u64> = std::env::args()
        .skip(1)
        .map(|s| {
            s.parse()
                .map_err(|e| mneme::Error::config("seed", format!("`{s}`: {e}")))
        })
        .collect::<mneme::Result<_>>()?;
    let memory = MemoryConfig {
        merge_test: MergeTest::Literal,
        held_out_reference: HeldOutReference::Halves,
        ..MemoryConfig::default()
    };
    for seed in if seeds.is_empty() { vec![0] } else { seeds } {
        let (episodes, memory) = pendulum::run_with(seed, memory.clone())?;
        let blocks = memory.blocks();
        for (same, label) in [(true, "same regime"), (false, "flipped")] {
            let mut rows = Vec::new();
            for (i, a) in blocks.iter().enumerate() {
                for (j, c) in blocks.iter().enumerate().skip(i + 1) {
                    if (episodes[i].polarity == episodes[j].polarity) == same {
                        let (s, g) = shortfall_and_gain(&a.model, &c.data)?;
                        rows.push(format!("{i}->{j} S {s:.2} G {g:.2} S/G {:.3}", s / g));
                    }
                }
            }
            println!("seed {seed}, {label}:\n  {}", rows.join("\n  "));
        }
    }
    Ok(())
}
