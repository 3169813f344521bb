//! The examples under `examples/`, run end to end.

#[path = "../examples/bring_your_own.rs"]
mod bring_your_own;
#[path = "../examples/pendulum.rs"]
mod pendulum;

use mneme::memory::DecisionKind;

/// The pendulum whose motor polarity flips: one block per regime (each regime's first episode
/// inserted, every later one merged into that block), and success in each regime's episodes
/// after its first two (the README's "success after each environment's first two visits").
/// Measured with `cargo run --release -p mneme --example pendulum -- SEED`, seeds 0-9: the
/// decisions were these in all ten; of the 40 episodes after the first two of a regime, 39 ended
/// within 0.1 rad (the one miss at 0.111), so one miss in the 8 episodes of two seeds is allowed.
/// The same with the Gaussian-process Bayes factor, the default merge test since 2026-12-25:
/// these decisions in 10 of 10 seeds, 39 of the 40 episodes within 0.1 rad.
#[test]
fn pendulum_forms_one_block_per_regime() -> mneme::Result<()> {
    let mut reached = 0;
    let mut judged = 0;
    for seed in [0, 1] {
        let (episodes, blocks) = pendulum::run(seed)?;
        assert_eq!(blocks, 2, "seed {seed}: {episodes:?}");
        let mut first_block = [None, None];
        let mut seen = [0, 0];
        for (i, e) in episodes.iter().enumerate() {
            let regime = usize::from(e.polarity < 0.0);
            match first_block[regime] {
                None => {
                    assert_eq!(e.decision.0, DecisionKind::Inserted, "seed {seed} ep {i}");
                    first_block[regime] = Some(e.decision.1);
                }
                Some(b) => {
                    assert_eq!(e.decision, (DecisionKind::Merged, b), "seed {seed} ep {i}");
                }
            }
            seen[regime] += 1;
            if seen[regime] > 2 {
                judged += 1;
                reached += usize::from(e.final_error <= pendulum::SUCCESS_RAD);
            }
        }
    }
    assert_eq!(judged, 8);
    assert!(reached >= 7, "{reached} of {judged} reached");
    Ok(())
}

/// The point robot of `bring_your_own.rs`: its first episode (exploration) inserted, every later
/// one, after the memory was saved and loaded, merged into that block, and the last one ending
/// near its goal. Measured with `cargo run --release -p mneme --example bring_your_own -- SEED`,
/// seeds 0-5: these decisions in all six, the fourth episode within 0.013-0.049 m; asserted
/// within 0.1 m.
#[test]
fn bring_your_own_system_keeps_one_block_across_sessions() -> mneme::Result<()> {
    let dir = tempfile::tempdir().map_err(|e| mneme::Error::io("tempdir", e))?;
    let episodes = bring_your_own::run(0, 4, dir.path())?;
    assert_eq!(episodes[0].0.action, DecisionKind::Inserted);
    for (i, (d, _)) in episodes.iter().enumerate().skip(1) {
        assert_eq!(
            (d.action, d.block),
            (DecisionKind::Merged, 0),
            "episode {i}"
        );
    }
    let last = episodes[3].1;
    assert!(last <= 0.1, "final distance {last} m");
    Ok(())
}
