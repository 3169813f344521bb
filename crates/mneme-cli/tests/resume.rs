//! `mneme run --resume`: a run killed (SIGKILL) at random points, during episodes, memory
//! updates or writes, and resumed until it finishes, ends with the same `summary.json`, byte
//! for byte, as the run never interrupted.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;
use common::{CHEAP, mneme};

const SCHEDULE: &str = "e1,e1,e2,e1,e2";

/// Starts `mneme args` and kills it after `after` unless it ends first; whether it finished.
/// Its error output goes to `log` (shown when it fails).
fn run_until(args: &[&str], after: Duration, log: &Path) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mneme"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(fs::File::create(log).unwrap())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while start.elapsed() < after {
        if let Some(status) = child.try_wait().unwrap() {
            let stderr = fs::read_to_string(log).unwrap_or_default();
            assert!(status.success(), "{args:?} failed: {stderr}");
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    false
}

#[test]
fn a_run_killed_anywhere_resumes_to_the_same_summary() {
    let root = tempfile::tempdir().unwrap();
    let cfg = root.path().join("cheap.toml");
    // Two episodes a block: the e1 block forgets its first at episode 3, so the resumed
    // memory must forget as the uninterrupted one does.
    fs::write(&cfg, format!("{CHEAP}[memory]\nkeep_episodes = 2\n")).unwrap();
    let cfg = cfg.to_str().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for seed in ["3", "8"] {
        let full = root.path().join(format!("full-{seed}"));
        let common = ["--config", cfg, "--schedule", SCHEDULE, "--seed", seed];
        let mut args = vec!["run", "--out", full.to_str().unwrap()];
        args.extend_from_slice(&common);
        let start = Instant::now();
        let out = mneme(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let duration = start.elapsed();
        let want = fs::read(full.join("summary.json")).unwrap();
        for trial in 0..2 {
            let dir = root.path().join(format!("killed-{seed}-{trial}"));
            let dir_arg = dir.to_str().unwrap();
            let mut args = vec!["run", "--out", dir_arg];
            args.extend_from_slice(&common);
            // Killed at a random point of the first run, then of each resume, up to 3 times.
            let mut kills = 0;
            let log = root.path().join("stderr.log");
            let mut finished =
                run_until(&args, duration.mul_f64(rng.random_range(0.05..1.0)), &log);
            while !finished {
                // A kill that came after the run's last write (its folder renamed into place)
                // leaves a finished run: nothing to resume.
                if dir.join("summary.json").exists() && !partial(&dir).exists() {
                    break;
                }
                kills += 1;
                let resume = ["run", "--resume", dir_arg];
                let after = if kills < 3 {
                    duration.mul_f64(rng.random_range(0.05..0.8))
                } else {
                    Duration::from_secs(600)
                };
                finished = run_until(&resume, after, &log);
            }
            let got = fs::read(dir.join("summary.json")).unwrap();
            assert!(got == want, "seed {seed}, trial {trial}: {kills} kills");
            assert!(!partial(&dir).exists(), "the work folder is removed");
        }
    }
}

fn partial(dir: &Path) -> std::path::PathBuf {
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    dir.with_file_name(format!(".{name}.partial"))
}

#[test]
fn resume_refuses_what_it_cannot_continue() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("never-ran");
    let out = mneme(&["run", "--resume", dir.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no run of") && stderr.contains("to resume"),
        "{stderr}"
    );
    // A killed run's work folder is never started over by a new run of the same folder.
    fs::create_dir_all(partial(&dir)).unwrap();
    let out = mneme(&["run", "--out", dir.to_str().unwrap(), "--episodes", "2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
    // A run killed after it was moved into place, before its work folder was removed, only
    // has that removal left; a finished run without one has nothing to resume.
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join("summary.json"), "{}").unwrap();
    let out = mneme(&["run", "--resume", dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!partial(&dir).exists() && dir.join("summary.json").exists());
    let out = mneme(&["run", "--resume", dir.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing to resume"));
    fs::remove_dir_all(&dir).unwrap();
    fs::create_dir_all(partial(&dir)).unwrap();
    // --resume takes the run's own settings.
    let out = mneme(&["run", "--resume", dir.to_str().unwrap(), "--seed", "2"]);
    assert!(!out.status.success());
}
