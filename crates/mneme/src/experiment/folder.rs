//! The run folder: where a run's outputs go, never over an existing run.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use super::config::ExperimentConfig;
use super::runner::RunOutput;
use crate::io::atomic_write;
use crate::report::save_run;
use crate::{Error, Result};

/// File name of the resolved configuration inside a run folder.
pub const CONFIG_FILE: &str = "config.toml";
/// Sub-directory holding the final memory.
pub const MEMORY_DIR: &str = "memory";

/// `YYYY-MM-DDTHH-MM-SSZ` for a Unix time (UTC), by the days-from-civil algorithm.
fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}-{:02}-{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// A fresh folder name under `root`: `<UTC timestamp>-seed<seed>`, with `-2`, `-3`, ... when
/// that name is taken. Nothing is created.
pub fn default_run_dir(root: &Path, seed: u64) -> PathBuf {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let base = format!("{}-seed{seed}", utc_stamp(secs));
    let mut dir = root.join(&base);
    let mut k = 2;
    while dir.exists() {
        dir = root.join(format!("{base}-{k}"));
        k += 1;
    }
    dir
}

/// Creates `dir` (which must not exist yet: a run never overwrites another) and writes the
/// resolved config, `steps.csv`, `summary.json`, the memory, and (with the `report` feature)
/// the figure and the report into it.
pub fn write_run_folder(dir: &Path, config: &ExperimentConfig, output: &RunOutput) -> Result<()> {
    if dir.exists() {
        return Err(Error::io(
            dir,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "the run folder exists already; runs are never overwritten",
            ),
        ));
    }
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
    }
    fs::create_dir(dir).map_err(|e| Error::io(dir, e))?;
    atomic_write(&dir.join(CONFIG_FILE), config.to_toml()?.as_bytes())?;
    save_run(dir, &output.record)?;
    output.memory.save(&dir.join(MEMORY_DIR))?;
    #[cfg(feature = "report")]
    crate::report::render(&output.record, dir)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps_are_correct() {
        assert_eq!(utc_stamp(0), "1970-01-01T00-00-00Z");
        assert_eq!(utc_stamp(951_782_400), "2000-02-29T00-00-00Z");
        assert_eq!(utc_stamp(1_797_066_605), "2026-12-12T09-10-05Z");
    }

    #[test]
    fn default_names_do_not_collide() -> Result<()> {
        let root = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let a = default_run_dir(root.path(), 3);
        fs::create_dir(&a).map_err(|e| Error::io(&a, e))?;
        let b = default_run_dir(root.path(), 3);
        assert_ne!(a, b);
        assert!(b.to_string_lossy().ends_with("-2") || !b.exists());
        Ok(())
    }
}
