//! `mneme eval`: NLL, RMSE and coverage of a trained model on a labelled CSV, in original units.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use mneme::model::{Network, evaluate};

use super::train::load_transitions;

/// `mneme eval --model model_dir --data test.csv [--json]`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Directory written by `mneme train`.
    #[arg(long)]
    pub model: PathBuf,
    /// CSV with the same `x1..xD,y1..yp` columns as the training data.
    #[arg(long)]
    pub data: PathBuf,
    /// Print one JSON object (`rows`, `nll`, `rmse`, `coverage`, `mahalanobis_coverage_90`).
    #[arg(long)]
    pub json: bool,
}

/// Runs `mneme eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let net = Network::load(&args.model)?;
    let data = load_transitions(&args.data)?;
    if data.input_dim() != net.input_dim() || data.output_dim() != net.output_dim() {
        bail!(
            "{} has {} inputs and {} outputs, the model in {} expects {} and {}",
            args.data.display(),
            data.input_dim(),
            data.output_dim(),
            args.model.display(),
            net.input_dim(),
            net.output_dim()
        );
    }
    let e = evaluate(&net, &data)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&e).context("serialising the evaluation")?
        );
        return Ok(());
    }
    println!("rows: {}", e.rows);
    println!("mean NLL per row (nats, original units): {:.4}", e.nll);
    println!("output      rmse   cov50   cov90   cov95");
    for j in 0..net.output_dim() {
        let cov = |k: &str| {
            e.coverage
                .get(k)
                .and_then(|v| v.get(j))
                .copied()
                .unwrap_or(f64::NAN)
        };
        println!(
            "y{:<5} {:>10.4} {:>7.3} {:>7.3} {:>7.3}",
            j + 1,
            e.rmse[j],
            cov("50"),
            cov("90"),
            cov("95")
        );
    }
    println!(
        "90% Mahalanobis ellipsoid coverage: {:.3}",
        e.mahalanobis_coverage_90
    );
    Ok(())
}
