//! The merge decision on the arm's own data, drawn the way the experiment draws it: episode 0
//! explores e1 with colored-noise torques around the reset posture, episode 1 is an MPC reach
//! to a random target in e1 (the same dynamics in another region of the state space), episode 2
//! the same in e2 (two actuators' polarity reversed), episode 3 e2 again. So each merge goes
//! into a block of a single episode.
//!
//! Expected: episode 1 merges into block 0, episode 2 is inserted as block 1, episode 3 merges
//! into block 1. Evidence: `mneme run --schedule e1,e1,e2,e2 --seed N` at b780c6f made exactly
//! these decisions for N = 1, 2, 3, 4 (seed 0 is the story test's); the test runs seed 1 (about
//! 60 s in the test profile, so CI stays short).

use mneme::env::arm::Variant;
use mneme::experiment::{ExperimentConfig, ScheduleKind, run};
use mneme::report::MemoryAction;

#[test]
fn same_dynamics_merge_and_a_polarity_switch_is_inserted() -> mneme::Result<()> {
    let mut config = ExperimentConfig {
        seed: 1,
        ..ExperimentConfig::default()
    };
    config.schedule.kind = ScheduleKind::Explicit;
    config.schedule.envs = vec![Variant::E1, Variant::E1, Variant::E2, Variant::E2];
    let out = run(&config, &mut |_| {})?;
    let got: Vec<(MemoryAction, usize)> = out
        .record
        .summary
        .episodes
        .iter()
        .map(|e| (e.memory_decision.action, e.memory_decision.block))
        .collect();
    use MemoryAction::{Inserted, Merged};
    assert_eq!(
        got,
        [(Inserted, 0), (Merged, 0), (Inserted, 1), (Merged, 1)]
    );
    Ok(())
}
