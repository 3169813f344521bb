//! `mneme calibrate` on a short run folder: the study's file and table, the report's section,
//! and the error paths.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

mod common;
use common::{CHEAP, mneme};

#[test]
fn calibrate_writes_the_study_of_a_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("cheap.toml");
    std::fs::write(&cfg, CHEAP).unwrap();
    let run = dir.path().join("run");
    let out = mneme(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--schedule",
        "e1,e1,e1,e1,e2",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Every run folder holds the study, and the report shows it.
    assert!(run.join("calibration.json").exists());
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(html.contains("id=\"calibration\"") && html.contains("class=\"reliability\""));

    let out = mneme(&["calibrate", run.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let study: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(study["fit_episodes"], 3);
    let envs = study["envs"].as_array().unwrap();
    // e1 has three episodes to fit and one later; e2 has too few episodes to be studied.
    assert_eq!(envs.len(), 1, "{study}");
    assert_eq!(envs[0]["env"], "e1");
    assert_eq!(envs[0]["fit_episodes"], serde_json::json!([0, 1, 2]));
    assert_eq!(envs[0]["later_episodes"], serde_json::json!([3]));
    let methods = envs[0]["methods"].as_array().unwrap();
    let names: Vec<&str> = methods
        .iter()
        .map(|m| m["method"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["none", "likelihood", "median"]);
    assert_eq!(methods[0]["scale"], 1.0);
    for m in methods {
        let later = &m["later"];
        assert_eq!(later["rows"], 20, "one later episode of 20 transitions");
        assert_eq!(m["other"]["rows"], 20, "the e2 episode");
        let curve = later["calibration_curve"].as_array().unwrap();
        assert_eq!(curve.len(), 11);
        for point in curve {
            for key in ["marginal", "joint"] {
                let v = point[key].as_f64().unwrap();
                assert!((0.0..=1.0).contains(&v), "{point}");
            }
        }
    }
    // Coverage cannot fall when every covariance grows: kappa > 1 covers at least as much.
    for m in &methods[1..] {
        let (raw, cal) = (&methods[0]["later"], &m["later"]);
        let cover = |e: &serde_json::Value| e["mahalanobis_coverage_90"].as_f64().unwrap();
        if m["scale"].as_f64().unwrap() >= 1.0 {
            assert!(cover(cal) >= cover(raw), "{m}");
        } else {
            assert!(cover(cal) <= cover(raw), "{m}");
        }
    }

    // The table form names every method.
    let out = mneme(&["calibrate", run.to_str().unwrap(), "--fit-episodes", "2"]);
    assert!(out.status.success());
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("likelihood (kappa") && table.contains("ellipsoid90"),
        "{table}"
    );

    // Bad input: a missing folder, no episodes to fit.
    let out = mneme(&["calibrate", dir.path().join("nope").to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope"));
    let out = mneme(&["calibrate", run.to_str().unwrap(), "--fit-episodes", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fit-episodes"));
}
