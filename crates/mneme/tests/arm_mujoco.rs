//! The Rust arm against a golden MuJoCo trajectory (fixture made by `tools/mujoco_golden.py`).

use mneme::env::arm::{Arm3, ArmConfig, ArmDescription};
use mneme::env::{Env, Simulator};
use mneme::io::{Header, parse_numeric_csv};

const PARAMS: &str = include_str!("fixtures/mujoco_golden_params.json");
const TRAJECTORY: &str = include_str!("fixtures/mujoco_golden.csv");

#[test]
fn fixture_was_made_from_the_current_default_arm() -> anyhow::Result<()> {
    let fixture: ArmDescription = serde_json::from_str(PARAMS)?;
    let current = Arm3::new(ArmConfig::default())?.description();
    assert_eq!(
        fixture, current,
        "default arm parameters changed: regenerate the fixture (see tools/mujoco_golden.py)"
    );
    Ok(())
}

#[test]
fn matches_mujoco_rk4_over_two_seconds_of_random_torques() -> anyhow::Result<()> {
    let table = parse_numeric_csv(TRAJECTORY, "mujoco_golden.csv", Header::Required)?;
    assert_eq!(
        table.rows.len(),
        201,
        "2 s at dt = 0.01 plus the initial state"
    );
    let mut arm = Arm3::new(ArmConfig::default())?;
    arm.set_state(&table.rows[0][4..10])?;
    let mut max_dq: f64 = 0.0;
    let mut max_dqd: f64 = 0.0;
    for row in &table.rows[1..] {
        let state = arm.step(&row[1..4])?;
        for i in 0..3 {
            max_dq = max_dq.max((state[i] - row[4 + i]).abs());
            max_dqd = max_dqd.max((state[3 + i] - row[7 + i]).abs());
        }
    }
    println!("max |dq| = {max_dq:.3e} rad, max |dqdot| = {max_dqd:.3e} rad/s over 2 s");
    assert!(max_dq < 1e-9, "max |dq| = {max_dq:e}");
    assert!(max_dqd < 1e-8, "max |dqdot| = {max_dqd:e}");
    Ok(())
}
