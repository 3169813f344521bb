//! CLI tests of `mneme run`'s error paths (the full experiment is exercised by the library's
//! seeded end-to-end test).

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::process::Command;

fn mneme(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(args)
        .output()
        .expect("the mneme binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_configs_and_existing_folders_fail_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("bad.toml");
    for (text, needle) in [
        ("[memory]\nwindoww = 3\n", "windoww"),
        (
            "[schedule]\nkind = \"explicit\"\nenvs = [\"e1\", \"e7\"]\n",
            "e7",
        ),
        ("[memory]\nwindow = -1\n", "window = -1"),
        ("[task]\nradius_max = 3.0\n", "task.radius_max"),
    ] {
        std::fs::write(&cfg, text).unwrap();
        let (ok, err) = mneme(&[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.path().join("r").to_str().unwrap(),
        ]);
        assert!(!ok, "{text:?} should fail");
        assert!(err.contains(needle), "{text:?}: {err}");
    }
    let (ok, err) = mneme(&["run", "--schedule", "e1,e5"]);
    assert!(!ok && err.contains("e5"), "{err}");
    let (ok, err) = mneme(&["run", "--out", dir.path().to_str().unwrap()]);
    assert!(!ok && err.contains("never overwritten"), "{err}");
    let (ok, err) = mneme(&["run", "--episodes", "99"]);
    assert!(!ok && err.contains("only 18 episodes"), "{err}");
    assert!(
        !dir.path().join("r").exists(),
        "nothing is written on failure"
    );
}
