//! CLI tests of `mneme table`: a sweep folder and a run folder gathered into one row, JSON, and
//! folders that hold no run or a corrupt summary.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;
mod common;
use common::mneme;

use mneme::report::{RunFigures, TableRow, sample_run, save_run};

#[test]
fn table_gathers_run_folders_and_sweeps() -> anyhow::Result<()> {
    let root = tempfile::tempdir()?;
    let sweep = root.path().join("sweep");
    let run = sample_run();
    for name in ["seed-0", "seed-1"] {
        fs::create_dir_all(sweep.join(name))?;
        save_run(&sweep.join(name), &run)?;
    }
    fs::create_dir_all(sweep.join("not-a-run"))?;
    let single = root.path().join("single");
    fs::create_dir_all(&single)?;
    save_run(&single, &run)?;
    let (sweep, single) = (sweep.to_str().unwrap(), single.to_str().unwrap());
    // The sweep's two runs and the single one, the first named twice: three runs.
    let first = format!("{sweep}/seed-0");
    let out = mneme(&["table", sweep, single, &first, "--label", "sample"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout)?;
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[..2].join("\n"), TableRow::markdown_header());
    let figures = RunFigures::of("x", &run.summary);
    let want = TableRow::new("sample", vec![figures.clone(), figures.clone(), figures]);
    assert_eq!(lines[2], want.markdown());
    assert!(
        lines[2].starts_with("| sample (3 runs) | 3 (3-3) |"),
        "{}",
        lines[2]
    );

    let out = mneme(&["table", sweep, "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    assert_eq!(v["runs"], 2);
    assert_eq!(v["per_run"].as_array().map(Vec::len), Some(2));
    assert_eq!(v["mpc_success"]["n"], 14);
    Ok(())
}

#[test]
fn folders_without_runs_and_corrupt_summaries_are_named_errors() -> anyhow::Result<()> {
    let root = tempfile::tempdir()?;
    let empty = root.path().join("empty");
    fs::create_dir_all(&empty)?;
    let out = mneme(&["table", empty.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("empty") && err.contains("no summary.json"),
        "{err}"
    );

    let bad = root.path().join("bad");
    fs::create_dir_all(&bad)?;
    fs::write(bad.join("summary.json"), "{\"seed\": 1")?;
    let out = mneme(&["table", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("summary.json"), "{err}");
    Ok(())
}
