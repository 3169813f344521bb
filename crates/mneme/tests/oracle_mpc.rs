//! iCEM at its default settings, planning over the true arm (the oracle), reaches seeded targets
//! within the 1 s episode in every variant. The full 200 targets per variant are in
//! `mneme bench --oracle-targets 200`; this is the small seeded version.
//!
//! Threshold: at least 4 of 5 targets per variant within 1 s (100 control steps). The bench
//! target is >= 95% and the measured rate is higher (see the closing note of issue 5); one miss
//! in five is allowed so that harmless numeric changes (summation order, FMA) that move a seeded
//! trajectory across the 2 cm line do not break the test, while a broken planner, rollout or
//! oracle (e.g. a wrong actuation sign, which sends the arm the wrong way) reaches almost none.
//! Planning over the wrong variant's oracle is checked to fail, so the test can fail.

use anyhow::Result;
use mneme::env::arm::reach::{ReachConfig, ReachingTask};
use mneme::env::arm::{Arm3, ArmConfig, Variant};
use mneme::env::{Env, Task};
use mneme::plan::{Mpc, MpcSettings, Oracle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const TARGETS: usize = 5;

fn arm(variant: Variant) -> Result<Arm3> {
    Ok(Arm3::new(ArmConfig {
        variant,
        ..Default::default()
    })?)
}

/// Runs target `i` in `variant`, planning over `model_variant`'s true dynamics; returns the
/// time (s) at which the end effector first came within the success radius, if it did.
fn reach(variant: Variant, model_variant: Variant, i: u64) -> Result<Option<f64>> {
    let mut env = arm(variant)?;
    let task = ReachingTask::new(ReachConfig::default(), env.params())?;
    let mut model = Oracle::new(arm(model_variant)?);
    let mut mpc = Mpc::new(&MpcSettings::default(), env.spec())?;
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    rng.set_stream(i);
    let goal = task.sample_goal(&mut rng);
    let mut state = env.reset(&mut rng);
    mpc.reset();
    for step in 1..=task.config().episode_steps {
        let u = mpc
            .act(&mut model, &task, &state, &goal, &mut rng)?
            .to_vec();
        state = env.step(&u)?;
        if task.is_success(&state, &goal) {
            return Ok(Some(step as f64 * env.spec().dt));
        }
    }
    Ok(None)
}

fn check(variant: Variant) -> Result<()> {
    let times: Vec<Option<f64>> = (0..TARGETS as u64)
        .map(|i| reach(variant, variant, i))
        .collect::<Result<_>>()?;
    let reached = times.iter().flatten().count();
    assert!(
        reached + 1 >= TARGETS,
        "{variant}: reached {reached}/{TARGETS} within 1 s: {times:?}"
    );
    Ok(())
}

#[test]
fn oracle_icem_reaches_e1_targets() -> Result<()> {
    check(Variant::E1)
}

#[test]
fn oracle_icem_reaches_e2_targets() -> Result<()> {
    check(Variant::E2)
}

#[test]
fn oracle_icem_reaches_e3_targets() -> Result<()> {
    check(Variant::E3)
}

#[test]
fn oracle_icem_reaches_e4_targets() -> Result<()> {
    check(Variant::E4)
}

/// The same planner over the wrong variant's dynamics (e1's model driving the e2 arm, whose
/// first two actuators are reversed) should not reach the targets: the test above can fail.
#[test]
fn planning_over_the_wrong_variant_fails() -> Result<()> {
    let reached = (0..2u64)
        .map(|i| reach(Variant::E2, Variant::E1, i))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .count();
    assert_eq!(reached, 0, "e1's oracle should not control the e2 arm");
    Ok(())
}
