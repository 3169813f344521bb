//! `mneme sweep` on a cheap experiment: one folder per seed, the same bytes as `mneme run`,
//! and a resume that skips finished seeds and redoes deleted, truncated and partial ones.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;
use std::path::Path;
use std::process::Output;

mod common;
use common::{CHEAP, mneme};

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn summary(dir: &Path) -> Vec<u8> {
    fs::read(dir.join("summary.json")).unwrap()
}

#[test]
fn sweep_runs_each_seed_once_and_resumes() {
    let root = tempfile::tempdir().unwrap();
    let cfg = root.path().join("cheap.toml");
    fs::write(&cfg, CHEAP).unwrap();
    let (cfg, sweep) = (cfg.to_str().unwrap(), root.path().join("sweep"));
    let sweep_arg = sweep.to_str().unwrap();
    let common = ["--config", cfg, "--schedule", "e1,e1,e2"];
    let sweep_cmd = |extra: &[&str]| {
        let mut args = vec![
            "sweep", "--seeds", "0..2", "--out", sweep_arg, "--jobs", "2",
        ];
        args.extend_from_slice(&common);
        args.extend_from_slice(extra);
        mneme(&args)
    };
    ok(&sweep_cmd(&[]));
    let seed = |n: u64| sweep.join(format!("seed-{n}"));
    for n in 0..=2 {
        assert!(seed(n).join("steps.csv").exists() && seed(n).join("memory").is_dir());
    }
    // A seed's folder holds what `mneme run --seed` writes.
    let single = root.path().join("single");
    let mut args = vec!["run", "--seed", "1", "--out", single.to_str().unwrap()];
    args.extend_from_slice(&common);
    ok(&mneme(&args));
    assert_eq!(summary(&seed(1)), summary(&single));
    let before = summary(&seed(0));

    // Seed 1 deleted with a partial folder left by a killed sweep, seed 2 truncated.
    fs::remove_dir_all(seed(1)).unwrap();
    fs::create_dir_all(sweep.join(".seed-1.partial")).unwrap();
    fs::write(sweep.join(".seed-1.partial/steps.csv"), "episode,st").unwrap();
    let text = fs::read_to_string(seed(2).join("summary.json")).unwrap();
    fs::write(seed(2).join("summary.json"), &text[..text.len() / 2]).unwrap();
    let stdout = ok(&sweep_cmd(&[]));
    assert!(stdout.contains("seed 0: done already, skipped"), "{stdout}");
    assert!(stdout.contains("3 runs, 2 new"), "{stdout}");
    assert_eq!(summary(&seed(0)), before, "a finished seed is never redone");
    assert_eq!(summary(&seed(1)), summary(&single));
    assert_eq!(summary(&seed(2)).len(), text.len());
    assert!(!sweep.join(".seed-1.partial").exists());
    // The sweep's folders are what `mneme table` gathers.
    let table = ok(&mneme(&["table", sweep_arg, "--no-header"]));
    assert!(table.starts_with("| runs (3 runs) |"), "{table}");
}

#[test]
fn bad_seeds_and_configs_fail_before_any_run() {
    let root = tempfile::tempdir().unwrap();
    let out_dir = root.path().join("s");
    let out = mneme(&[
        "sweep",
        "--seeds",
        "3..1",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seeds"));
    let out = mneme(&[
        "sweep",
        "--seeds",
        "0..1",
        "--schedule",
        "e1,e9",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(!out_dir.exists(), "nothing is created for a bad sweep");
}
