//! CLI tests of `mneme report RUN_DIR` on a synthetic run folder, a missing one and a corrupt
//! one.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;
use std::process::{Command, Output};

use mneme::report::{sample_run, save_run};

fn mneme(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(args)
        .output()
        .expect("the mneme binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn report_rerenders_figure_and_page() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    save_run(dir.path(), &sample_run())?;
    // A stale page from an earlier render is replaced.
    fs::write(dir.path().join("report.html"), "stale")?;
    let out = mneme(&["report".as_ref(), dir.path().as_os_str()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in ["figure.svg", "figure.png", "report.html"] {
        assert!(stdout.contains(name), "{stdout}");
        assert!(fs::metadata(dir.path().join(name))?.len() > 1000, "{name}");
    }
    let html = fs::read_to_string(dir.path().join("report.html"))?;
    assert!(html.starts_with("<!DOCTYPE html>") && html.contains("MPC success rate"));
    let png = fs::read(dir.path().join("figure.png"))?;
    assert_eq!(&png[1..4], b"PNG");
    Ok(())
}

#[test]
fn report_on_a_missing_folder_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-run");
    let out = mneme(&["report".as_ref(), missing.as_os_str()]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("no-such-run") && err.contains("not a run folder"),
        "{err}"
    );
}

#[test]
fn report_on_a_corrupt_folder_names_the_file_and_line() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    save_run(dir.path(), &sample_run())?;
    let steps = dir.path().join("steps.csv");
    let text = fs::read_to_string(&steps)?;
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[5] = lines[5].replacen(",e1,", ",e1,,", 1); // one column too many on line 6
    fs::write(&steps, lines.join("\n"))?;
    let out = mneme(&["report".as_ref(), dir.path().as_os_str()]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("steps.csv:6:") && err.contains("columns"),
        "{err}"
    );
    assert!(
        !dir.path().join("report.html").exists(),
        "nothing is written"
    );

    fs::remove_file(dir.path().join("summary.json"))?;
    let out = mneme(&["report".as_ref(), dir.path().as_os_str()]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("summary.json"), "{}", stderr(&out));
    Ok(())
}
