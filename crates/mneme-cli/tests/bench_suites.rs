//! `mneme bench` knows the network, blr, memory and agent suites (the suites themselves run in
//! release, by hand: they take minutes in a debug build).

use std::process::Command;

use anyhow::{Context, Result};

#[test]
fn bench_lists_every_suite() -> Result<()> {
    let out = Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(["bench", "--suite", "no-such-suite"])
        .output()
        .context("running mneme")?;
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for suite in ["network", "blr", "memory", "agent"] {
        assert!(err.contains(suite), "{suite} missing from: {err}");
    }
    Ok(())
}
