//! `mneme memory inspect` on a memory built through the library.

use std::path::Path;
use std::process::{Command, Output};

use anyhow::{Context, Result, ensure};
use mneme::memory::{Memory, MemoryConfig, read_manifest};
use mneme::model::Dataset;

fn mneme(args: &[&str]) -> Result<Output> {
    Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(args)
        .output()
        .context("running mneme")
}

/// `rows` transitions of y = sign * (x1 + 0.5 x2, x1 - x2) with a small deterministic wiggle.
fn data(rows: usize, sign: f64, seed: usize) -> Result<Dataset> {
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for i in 0..rows {
        let a = ((i * 7 + seed) % 41) as f64 / 20.0 - 1.0;
        let b = ((i * 13 + 3 * seed) % 37) as f64 / 18.0 - 1.0;
        let e = 0.05 * (((i * 31 + seed) % 17) as f64 / 8.0 - 1.0);
        xs.extend([a, b]);
        ys.extend([sign * (a + 0.5 * b) + e, sign * (a - b) - e]);
    }
    Ok(Dataset::new(xs, ys, 2, 2)?)
}

/// Two blocks (episodes 0 and 2), block 0 used in episode 4, saved under `dir`.
fn build(dir: &Path) -> Result<()> {
    let mut cfg = MemoryConfig {
        window: 7,
        ..MemoryConfig::default()
    };
    cfg.model.network.hidden_width = 8;
    cfg.model.network.hidden_layers = 1;
    cfg.model.train.max_epochs = 3;
    let mut memory = Memory::new(cfg)?;
    memory.insert(data(60, 1.0, 1)?, 0, 1)?;
    memory.insert(data(40, -1.0, 2)?, 2, 2)?;
    memory.mark_used(0, 4)?;
    memory.save(dir)?;
    Ok(())
}

#[test]
fn inspect_lists_blocks_and_settings() -> Result<()> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("mem");
    build(&dir)?;
    let d = dir.display().to_string();
    let out = mneme(&["memory", "inspect", &d, "--json"])?;
    ensure!(
        out.status.success(),
        "inspect failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    assert_eq!(v["format"], "mneme-memory");
    assert_eq!(v["format_version"], 1);
    assert_eq!(v["input_dim"], 2);
    assert_eq!(v["output_dim"], 2);
    assert_eq!(v["last_used"], 0);
    assert_eq!(v["config"]["window"], 7);
    assert_eq!(v["config"]["model"]["network"]["hidden_width"], 8);
    let blocks = v["blocks"].as_array().context("blocks")?;
    assert_eq!(blocks.len(), 2);
    for (b, (id, rows, created, used)) in blocks.iter().zip([(0, 60, 0, Some(4)), (1, 40, 2, None)])
    {
        assert_eq!(b["id"], id);
        assert_eq!(b["transitions"], rows);
        assert_eq!(b["created_episode"], created);
        assert_eq!(b["merged_episodes"].as_array().map(Vec::len), Some(0));
        assert_eq!(
            (&b["episodes"], &b["kept_episodes"]),
            (&1.into(), &1.into())
        );
        assert_eq!(b["history"][0]["kind"], "created");
        assert_eq!(b["last_used_episode"].as_u64(), used);
        assert!(b["train_loss"].as_f64().is_some_and(f64::is_finite), "{b}");
    }

    let out = mneme(&["memory", "inspect", &d])?;
    ensure!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("mneme-memory version 1"), "{text}");
    assert!(text.contains("window 7"), "{text}");
    let rows: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("block"))
        .skip(1)
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    let first: Vec<&str> = rows[0].split_whitespace().collect();
    assert_eq!(first[..6], ["0", "60", "1", "(1)", "0", "-"]);
    assert_eq!(first.last(), Some(&"4"));
    Ok(())
}

#[test]
fn corrupt_or_foreign_directories_fail_naming_the_file() -> Result<()> {
    let tmp = tempfile::tempdir()?;
    let run = |dir: &Path| -> Result<String> {
        let out = mneme(&["memory", "inspect", &dir.display().to_string()])?;
        ensure!(
            !out.status.success(),
            "inspect of {} succeeded",
            dir.display()
        );
        Ok(String::from_utf8_lossy(&out.stderr).into_owned())
    };

    // A directory that is not a memory at all.
    let foreign = tmp.path().join("foreign");
    std::fs::create_dir_all(&foreign)?;
    std::fs::write(foreign.join("notes.txt"), "hello")?;
    let err = run(&foreign)?;
    assert!(err.contains("manifest.json"), "{err}");

    // A manifest that is not ours.
    std::fs::write(foreign.join("manifest.json"), "{\"format\": \"other\"}")?;
    let err = run(&foreign)?;
    assert!(
        err.contains("manifest.json") && err.contains("corrupt"),
        "{err}"
    );

    // A block's data changed after saving: the checksum names the file.
    let dir = tmp.path().join("mem");
    build(&dir)?;
    let m = read_manifest(&dir)?;
    let inputs = dir.join(&m.blocks[1].dir).join("inputs.npy");
    let mut bytes = std::fs::read(&inputs)?;
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    std::fs::write(&inputs, bytes)?;
    let err = run(&dir)?;
    assert!(
        err.contains("inputs.npy") && err.contains("checksum"),
        "{err}"
    );

    // A model file that vanished.
    let dir2 = tmp.path().join("mem2");
    build(&dir2)?;
    let m = read_manifest(&dir2)?;
    let post = dir2
        .join(&m.blocks[0].dir)
        .join("model")
        .join("posterior.json");
    std::fs::remove_file(&post)?;
    let err = run(&dir2)?;
    assert!(err.contains("posterior.json"), "{err}");
    Ok(())
}
