//! `mneme eval`: NLL, RMSE and coverage of a trained world model on a labelled CSV, in original
//! units, under the full predictive (aleatoric + epistemic per row).

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use mneme::model::WorldModel;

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
    /// Print one JSON object (`rows`, `nll`, `rmse`, `coverage`, `mahalanobis_coverage_90`,
    /// `mean_aleatoric_var`, `mean_epistemic_var`).
    #[arg(long)]
    pub json: bool,
}

/// Runs `mneme eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let model = WorldModel::load(&args.model)?;
    let (data, _) = load_transitions(&args.data)?;
    if data.input_dim() != model.input_dim() || data.output_dim() != model.output_dim() {
        bail!(
            "{} has {} inputs and {} outputs, the model in {} expects {} and {}",
            args.data.display(),
            data.input_dim(),
            data.output_dim(),
            args.model.display(),
            model.input_dim(),
            model.output_dim()
        );
    }
    let e = model.evaluate(&data)?;
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&e).context("serialising the evaluation")?
        )?;
        return Ok(());
    }
    outln!("rows: {}", e.rows)?;
    outln!(
        "mean NLL per row (nats, original units, full predictive): {:.4}",
        e.nll
    )?;
    outln!("output      rmse   cov50   cov90   cov95")?;
    for j in 0..model.output_dim() {
        let cov = |k: &str| {
            e.coverage
                .get(k)
                .and_then(|v| v.get(j))
                .copied()
                .unwrap_or(f64::NAN)
        };
        outln!(
            "y{:<5} {:>10.4} {:>7.3} {:>7.3} {:>7.3}",
            j + 1,
            e.rmse[j],
            cov("50"),
            cov("90"),
            cov("95")
        )?;
    }
    outln!(
        "90% Mahalanobis ellipsoid coverage: {:.3}",
        e.mahalanobis_coverage_90
    )?;
    outln!(
        "mean variance per output (trace / p): aleatoric {:.4e}, epistemic {:.4e}",
        e.mean_aleatoric_var,
        e.mean_epistemic_var
    )?;
    Ok(())
}
