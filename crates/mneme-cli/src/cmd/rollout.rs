//! `mneme rollout`: simulate a given action sequence on the arm and write the trajectory.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use mneme::env::arm::{Arm3, ArmConfig, Variant};
use mneme::env::{Env, Simulator};
use mneme::io::{Header, atomic_write, read_numeric_csv};

/// Arguments of `mneme rollout`.
#[derive(Args)]
pub struct RolloutArgs {
    /// Arm variant (actuation polarity): e1, e2, e3 or e4.
    #[arg(long, default_value = "e1")]
    variant: Variant,
    /// Initial joint angles q1,q2,q3 (rad); default: the nominal initial posture.
    #[arg(long, value_parser = parse_triple, allow_hyphen_values = true)]
    q0: Option<[f64; 3]>,
    /// Initial joint rates qd1,qd2,qd3 (rad/s); default: at rest.
    #[arg(long, value_parser = parse_triple, allow_hyphen_values = true)]
    qd0: Option<[f64; 3]>,
    /// CSV of actions, one row per control step, columns u1,u2,u3 (header optional).
    /// Values outside [-1, 1] are clipped.
    #[arg(long)]
    actions: PathBuf,
    /// Output CSV: t,q1,q2,q3,qd1,qd2,qd3,ee_x,ee_y per step (row 0 = initial state).
    #[arg(long)]
    out: PathBuf,
}

fn parse_triple(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected three comma-separated numbers, got `{s}`"));
    }
    let mut out = [0.0f64; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p.parse().map_err(|_| format!("`{p}` is not a number"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
    }
    Ok(out)
}

/// Reads the actions file: exactly the columns u1,u2,u3 (by name when there is a header).
fn read_actions(path: &Path) -> Result<Vec<[f64; 3]>> {
    let table = read_numeric_csv(path, Header::Optional)?;
    let columns: [usize; 3] = match &table.header {
        Some(names) => {
            let mut cols = [0; 3];
            for (c, name) in cols.iter_mut().zip(["u1", "u2", "u3"]) {
                *c = names.iter().position(|n| n == name).with_context(|| {
                    format!(
                        "{}:1: missing column `{name}` (header has: {})",
                        path.display(),
                        names.join(",")
                    )
                })?;
            }
            cols
        }
        None => {
            if let (Some(row), Some(line)) = (table.rows.first(), table.lines.first()) {
                if row.len() != 3 {
                    bail!(
                        "{}:{line}: expected 3 columns (u1,u2,u3), found {}",
                        path.display(),
                        row.len()
                    );
                }
            }
            [0, 1, 2]
        }
    };
    if table.rows.is_empty() {
        bail!("{}: no actions (the file has no data rows)", path.display());
    }
    Ok(table.rows.iter().map(|r| columns.map(|c| r[c])).collect())
}

/// Runs `mneme rollout`.
pub fn run(args: RolloutArgs) -> Result<()> {
    let actions = read_actions(&args.actions)?;
    let mut arm = Arm3::new(ArmConfig {
        variant: args.variant,
        ..Default::default()
    })?;
    let mut state = arm.state().to_vec();
    if let Some(q0) = args.q0 {
        state[..3].copy_from_slice(&q0);
    }
    if let Some(qd0) = args.qd0 {
        state[3..].copy_from_slice(&qd0);
    }
    arm.set_state(&state)?;
    let dt = arm.spec().dt;
    let mut csv = String::from("t,q1,q2,q3,qd1,qd2,qd3,ee_x,ee_y\n");
    let mut write_row = |step: usize, s: &[f64], arm: &Arm3| {
        let ee = arm.end_effector(s);
        let mut line = format!("{}", step as f64 * dt);
        for v in s.iter().chain(&ee) {
            let _ = write!(line, ",{v}");
        }
        csv.push_str(&line);
        csv.push('\n');
    };
    write_row(0, &state, &arm);
    for (k, u) in actions.iter().enumerate() {
        state = arm
            .step(u)
            .with_context(|| format!("simulating action row {}", k + 1))?;
        write_row(k + 1, &state, &arm);
    }
    atomic_write(&args.out, csv.as_bytes())?;
    eprintln!(
        "wrote {} states ({} s) to {}",
        actions.len() + 1,
        actions.len() as f64 * dt,
        args.out.display()
    );
    Ok(())
}
