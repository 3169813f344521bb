//! PROBE (issue 14): the block-prior merge statistic under a tempered last layer
//! (`[memory.model.blr] likelihood_power`). Per environment of each run folder, a block of its
//! first `K` episodes (each environment's own network, as the memory fits it) and as candidates
//! its next 3 episodes and the first 2 of every other environment. A candidate passes when on
//! each of its halves the block's posterior explains the rows on average at least as well as
//! the block's network with the prior last layer whose alpha the evidence chose on the other
//! half (`held_out_reference = "block_prior"` at `held_out_threshold = 0.5`). Each block's
//! network is trained once; its last layer is fitted again at each power (the exact fit's
//! calibration scale kept).
//!
//! `cargo run --release -p mneme --example temper_merge_probe -- K RUN_DIR...` prints the
//! passes for eta = 1, 0.1, 0.03, 0.01 and for eta = (1 - rho) / (1 + rho) per block, the
//! effective sample size of an AR(1) series (rho: the lag-1 autocorrelation of the block's
//! standardised in-sample residuals along each episode), with that row's pooled joint 90%
//! ellipsoid coverage of the later episodes and of the other environments.

mod common;

use anyhow::Result;
use common::{RunEpisodes, model_fit, probe_args};
use mneme::model::{Dataset, WorldModel};

/// The smaller over the candidate's two halves of the mean per-row log-density of the held
/// half under `block`, less that under the block's network with the prior last layer chosen on
/// the given half.
fn fold_effect(block: &WorldModel, candidate: &Dataset) -> Result<f64> {
    let [h0, h1] = mneme::memory::halves(candidate)?;
    let effect = |given: &Dataset, held: &Dataset| -> Result<f64> {
        let reference =
            WorldModel::from_network(block.network().clone(), given, block.blr_config())?
                .with_prior_last_layer()?;
        let a = block.row_log_likelihoods(held.inputs(), held.targets(), None)?;
        let b = reference.row_log_likelihoods(held.inputs(), held.targets(), None)?;
        Ok(a.iter().zip(&b).map(|(x, y)| x - y).sum::<f64>() / a.len() as f64)
    };
    Ok(effect(&h0, &h1)?.min(effect(&h1, &h0)?))
}

/// Lag-1 autocorrelation of the standardised residuals of `data` (episodes of `lengths` rows)
/// under `block`, each output's series centred per episode, pooled over outputs and episodes.
fn lag1_autocorrelation(block: &WorldModel, data: &Dataset, lengths: &[usize]) -> Result<f64> {
    let p = data.output_dim();
    let pred = block.predict(data.inputs())?;
    let z = |i: usize, j: usize| {
        let t = i * p * p + j * p + j;
        (data.targets()[i * p + j] - pred.mean[i * p + j])
            / (pred.aleatoric[t] + pred.epistemic[t]).sqrt()
    };
    let (mut num, mut den, mut start) = (0.0, 0.0, 0);
    for &n in lengths {
        for j in 0..p {
            let col: Vec<f64> = (start..start + n).map(|i| z(i, j)).collect();
            let m = col.iter().sum::<f64>() / n as f64;
            den += col.iter().map(|v| (v - m).powi(2)).sum::<f64>();
            num += col.windows(2).map(|w| (w[1] - m) * (w[0] - m)).sum::<f64>();
        }
        start += n;
    }
    Ok(num / den)
}

/// Passes of one environment's candidates: (same environment, of, other environments, of).
type Passes = [usize; 4];

fn add_passes(
    run: &RunEpisodes,
    env: &str,
    k: usize,
    block: &WorldModel,
    out: &mut Passes,
) -> Result<()> {
    for (e, _, candidate) in run.candidates(env, k, 3, 2) {
        let pass = usize::from(fold_effect(block, candidate)? >= 0.0);
        let at = if run.env_of(*e) == env { 0 } else { 2 };
        out[at] += pass;
        out[at + 1] += 1;
    }
    Ok(())
}

fn print_passes(k: usize, what: &str, p: &Passes) {
    println!(
        "K {k} eta {what}: same environment passes {} of {}, other environments {} of {}",
        p[0], p[1], p[2], p[3]
    );
}

/// The fixed powers eta tried.
const POWERS: [f64; 4] = [1.0, 0.1, 0.03, 0.01];

/// `exact`'s network with its last layer fitted again on `data` at likelihood power `eta`.
fn tempered(exact: &WorldModel, data: &Dataset, eta: f64) -> Result<WorldModel> {
    let mut blr = exact.blr_config().clone();
    blr.likelihood_power = eta;
    Ok(exact.refit_last_layer(data, &blr)?)
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("temper_merge_probe")?;
    // Per fixed power, then for the power from the autocorrelation.
    let mut passes = [[0; 4]; POWERS.len() + 1];
    let mut etas = Vec::new();
    let mut covered = [0.0; 4]; // later: covered rows, rows; other: covered rows, rows
    for (_, run) in &runs {
        for env in run.envs() {
            let Some((data, exact)) = run.block(&env, k)? else {
                continue;
            };
            for (eta, out) in POWERS.iter().zip(&mut passes) {
                add_passes(run, &env, k, &tempered(&exact, &data, *eta)?, out)?;
            }
            let lengths: Vec<usize> = run.of_env(&env)[..k].iter().map(|e| e.2.rows()).collect();
            let rho = lag1_autocorrelation(&exact, &data, &lengths)?.max(0.0);
            let eta = (1.0 - rho) / (1.0 + rho);
            etas.push(eta);
            let block = tempered(&exact, &data, eta)?;
            add_passes(run, &env, k, &block, &mut passes[POWERS.len()])?;
            if let Some(study) = run.study(&env, k)? {
                for (at, rows) in [(0, &study.later), (2, &study.other)] {
                    covered[at] += model_fit(&block, rows)?.coverage * rows.rows() as f64;
                    covered[at + 1] += rows.rows() as f64;
                }
            }
        }
    }
    for (eta, p) in POWERS.iter().zip(&passes) {
        print_passes(k, &eta.to_string(), p);
    }
    let range = etas.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &e| {
        (lo.min(e), hi.max(e))
    });
    print_passes(
        k,
        &format!("(1 - rho) / (1 + rho), {:.2}-{:.2}", range.0, range.1),
        &passes[POWERS.len()],
    );
    println!(
        "  its joint 90% coverage: later episodes {:.3}, other environments {:.3}",
        covered[0] / covered[1],
        covered[2] / covered[3]
    );
    Ok(())
}
