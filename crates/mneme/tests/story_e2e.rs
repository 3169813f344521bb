//! The paper's story end to end: the seed's Fig. 1 schedule (`e1 e1 e1 e2 e2 e2 e1`) with every
//! other setting at its default, seed 0, run twice.
//!
//! Asserted, with the evidence behind each: the same schedule through `mneme run --schedule
//! e1,e1,e1,e2,e2,e2,e1 --seed N` for N = 0..7 with the defaults of the commit that adapted the
//! blocks within each episode and widened the window to the whole episode. Every claim below
//! held on all eight seeds unless said otherwise, so the test is not a lucky seed (and again with
//! the Gaussian-process Bayes factor as the merge test, the default since 2026-12-25:
//! `mneme sweep --seeds 0..7 --schedule e1,e1,e1,e2,e2,e2,e1`, the same decisions in all eight
//! and every claim as below):
//! - e1 is reached by episode 2 (8 of 8, all in episode 1);
//! - the switch to e2 (episode 3) inserts a new block (8 of 8), which reaches the target by
//!   episode 5, within two episodes of the switch (8 of 8);
//! - on the return to e1 (episode 6) the e1 block is selected from step 1 to the episode's end
//!   (8 of 8; step 1 is the first step after a transition is seen);
//! - the memory ends with exactly two blocks, each of one environment (8 of 8);
//! - the episodes after each environment's first two visits (2, 5 and 6) all reach the target
//!   (7 of 8: seed 3 missed episode 6).
//! - the same seed gives a byte-identical `summary.json`.

use mneme::env::arm::Variant;
use mneme::experiment::{ExperimentConfig, RunOutput, ScheduleKind, run};
use mneme::report::{MemoryAction, Summary};

fn fig1_run() -> mneme::Result<RunOutput> {
    let mut config = ExperimentConfig::default();
    config.schedule.kind = ScheduleKind::Explicit;
    config.schedule.envs = [1, 1, 1, 2, 2, 2, 1]
        .map(|e| if e == 1 { Variant::E1 } else { Variant::E2 })
        .to_vec();
    run(&config, &mut |_| {})
}

/// The successes of the MPC episodes after each environment's first two visits (episode 0
/// counts as a visit of e1).
fn late_successes(summary: &Summary) -> Vec<(usize, bool)> {
    let mut seen: Vec<&str> = Vec::new();
    let mut out = Vec::new();
    for e in &summary.episodes {
        seen.push(&e.env);
        if e.index > 0 && seen.iter().filter(|s| **s == e.env).count() > 2 {
            out.push((e.index, e.success));
        }
    }
    out
}

#[test]
fn the_papers_story_holds_on_its_schedule() -> mneme::Result<()> {
    let out = fig1_run()?;
    let s = &out.record.summary;
    let eps = &s.episodes;
    assert_eq!(eps.len(), 7);
    assert!(eps[1].success || eps[2].success, "e1 reached by episode 2");

    let switch = &eps[3].memory_decision;
    assert_eq!(switch.action, MemoryAction::Inserted, "the switch to e2");
    let e2_block = switch.block;
    assert!(eps[4].success || eps[5].success, "the new block reaches");
    assert!(
        eps[4..=5]
            .iter()
            .all(|e| e.memory_decision.action == MemoryAction::Merged
                && e.memory_decision.block == e2_block),
        "e2's later episodes join its block"
    );

    let back = &s.metrics.switch_detection_steps.episodes;
    assert_eq!(back.len(), 1, "one return to a remembered environment");
    assert_eq!((back[0].episode, back[0].block), (6, Some(0)));
    let stays = back[0].step.expect("the e1 block is selected to the end");
    assert!(stays <= 2, "re-engaged within 2 steps, got {stays}");
    assert!(eps[6].blocks_used[stays..].iter().all(|&b| b == 0));

    assert_eq!(s.memory.blocks, 2, "one block per environment");
    assert_eq!(s.metrics.redundant_blocks, 0);
    for b in &s.memory.block_envs {
        assert!(b.purity >= 0.95, "block {b:?}");
    }
    let late = late_successes(s);
    assert_eq!(late.iter().map(|l| l.0).collect::<Vec<_>>(), [2, 5, 6]);
    assert!(late.iter().all(|l| l.1), "late episodes: {late:?}");

    let again = fig1_run()?;
    let json = |o: &RunOutput| serde_json::to_string(&o.record.summary).unwrap_or_default();
    assert_eq!(json(&out), json(&again), "same seed, same summary.json");
    Ok(())
}
