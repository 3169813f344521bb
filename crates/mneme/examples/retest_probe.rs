//! Every block of a saved memory retested against every other, as `memory.consolidate` tests
//! them (docs/EXPERIMENTS.md, "Revisiting decisions"): `cargo run --release -p mneme --example
//! retest_probe -- MEMORY_DIR...` prints per ordered pair the block, the block it is tested
//! against, both folds' p-values, the pooled p-value and the mean effect (nats per transition).

use anyhow::Result;
use mneme::memory::{HeldOutSettings, Memory, absorb_test};

fn main() -> Result<()> {
    for dir in std::env::args().skip(1) {
        let memory = Memory::load(std::path::Path::new(&dir))?;
        let c = memory.config();
        let settings = HeldOutSettings {
            student_dof: c.held_out_dof,
            tolerance: c.held_out_tolerance,
            start_rows: 0,
        };
        for b in memory.blocks() {
            let lengths: Vec<usize> = b.history.iter().map(|e| e.transitions).collect();
            for a in memory.blocks().iter().filter(|a| a.id != b.id) {
                let (t, pooled) = absorb_test(
                    a.id,
                    &a.predictive(),
                    &b.data,
                    &b.reference,
                    &lengths,
                    settings,
                )?;
                println!(
                    "{dir} {} ({} eps) against {} ({} eps): p {:.3} {:.3} pooled {pooled:.3} \
                     effect {:+.2}",
                    b.id,
                    b.history.len(),
                    a.id,
                    a.history.len(),
                    t.p_forward,
                    t.p_backward,
                    t.effect
                );
            }
        }
    }
    Ok(())
}
