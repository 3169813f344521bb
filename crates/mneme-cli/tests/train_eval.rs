//! End-to-end `mneme train` / `mneme eval` on the built binary.

use std::fmt::Write as _;
use std::path::Path;
use std::process::{Command, Output};

use anyhow::{Context, Result, ensure};

fn mneme(args: &[&str]) -> Result<Output> {
    Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(args)
        .output()
        .context("running mneme")
}

/// Rows of `y = f(x) + noise` with correlated, input-dependent noise; targets scaled by `scale`.
/// Deterministic (a fixed linear congruential sequence), so the test needs no RNG crate.
fn csv(rows: usize, seed: u64, scale: f64) -> String {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut uniform = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let mut s = String::from("x1,x2,y1,y2\n");
    for _ in 0..rows {
        let (x1, x2) = (2.0 * uniform(), 2.0 * uniform());
        // Sum of uniforms: roughly Gaussian noise.
        let e1: f64 = (0..6).map(|_| uniform()).sum::<f64>() / 1.41;
        let e2: f64 = (0..6).map(|_| uniform()).sum::<f64>() / 1.41;
        let s1 = 0.1 + 0.05 * (1.0 + x1.sin());
        let y1 = (1.5 * x1).sin() + 0.5 * x2 + s1 * e1;
        let y2 = 0.5 * x1.cos() * x2 + 0.1 * (0.6 * e1 + 0.8 * e2);
        let _ = writeln!(s, "{x1},{x2},{},{}", y1 * scale, y2 * scale);
    }
    s
}

// Trained to convergence (early stopping): an under-trained covariance head fitted to a worse
// mean head over-covers once the Bayesian layer supplies a better mean (measured at 60 epochs:
// 50% coverage 0.69).
const CONFIG: &str = "[network]\nhidden_width = 16\n[train]\nmax_epochs = 300\nseed = 5\n";

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn train_and_eval(dir: &Path, tag: &str, scale: f64) -> Result<serde_json::Value> {
    let (train, test, model, cfg) = (
        dir.join(format!("train{tag}.csv")),
        dir.join(format!("test{tag}.csv")),
        dir.join(format!("model{tag}")),
        dir.join("model.toml"),
    );
    write(&train, &csv(600, 1, scale))?;
    write(&test, &csv(400, 2, scale))?;
    write(&cfg, CONFIG)?;
    let s = |p: &Path| p.display().to_string();
    let out = mneme(&[
        "train",
        "--data",
        &s(&train),
        "--out",
        &s(&model),
        "--config",
        &s(&cfg),
    ])?;
    ensure!(
        out.status.success(),
        "train failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "weights.safetensors",
        "model.json",
        "config.toml",
        "train_report.json",
        "posterior.safetensors",
        "posterior.json",
    ] {
        ensure!(model.join(f).is_file(), "{f} missing");
    }
    let out = mneme(&["eval", "--model", &s(&model), "--data", &s(&test), "--json"])?;
    ensure!(
        out.status.success(),
        "eval failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(serde_json::from_slice(&out.stdout)?)
}

#[test]
fn train_then_eval_json_has_the_documented_keys_in_original_units() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let e = train_and_eval(dir.path(), "", 1.0)?;
    eprintln!("eval: {e}");
    let obj = e.as_object().context("eval JSON is an object")?;
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "calibration_curve",
            "coverage",
            "mahalanobis_coverage_90",
            "mean_aleatoric_var",
            "mean_epistemic_var",
            "nll",
            "rmse",
            "rows"
        ]
    );
    assert_eq!(e["rows"], 400);
    let cov = e["coverage"].as_object().context("coverage object")?;
    let mut ck: Vec<&str> = cov.keys().map(String::as_str).collect();
    ck.sort();
    assert_eq!(ck, ["50", "90", "95"]);
    for (level, lo, hi) in [("50", 0.35, 0.65), ("90", 0.8, 0.97), ("95", 0.87, 0.99)] {
        let v = cov[level].as_array().context("list")?;
        assert_eq!(v.len(), 2);
        for c in v {
            let c = c.as_f64().context("number")?;
            assert!((lo..=hi).contains(&c), "coverage {level}: {c}");
        }
    }
    let m = e["mahalanobis_coverage_90"].as_f64().context("number")?;
    assert!((0.8..=0.97).contains(&m), "{m}");
    // Noise sd is about 0.1-0.2 per output: a trained mean is well under the target spread.
    for r in e["rmse"].as_array().context("rmse")? {
        let r = r.as_f64().context("number")?;
        assert!(r > 0.05 && r < 0.3, "rmse {r}");
    }

    // The full predictive has both parts; with 600 rows from the training distribution the
    // model's uncertainty about its weights is well below the noise (sd 0.1-0.2: var 0.01-0.04).
    let alea = e["mean_aleatoric_var"].as_f64().context("number")?;
    let epi = e["mean_epistemic_var"].as_f64().context("number")?;
    assert!((0.003..0.1).contains(&alea), "aleatoric {alea}");
    assert!(
        epi > 0.0 && epi < alea,
        "epistemic {epi} vs aleatoric {alea}"
    );

    // Targets scaled by 1024 (exact in binary): the same z-scored problem, so RMSE scales by
    // 1024 and the NLL in original units grows by exactly p ln 1024.
    let s = train_and_eval(dir.path(), "_scaled", 1024.0)?;
    for (a, b) in e["rmse"]
        .as_array()
        .context("rmse")?
        .iter()
        .zip(s["rmse"].as_array().context("rmse")?)
    {
        let (a, b) = (a.as_f64().context("n")?, b.as_f64().context("n")?);
        assert!((b / a - 1024.0).abs() < 1e-6 * 1024.0, "{a} {b}");
    }
    let shift = s["nll"].as_f64().context("n")? - e["nll"].as_f64().context("n")?;
    assert!((shift - 2.0 * 1024f64.ln()).abs() < 1e-6, "{shift}");
    // Variances scale by 1024^2.
    for key in ["mean_aleatoric_var", "mean_epistemic_var"] {
        let (a, b) = (e[key].as_f64().context("n")?, s[key].as_f64().context("n")?);
        assert!((b / a / 1048576.0 - 1.0).abs() < 1e-6, "{key}: {a} {b}");
    }
    // Same seed, same data: bitwise identical weights.
    let again = dir.path().join("again");
    let out = mneme(&[
        "train",
        "--data",
        &dir.path().join("train.csv").display().to_string(),
        "--out",
        &again.display().to_string(),
        "--config",
        &dir.path().join("model.toml").display().to_string(),
    ])?;
    ensure!(out.status.success());
    assert_eq!(
        std::fs::read(again.join("weights.safetensors"))?,
        std::fs::read(dir.path().join("model").join("weights.safetensors"))?
    );
    Ok(())
}

