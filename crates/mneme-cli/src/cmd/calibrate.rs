//! `mneme calibrate RUN_DIR`: how calibrated the world model's predictive is on data of the same
//! dynamics that it has not seen, per environment of a run (see
//! `mneme::experiment::calibration_study`); writes `calibration.json` into the run folder.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use mneme::experiment::{ExperimentConfig, calibration_study};
use mneme::io::atomic_write;
use mneme::memory::Memory;
use mneme::model::Evaluation;
use mneme::report::{CALIBRATION_FILE, CalibrationStudy, read_summary};

/// Arguments of `mneme calibrate`.
#[derive(Args)]
pub struct CalibrateArgs {
    /// The run folder (holding config.toml, summary.json and memory/).
    run_dir: PathBuf,
    /// Episodes of each environment to fit on (its first ones); the rest are held out.
    #[arg(long, default_value_t = mneme::experiment::CALIBRATION_FIT_EPISODES)]
    fit_episodes: usize,
    /// Training seed of the fitted models.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the study as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

fn row(label: &str, e: Option<&Evaluation>) -> String {
    match e {
        None => format!("  {label:<6} -"),
        Some(e) => {
            let c90 = &e.coverage["90"];
            let (lo, hi) = c90
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(*v), b.max(*v))
                });
            format!(
                "  {label:<6} rows {:>5}  nll {:>9.2}  90% per output {lo:.2}-{hi:.2}  ellipsoid90 {:.2}",
                e.rows, e.nll, e.mahalanobis_coverage_90
            )
        }
    }
}

fn print_table(study: &CalibrationStudy) -> std::io::Result<()> {
    for env in &study.envs {
        outln!(
            "{}: fitted on episodes {:?}, later episodes {:?}",
            env.env,
            env.fit_episodes,
            env.later_episodes
        )?;
        for m in &env.methods {
            outln!("  {} (kappa {:.3})", m.method.name(), m.scale)?;
            outln!("{}", row("later", m.later.as_ref()))?;
            outln!("{}", row("other", m.other.as_ref()))?;
        }
    }
    Ok(())
}

/// Runs `mneme calibrate`.
pub fn run(args: CalibrateArgs) -> Result<()> {
    let dir = &args.run_dir;
    let config_path = dir.join(mneme::experiment::CONFIG_FILE);
    let text = std::fs::read_to_string(&config_path)
        .with_context(|| format!("reading {}", config_path.display()))?;
    let config = ExperimentConfig::from_toml(&text, &config_path.display().to_string())?;
    let summary = read_summary(&dir.join(mneme::report::SUMMARY_FILE))?;
    let memory = Memory::load(&dir.join(mneme::experiment::MEMORY_DIR))?;
    let study = calibration_study(
        &memory,
        &summary.schedule,
        &config.memory.model,
        args.fit_episodes,
        args.seed,
    )?;
    let json = serde_json::to_string_pretty(&study).context("serialising the study")?;
    atomic_write(&dir.join(CALIBRATION_FILE), json.as_bytes())?;
    if args.json {
        outln!("{json}")?;
    } else {
        print_table(&study)?;
        outln!("wrote {}", dir.join(CALIBRATION_FILE).display())?;
    }
    Ok(())
}
