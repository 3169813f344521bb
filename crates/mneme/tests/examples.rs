//! The examples under `examples/`, run end to end.

#[path = "../examples/pendulum.rs"]
mod pendulum;

use mneme::memory::DecisionKind;

/// The pendulum whose motor polarity flips: one block per regime (each regime's first episode
/// inserted, every later one merged into that block), and success in each regime's episodes
/// after its first two (the README's "success after each environment's first two visits").
/// Measured with `cargo run --release -p mneme --example pendulum -- SEED`, seeds 0-9: the
/// decisions were these in all ten; of the 40 episodes after the first two of a regime, 39 ended
/// within 0.1 rad (the one miss at 0.111), so one miss in the 8 episodes of two seeds is allowed.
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
