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

//!
//! The Gaussian-process Bayes factor (`merge_test = "gp_bayes_factor"`, no tolerance) makes the
//! same decisions: measured with `mneme sweep --seeds 1..4 --schedule e1,e1,e2,e2` at the
//! defaults, whose merge test it is (docs/EXPERIMENTS.md, "One smooth function or two"); the
//! test runs seed 1 and checks that each reason names the factor that decided.

use mneme::env::arm::Variant;
use mneme::experiment::{ExperimentConfig, ScheduleKind, run};
use mneme::memory::MergeTest;
use mneme::report::MemoryAction;

#[test]
fn same_dynamics_merge_and_a_polarity_switch_is_inserted() -> mneme::Result<()> {
    decisions_are_as_expected(MergeTest::HeldOut)
}

#[test]
fn the_gp_bayes_factor_merges_the_same_dynamics_and_inserts_a_polarity_switch() -> mneme::Result<()>
{
    decisions_are_as_expected(MergeTest::GpBayesFactor)
}

/// Runs seed 1 of `e1,e1,e2,e2` with `test` and checks the four decisions.
fn decisions_are_as_expected(test: MergeTest) -> mneme::Result<()> {
    let mut config = ExperimentConfig {
        seed: 1,
        ..ExperimentConfig::default()
    };
    config.memory.merge_test = test;
    config.schedule.kind = ScheduleKind::Explicit;
    config.schedule.envs = vec![Variant::E1, Variant::E1, Variant::E2, Variant::E2];
    let out = run(&config, &mut |_| {})?;
    if test == MergeTest::GpBayesFactor {
        // The reason names the factor that decided: the chosen block's, or when inserted the
        // best block's (the largest), with its sign.
        for e in &out.record.summary.episodes[1..] {
            let d = &e.memory_decision;
            let bf = |t: &&mneme::memory::ChiSquareTest| t.log_bayes_factor.unwrap_or(f64::NAN);
            let test = match d.action {
                MemoryAction::Merged => d.tests.iter().find(|t| t.block == d.block),
                _ => d
                    .tests
                    .iter()
                    .filter(|t| bf(t).is_finite())
                    .max_by(|a, b| bf(a).total_cmp(&bf(b))),
            };
            let decisive = test.map_or(f64::NAN, |t| bf(&t));
            assert!(decisive.is_finite(), "no factor recorded: {:?}", d.tests);
            // Its outputs' factors, which sum to it, are in the record and the reason.
            let per_output = test.and_then(|t| t.per_output.clone()).unwrap_or_default();
            assert_eq!(per_output.len(), 6, "{:?}", d.tests);
            let sum: f64 = per_output.iter().sum();
            assert!((sum - decisive).abs() <= 1e-9 * decisive.abs().max(1.0));
            let listed: Vec<String> = per_output.iter().map(|v| format!("{v:+.1}")).collect();
            assert!(
                d.reason
                    .contains(&format!("per output {}", listed.join(" "))),
                "{}",
                d.reason
            );
            assert_eq!(
                decisive > 0.0,
                d.action == MemoryAction::Merged,
                "{}",
                d.reason
            );
            assert!(
                d.reason.contains(&format!("is {decisive:+.1} nats")),
                "{decisive}: {}",
                d.reason
            );
        }
    }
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
