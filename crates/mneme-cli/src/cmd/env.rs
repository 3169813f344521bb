//! `mneme env show` and `mneme env calibrate`: the arm's parameters and the PD baseline.

use anyhow::Result;
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use mneme::env::arm::pd::{JacobianPd, ReachReport, evaluate};
use mneme::env::arm::reach::{ReachConfig, ReachingTask};
use mneme::env::arm::{Arm3, ArmConfig, Variant};

/// Inspect the simulated arm.
#[derive(Subcommand)]
pub enum EnvCommand {
    /// Print every physical parameter of the arm.
    Show(ShowArgs),
    /// Run the Jacobian-transpose PD baseline on seeded targets and report its success rate.
    Calibrate(CalibrateArgs),
}

/// Arguments of `mneme env show`.
#[derive(Args)]
pub struct ShowArgs {
    /// Arm variant (actuation polarity): e1, e2, e3 or e4.
    #[arg(long, default_value = "e1")]
    variant: Variant,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Arguments of `mneme env calibrate`.
#[derive(Args)]
pub struct CalibrateArgs {
    /// Variants to evaluate, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "e1,e2,e3,e4")]
    variants: Vec<Variant>,
    /// Number of seeded targets per variant.
    #[arg(long, default_value_t = 200)]
    targets: usize,
    /// Time limit per target (s).
    #[arg(long, default_value_t = 0.8)]
    time: f64,
    /// Seed of the targets and initial postures.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs `mneme env ...`.
pub fn run(command: EnvCommand) -> Result<()> {
    match command {
        EnvCommand::Show(args) => show(args),
        EnvCommand::Calibrate(args) => {
            let reports = calibrate(&args.variants, args.targets, args.time, args.seed)?;
            if args.json {
                let map: serde_json::Map<String, serde_json::Value> = reports
                    .iter()
                    .map(|(v, r)| Ok((v.to_string(), serde_json::to_value(r)?)))
                    .collect::<Result<_>>()?;
                outln!("{}", serde_json::to_string_pretty(&map)?)?;
            } else {
                print_reports(&reports, args.time)?;
            }
            Ok(())
        }
    }
}

fn show(args: ShowArgs) -> Result<()> {
    let arm = Arm3::new(ArmConfig {
        variant: args.variant,
        ..Default::default()
    })?;
    let d = arm.description();
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&d)?)?;
        return Ok(());
    }
    let row = |name: &str, unit: &str, v: &[f64; 3]| {
        outln!(
            "{name:<16} {:>10.5} {:>10.5} {:>10.5}  {unit}",
            v[0],
            v[1],
            v[2]
        )
    };
    outln!(
        "arm3, variant {} (dt {} s, {} RK4 sub-steps)",
        d.variant,
        d.dt,
        d.substeps
    )?;
    outln!(
        "{:<16} {:>10} {:>10} {:>10}",
        "",
        "link 1",
        "link 2",
        "link 3"
    )?;
    row("link_lengths", "m", &d.link_lengths)?;
    row("link_masses", "kg", &d.link_masses)?;
    row("com_offsets", "m", &d.com_offsets)?;
    row("link_inertias", "kg m^2 (about COM)", &d.link_inertias)?;
    row("armature", "kg m^2", &d.armature)?;
    row("damping", "N m s/rad", &d.damping)?;
    row("torque_limits", "N m", &d.torque_limits)?;
    for (i, r) in d.actuation.iter().enumerate() {
        let name = if i == 0 { "actuation" } else { "" };
        row(
            name,
            if i == 0 {
                "tau = P diag(tau_max) u"
            } else {
                ""
            },
            r,
        )?;
    }
    outln!(
        "payload_mass {} kg, damping_scale {}",
        d.payload_mass,
        d.damping_scale
    )?;
    Ok(())
}

/// Runs the PD baseline over `variants` with a progress bar; shared with `mneme run`.
pub fn calibrate(
    variants: &[Variant],
    targets: usize,
    time: f64,
    seed: u64,
) -> Result<Vec<(Variant, ReachReport)>> {
    let bar = ProgressBar::new((variants.len() * targets) as u64).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} targets")?
            .progress_chars("=> "),
    );
    bar.set_prefix("PD baseline");
    let mut reports = Vec::new();
    for &variant in variants {
        let mut arm = Arm3::new(ArmConfig {
            variant,
            ..Default::default()
        })?;
        let task = ReachingTask::new(ReachConfig::default(), arm.params())?;
        let report = evaluate(
            &mut arm,
            &task,
            &JacobianPd::default(),
            targets,
            time,
            seed,
            &mut || bar.inc(1),
        )?;
        reports.push((variant, report));
    }
    bar.finish_and_clear();
    Ok(reports)
}

/// Prints one line per variant.
pub fn print_reports(reports: &[(Variant, ReachReport)], time: f64) -> std::io::Result<()> {
    outln!("variant  success (within {time} s)  median time  max time  mean final distance")?;
    for (v, r) in reports {
        let fmt = |t: Option<f64>| t.map_or("-".to_string(), |t| format!("{t:.2} s"));
        outln!(
            "{v:<8} {:>3}/{:<3} = {:>5.1}%        {:>11}  {:>8}  {:.4} m",
            r.successes,
            r.targets,
            100.0 * r.success_rate,
            fmt(r.median_time_s),
            fmt(r.max_time_s),
            r.mean_final_distance_m
        )?;
    }
    Ok(())
}