#[test]
fn bad_inputs_fail_with_messages_that_say_where() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let p = |n: &str| d.join(n).display().to_string();
    write(&d.join("nan.csv"), "x1,y1\n1,2\n3,nan\n")?;
    let out = mneme(&["train", "--data", &p("nan.csv"), "--out", &p("m")])?;
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nan.csv:3") && err.contains("not finite"),
        "{err}"
    );

    write(&d.join("hdr.csv"), "x1,x3,y1\n1,2,3\n4,5,6\n")?;
    let out = mneme(&["train", "--data", &p("hdr.csv"), "--out", &p("m")])?;
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("x1..x2"), "{err}");

    write(&d.join("ok.csv"), &csv(50, 3, 1.0))?;
    write(&d.join("bad.toml"), "[train]\nlearning_rat = 1\n")?;
    let out = mneme(&[
        "train",
        "--data",
        &p("ok.csv"),
        "--out",
        &p("m"),
        "--config",
        &p("bad.toml"),
    ])?;
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("bad.toml:2") && err.contains("learning_rat"),
        "{err}"
    );

    let out = mneme(&["eval", "--model", &p("nowhere"), "--data", &p("ok.csv")])?;
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("model.json"), "{err}");

    write(
        &d.join("tiny.toml"),
        "[network]\nhidden_width = 4\n[train]\nmax_epochs = 2\n",
    )?;
    let out = mneme(&[
        "train",
        "--data",
        &p("ok.csv"),
        "--out",
        &p("m"),
        "--config",
        &p("tiny.toml"),
    ])?;
    ensure!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    write(&d.join("m").join("weights.safetensors"), "garbage")?;
    let out = mneme(&["eval", "--model", &p("m"), "--data", &p("ok.csv")])?;
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("weights.safetensors") && err.contains("corrupt"),
        "{err}"
    );

    // A network-only directory (no Bayesian last layer) is refused, naming the missing file.
    let out = mneme(&[
        "train",
        "--data",
        &p("ok.csv"),
        "--out",
        &p("m2"),
        "--config",
        &p("tiny.toml"),
    ])?;
    ensure!(out.status.success());
    std::fs::remove_file(d.join("m2").join("posterior.json"))?;
    let out = mneme(&["eval", "--model", &p("m2"), "--data", &p("ok.csv")])?;
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("posterior.json"),
        "{err}"
    );
    Ok(())
}

/// With `calibration` set, `mneme train` cross-fits over the CSV's `episode` column (or the
/// data's halves without it) and saves kappa with the model; a repeated episode column fails.
#[test]
fn train_calibrates_over_the_episode_column() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let s = |p: &Path| p.display().to_string();
    let plain = csv(300, 7, 1.0);
    let mut lines = plain.lines();
    let mut with_episodes = format!("{},episode\n", lines.next().context("header")?);
    for (i, line) in lines.enumerate() {
        let _ = writeln!(with_episodes, "{line},{}", i / 100);
    }
    let (data, cfg) = (dir.path().join("ep.csv"), dir.path().join("cal.toml"));
    write(&data, &with_episodes)?;
    write(&cfg, &format!("calibration = \"likelihood\"\n{CONFIG}"))?;
    let model = dir.path().join("model");
    let train = || {
        mneme(&[
            "train",
            "--data",
            &s(&data),
            "--out",
            &s(&model),
            "--config",
            &s(&cfg),
        ])
    };
    let out = train()?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    ensure!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    ensure!(stdout.contains("over 3 episode(s)"), "{stdout}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("posterior.json"))?)?;
    let kappa = meta["calibration_scale"]
        .as_f64()
        .context("calibration_scale")?;
    ensure!(kappa > 0.0 && kappa != 1.0, "kappa {kappa}");
    let twice: String = with_episodes
        .lines()
        .map(|l| {
            let last = l.rsplit(',').next().unwrap_or_default();
            format!("{l},{last}\n")
        })
        .collect();
    write(&data, &twice)?;
    let out = train()?;
    ensure!(!out.status.success());
    ensure!(String::from_utf8_lossy(&out.stderr).contains("appears twice"));
    Ok(())
}
