//! Bad input, systematically: every reader of files mneme writes or takes from users is given
//! mutated copies of a valid input (truncated, bytes flipped or inserted, non-UTF-8 bytes, a
//! number replaced by a huge, negative or non-numeric one, chunks deleted or repeated: wrong
//! shapes) from a fixed seed. Each must return (never panic); an error must say what was
//! wrong, and name the file where the reader reads one. Run with `--nocapture` to see how many
//! inputs each reader took and how many it refused.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use mneme::experiment::ExperimentConfig;
use mneme::io::{Header, parse_numeric_csv};
use mneme::memory::{Memory, MemoryConfig, from_npy, to_npy};
use mneme::model::{Dataset, ModelConfig, WorldModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mutated inputs per reader.
const CASES: usize = 300;

/// Replacements for a number: too large for any type, negative, not a number, empty.
const NUMBERS: [&str; 8] = [
    "1e999",
    "-1",
    "NaN",
    "18446744073709551616",
    "",
    "0",
    "-1e308",
    "\u{ff}",
];

/// One mutation of `valid`.
fn mutate(valid: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut v = valid.to_vec();
    let at = |rng: &mut ChaCha8Rng, v: &Vec<u8>| rng.random_range(0..=v.len());
    match rng.random_range(0..6) {
        0 => {
            let n = at(rng, &v);
            v.truncate(n);
        }
        1 => {
            for _ in 0..rng.random_range(1..5) {
                if !v.is_empty() {
                    let i = rng.random_range(0..v.len());
                    v[i] = rng.random();
                }
            }
        }
        2 => {
            let i = at(rng, &v);
            let junk: Vec<u8> = (0..rng.random_range(1..8))
                .map(|_| {
                    if rng.random_bool(0.3) {
                        0xff
                    } else {
                        rng.random()
                    }
                })
                .collect();
            v.splice(i..i, junk);
        }
        3 => {
            // A run of digits replaced by a bad number.
            let digits: Vec<usize> = (0..v.len()).filter(|&i| v[i].is_ascii_digit()).collect();
            if let Some(&start) = digits.get(rng.random_range(0..digits.len().max(1))) {
                let end = (start..v.len())
                    .find(|&i| !(v[i].is_ascii_digit() || v[i] == b'.'))
                    .unwrap_or(v.len());
                let bad = NUMBERS[rng.random_range(0..NUMBERS.len())]
                    .as_bytes()
                    .to_vec();
                v.splice(start..end, bad);
            }
        }
        4 => {
            let (a, b) = (at(rng, &v), at(rng, &v));
            let (a, b) = (a.min(b), a.max(b).min(a.min(b) + 64));
            let chunk = v[a..b].to_vec();
            let i = at(rng, &v);
            v.splice(i..i, chunk);
        }
        _ => {
            let (a, b) = (at(rng, &v), at(rng, &v));
            v.drain(a.min(b)..a.max(b));
        }
    }
    v
}

/// Feeds `CASES` mutations of `valid` to `read`; every error must be non-empty and contain
/// `names` (the file, where there is one). Returns (inputs, refused).
fn fuzz(
    what: &str,
    valid: &[u8],
    seed: u64,
    names: Option<&str>,
    mut read: impl FnMut(&[u8]) -> Result<(), String>,
) -> (usize, usize) {
    assert!(read(valid).is_ok(), "{what}: the valid input is refused");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut refused = 0;
    for case in 0..CASES {
        let input = mutate(valid, &mut rng);
        let outcome = catch_unwind(AssertUnwindSafe(|| read(&input)));
        match outcome {
            Err(_) => panic!(
                "{what}: case {case} panicked on {:?}",
                String::from_utf8_lossy(&input)
            ),
            Ok(Ok(())) => {}
            Ok(Err(message)) => {
                refused += 1;
                assert!(
                    !message.trim().is_empty(),
                    "{what}: case {case}: an empty error"
                );
                if let Some(name) = names {
                    assert!(message.contains(name), "{what}: case {case}: {message}");
                }
            }
        }
    }
    eprintln!("{what}: {CASES} mutated inputs, {refused} refused, no panic");
    (CASES, refused)
}

fn text(bytes: &[u8], name: &str) -> Result<String, String> {
    String::from_utf8(bytes.to_vec()).map_err(|e| format!("{name}: not UTF-8 ({e})"))
}

#[test]
fn text_readers_never_panic_on_bad_input() {
    let config = fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/experiment.toml"
    ))
    .unwrap();
    fuzz(
        "experiment config TOML",
        &config,
        1,
        Some("experiment.toml"),
        |b| {
            let t = text(b, "experiment.toml")?;
            ExperimentConfig::from_toml(&t, "experiment.toml")
                .map(drop)
                .map_err(|e| e.to_string())
        },
    );
    let model_toml = b"[network]\nhidden_layers = 2\nhidden_width = 16\n[train]\nmax_epochs = 3\nbatch_size = 32\n";
    fuzz(
        "model config TOML",
        model_toml,
        2,
        Some("model.toml"),
        |b| {
            let t = text(b, "model.toml")?;
            ModelConfig::from_toml(&t, "model.toml")
                .map(drop)
                .map_err(|e| e.to_string())
        },
    );
    let csv = b"x1,x2,y1\n0.5,1.25,-3\n1e-3,2,4.5\n-7,0,1\n";
    for (k, header) in [Header::Required, Header::Optional].into_iter().enumerate() {
        fuzz("numeric CSV", csv, 3 + k as u64, Some("t.csv"), |b| {
            let t = text(b, "t.csv")?;
            parse_numeric_csv(&t, "t.csv", header)
                .map(drop)
                .map_err(|e| e.to_string())
        });
    }
    let npy = to_npy(&[1.0, -2.5, 3.0, 1e300, 0.0, 7.0], 3, 2);
    let path = Path::new("block/inputs.npy");
    fuzz(".npy", &npy, 5, Some("inputs.npy"), |b| {
        from_npy(b, path).map(drop).map_err(|e| e.to_string())
    });
}

