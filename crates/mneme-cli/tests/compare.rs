//! `mneme compare` on a cheap experiment: one run folder per agent and seed on the identical
//! episodes, the tables, a resume that redoes nothing, and errors for unknown agents.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;

mod common;
use common::{CHEAP, mneme};

#[test]
fn compare_runs_each_agent_on_the_same_episodes_and_resumes() {
    let root = tempfile::tempdir().unwrap();
    let cfg = root.path().join("cheap.toml");
    fs::write(&cfg, CHEAP).unwrap();
    let out = root.path().join("cmp");
    let args = [
        "compare",
        "--agents",
        "memory,single_model",
        "--seeds",
        "4",
        "--config",
        cfg.to_str().unwrap(),
        "--schedule",
        "e1,e2,e1",
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    let first = mneme(&args);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(stdout.contains("| `memory` | 1 |"), "{stdout}");
    assert!(stdout.contains("| `single_model` | 1 |"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_slice(&fs::read(out.join("comparison.json")).unwrap()).unwrap();
    let agents: Vec<&str> = json["agents"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["agent"].as_str().unwrap())
        .collect();
    assert_eq!(agents, ["memory", "single_model"]);
    assert_eq!(json["seeds"], serde_json::json!([4]));
    for file in ["comparison.md", "comparison.svg", "comparison.png"] {
        assert!(out.join(file).is_file(), "{file}");
    }
    // The identical episodes: both agents' runs have the same schedule and targets.
    let episodes = |agent: &str| {
        let s: serde_json::Value =
            serde_json::from_slice(&fs::read(out.join(agent).join("seed-4/summary.json")).unwrap())
                .unwrap();
        let e: Vec<(String, String)> = s["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| (e["env"].to_string(), e["target"].to_string()))
            .collect();
        (s["schedule"].clone(), e)
    };
    assert_eq!(episodes("memory"), episodes("single_model"));
    // Run again: nothing is redone, the tables are the same.
    let table = fs::read(out.join("comparison.md")).unwrap();
    let again = mneme(&args);
    assert!(again.status.success());
    let stdout = String::from_utf8_lossy(&again.stdout);
    assert!(
        stdout.contains("memory seed 4: done already, skipped"),
        "{stdout}"
    );
    assert_eq!(fs::read(out.join("comparison.md")).unwrap(), table);
}

#[test]
fn an_unknown_agent_is_named_in_the_error() {
    let root = tempfile::tempdir().unwrap();
    let out_dir = root.path().join("c");
    let out = mneme(&[
        "compare",
        "--agents",
        "memory,oracel",
        "--seeds",
        "0",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("oracel") && stderr.contains("oracle_dynamics"),
        "{stderr}"
    );
    assert!(!out_dir.exists(), "nothing is created for a bad comparison");
}
