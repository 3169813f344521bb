//! CLI tests of `mneme env show` and `mneme rollout`, including bad input files.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::mneme;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn env_show_json_has_every_physical_parameter() -> anyhow::Result<()> {
    let out = mneme(&["env", "show", "--variant", "e2", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    for key in [
        "link_lengths",
        "link_masses",
        "com_offsets",
        "link_inertias",
        "armature",
        "damping",
        "torque_limits",
    ] {
        let arr = v[key].as_array().map(Vec::len);
        assert_eq!(arr, Some(3), "{key}");
    }
    assert_eq!(v["link_lengths"][0], 0.4);
    assert_eq!(v["com_offsets"][1], 0.15);
    assert_eq!(v["dt"], 0.01);
    assert_eq!(v["substeps"], 4);
    let actuation: Vec<Vec<f64>> = serde_json::from_value(v["actuation"].clone())?;
    assert_eq!(
        actuation,
        vec![
            vec![-1.0, 0.0, 0.0],
            vec![0.0, -1.0, 0.0],
            vec![0.0, 0.0, 1.0]
        ]
    );
    let text = mneme(&["env", "show"]);
    assert!(text.status.success());
    assert!(String::from_utf8_lossy(&text.stdout).contains("torque_limits"));
    Ok(())
}

#[test]
fn unknown_variant_fails_with_a_clear_message() {
    let out = mneme(&["env", "show", "--variant", "e9"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("unknown variant `e9`"),
        "{}",
        stderr(&out)
    );
}

fn rollout(dir: &Path, actions: &str, extra: &[&str]) -> (Output, String) {
    let input = dir.join("actions.csv");
    let out = dir.join("traj.csv");
    std::fs::write(&input, actions).expect("write actions");
    let _ = std::fs::remove_file(&out);
    let mut args = vec![
        "rollout",
        "--actions",
        input.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let o = mneme(&args);
    let traj = std::fs::read_to_string(&out).unwrap_or_default();
    (o, traj)
}

#[test]
fn rollout_writes_one_row_per_step_plus_the_initial_state() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let (o, with_header) = rollout(
        dir.path(),
        "u1,u2,u3\n0.5,-0.5,1\n1,1,1\n0,0,0\n",
        &["--q0", "-0.5,0.2,0.1", "--qd0", "0,0,1", "--variant", "e3"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<&str> = with_header.lines().collect();
    assert_eq!(lines[0], "t,q1,q2,q3,qd1,qd2,qd3,ee_x,ee_y");
    assert_eq!(lines.len(), 5, "header + initial state + 3 steps");
    let row0: Vec<f64> = lines[1]
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    assert_eq!(&row0[..7], &[0.0, -0.5, 0.2, 0.1, 0.0, 0.0, 1.0]);
    let last: Vec<f64> = lines[4]
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    assert!((last[0] - 0.03).abs() < 1e-12);
    assert!(last.iter().all(|v| v.is_finite()));
    // The same actions without a header, columns reordered by name in a header: same result.
    let (_, no_header) = rollout(
        dir.path(),
        "0.5,-0.5,1\n1,1,1\n0,0,0\n",
        &["--q0", "-0.5,0.2,0.1", "--qd0", "0,0,1", "--variant", "e3"],
    );
    assert_eq!(no_header, with_header);
    let (_, reordered) = rollout(
        dir.path(),
        "u3,u1,u2\n1,0.5,-0.5\n1,1,1\n0,0,0\n",
        &["--q0", "-0.5,0.2,0.1", "--qd0", "0,0,1", "--variant", "e3"],
    );
    assert_eq!(reordered, with_header);
    Ok(())
}

#[test]
fn rollout_rejects_bad_files_naming_the_line() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    for (actions, needle) in [
        ("u1,u2\n0.1,0.2\n", "missing column `u3`"),
        ("0.1,0.2\n0.3,0.4\n", ":1: expected 3 columns"),
        (
            "u1,u2,u3\n0.1,0.2,0.3\n0.1,zero,0.3\n",
            ":3: column 2: `zero` is not a number",
        ),
        ("0.1,0.2,0.3\n0.1,0.2\n", ":2: expected 3 columns, found 2"),
        (
            "u1,u2,u3\n0.1,0.2,0.3\n\nNaN,0,0\n",
            ":4: column 1: `NaN` is not finite",
        ),
        ("u1,u2,u3\n", "no actions"),
    ] {
        let (o, traj) = rollout(dir.path(), actions, &[]);
        assert!(!o.status.success(), "{actions:?} should fail");
        assert!(stderr(&o).contains(needle), "{actions:?}: {}", stderr(&o));
        assert!(traj.is_empty(), "no output is written on failure");
    }
    let missing = mneme(&[
        "rollout",
        "--actions",
        "/nonexistent/a.csv",
        "--out",
        "/tmp/x.csv",
    ]);
    assert!(!missing.status.success());
    assert!(stderr(&missing).contains("/nonexistent/a.csv"));
    let bad_q0 = mneme(&[
        "rollout",
        "--actions",
        "a.csv",
        "--out",
        "b.csv",
        "--q0",
        "1,2",
    ]);
    assert!(!bad_q0.status.success());
    assert!(stderr(&bad_q0).contains("three comma-separated"));
    Ok(())
}

/// Output into a pipe whose reader has gone (`mneme ... | head`) ends the command quietly:
/// success, no panic message.
#[test]
fn output_to_a_closed_pipe_ends_quietly() {
    use std::process::Stdio;
    for args in [&["env", "show", "--json"][..], &["env", "show"][..]] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_mneme"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the mneme binary runs");
        drop(child.stdout.take()); // the reader goes before anything is written
        let out = child.wait_with_output().expect("it ends");
        let err = stderr(&out);
        assert!(out.status.success(), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// An error names its cause once (it was "No such file or directory (os error 2): No such
/// file or directory (os error 2)").
#[test]
fn a_missing_file_is_named_once() {
    let out = mneme(&["memory", "inspect", "/nonexistent/mneme-memory"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("/nonexistent/mneme-memory"), "{err}");
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}