/// A small trained model and a memory of two blocks, saved; each of their files in turn is
/// replaced by mutated copies and the whole folder loaded.
#[test]
fn saved_models_and_memories_never_panic_on_bad_files() {
    let mut config = ModelConfig::default();
    config.network.hidden_layers = 1;
    config.network.hidden_width = 8;
    config.train.max_epochs = 2;
    let data = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x: Vec<f64> = (0..60).map(|_| rng.random_range(-1.0..1.0)).collect();
        let y: Vec<f64> = x.chunks(2).map(|r| r[0] - 0.5 * r[1]).collect();
        Dataset::new(x, y, 2, 1).unwrap()
    };
    let root = tempfile::tempdir().unwrap();
    let model_dir = root.path().join("model");
    let (model, _) = WorldModel::fit(&config, &data(1)).unwrap();
    model.save(&model_dir).unwrap();
    let mut memory = Memory::new(MemoryConfig {
        model: config.clone(),
        ..Default::default()
    })
    .unwrap();
    memory.insert(data(2), 0, 2).unwrap();
    memory.insert(data(3), 1, 3).unwrap();
    let memory_dir = root.path().join("memory");
    memory.save(&memory_dir).unwrap();
    let mut seed = 10;
    for (dir, load) in [
        (
            &model_dir,
            &(|d: &Path| WorldModel::load(d).map(drop)) as &dyn Fn(&Path) -> mneme::Result<()>,
        ),
        (&memory_dir, &|d: &Path| Memory::load(d).map(drop)),
    ] {
        let mut files: Vec<_> = walk(dir);
        files.sort();
        for file in files {
            let valid = fs::read(&file).unwrap();
            let name = file.file_name().unwrap().to_string_lossy().into_owned();
            seed += 1;
            // A memory's manifest checksums every other file: a changed block file is refused
            // as corrupt, naming it; a changed manifest may name the block file it now
            // disagrees with, inside the memory's folder.
            let names = if name == "manifest.json" {
                dir.display().to_string()
            } else {
                name.clone()
            };
            fuzz(
                &format!("{} ({name})", dir.display()),
                &valid,
                seed,
                Some(&names),
                |b| {
                    fs::write(&file, b).unwrap();
                    load(dir).map_err(|e| e.to_string())
                },
            );
            fs::write(&file, &valid).unwrap();
        }
    }
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}
