//! The state a run needs to continue after it was killed: written after every episode's memory
//! update, so that a resumed run ends with the same record as one never interrupted.
//!
//! A checkpoint folder holds `state.json` (the number of finished episodes, the random
//! streams' positions, the baselines' bookkeeping) and `memory/`. It is replaced whole: the new
//! one is written beside it (`NAME.tmp`) and swapped in by renames, the old one kept as
//! `NAME.old` until the swap is done, so a kill at any point leaves one complete checkpoint to
//! resume from. The episodes' records are appended, one JSON line each, to `NAME.episodes.jsonl`
//! beside it (before the swap), so a checkpoint costs one episode's record, not the whole run's:
//! lines past the checkpoint's count (a kill between the append and the swap) are dropped when
//! it is loaded.

use std::fs;
use std::io::{BufRead as _, Write as _};
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::metrics::EpisodeRecord;
use crate::env::arm::Variant;
use crate::io::atomic_write;
use crate::memory::Memory;
use crate::{Error, Result};

const STATE_FILE: &str = "state.json";
const MEMORY_DIR: &str = "memory";

/// Positions of one run's random streams (word positions of their ChaCha8 generators, as
/// decimal strings: JSON numbers do not hold 128 bits).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Streams {
    pub env: String,
    pub task: String,
    pub plan: String,
    pub explore: String,
    pub oracle: Option<String>,
}

impl Streams {
    /// The word position of `rng`.
    pub fn position(rng: &ChaCha8Rng) -> String {
        rng.get_word_pos().to_string()
    }

    /// Moves `rng` to a saved position.
    pub fn seek(rng: &mut ChaCha8Rng, position: &str) -> Result<()> {
        let pos: u128 = position.parse().map_err(|_| {
            Error::config(
                "checkpoint",
                format!("a stream position must be an integer, got {position:?}"),
            )
        })?;
        rng.set_word_pos(pos);
        Ok(())
    }
}

/// Everything of a run after its finished episodes, beside the memory.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct RunState {
    /// The run's seed (a checkpoint of another seed is refused).
    pub seed: u64,
    pub streams: Streams,
    /// The one-model baselines' block.
    pub only_block: Option<usize>,
    /// The known-environment baseline's block of each environment.
    pub env_blocks: Vec<(Variant, usize)>,
    /// Episodes finished (lines of the episodes' file that belong to this checkpoint).
    pub episodes: usize,
}

fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.with_file_name(format!("{name}.{suffix}"))
}

/// The episodes' file of the checkpoint in `dir`: `NAME.episodes.jsonl` beside it.
fn episodes_file(dir: &Path) -> PathBuf {
    sibling(dir, "episodes.jsonl")
}

fn remove(dir: &Path) -> Result<()> {
    if dir.exists() {
        fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    Ok(())
}

/// Appends `record`, the record of the episode `state` counts last, to the episodes' file and
/// replaces the checkpoint in `dir` by `state` and `memory`.
pub(crate) fn save(
    dir: &Path,
    state: &RunState,
    memory: &Memory,
    record: &EpisodeRecord,
) -> Result<()> {
    let episodes = episodes_file(dir);
    let mut line = serde_json::to_vec(record).map_err(|e| Error::Corrupt {
        path: episodes.clone(),
        reason: e.to_string(),
    })?;
    line.push(b'\n');
    let mut file = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&episodes)
        .map_err(|e| Error::io(&episodes, e))?;
    file.write_all(&line)
        .and_then(|()| file.sync_data())
        .map_err(|e| Error::io(&episodes, e))?;
    let (tmp, old) = (sibling(dir, "tmp"), sibling(dir, "old"));
    remove(&tmp)?;
    fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    memory.save(&tmp.join(MEMORY_DIR))?;
    let path = tmp.join(STATE_FILE);
    let json = serde_json::to_vec(state).map_err(|e| Error::Corrupt {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    atomic_write(&path, &json)?;
    if dir.exists() {
        remove(&old)?;
        fs::rename(dir, &old).map_err(|e| Error::io(dir, e))?;
    }
    fs::rename(&tmp, dir).map_err(|e| Error::io(&tmp, e))?;
    remove(&old)
}

/// The checkpoint in `dir` (or the one a kill during a swap left as `NAME.old`), `None` when
/// there is none yet. The episodes' file is checked to hold the checkpoint's
/// `RunState::episodes` records and cut back to them (removed when there is no checkpoint);
/// [`episode_records`] reads them.
pub(crate) fn load(dir: &Path, seed: u64) -> Result<Option<(RunState, Memory)>> {
    let old = sibling(dir, "old");
    let from = if dir.join(STATE_FILE).is_file() {
        dir.to_path_buf()
    } else if old.join(STATE_FILE).is_file() {
        old
    } else {
        // Records appended by a run killed before its first checkpoint belong to none.
        let episodes = episodes_file(dir);
        if episodes.exists() {
            fs::remove_file(&episodes).map_err(|e| Error::io(&episodes, e))?;
        }
        return Ok(None);
    };
    let path = from.join(STATE_FILE);
    let bytes = fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let state: RunState = serde_json::from_slice(&bytes).map_err(|e| Error::Corrupt {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    if state.seed != seed {
        return Err(Error::config(
            "checkpoint",
            format!(
                "{} is of seed {}, the run's seed is {seed}",
                path.display(),
                state.seed
            ),
        ));
    }
    let memory = Memory::load(&from.join(MEMORY_DIR))?;
    let path = episodes_file(dir);
    let kept = read_records(&path, state.episodes, |_| ())?;
    let len = fs::metadata(&path).map_err(|e| Error::io(&path, e))?.len();
    if kept < len {
        let file = fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        file.set_len(kept)
            .and_then(|()| file.sync_data())
            .map_err(|e| Error::io(&path, e))?;
    }
    Ok(Some((state, memory)))
}

/// The records of the first `count` episodes of the checkpoint in `dir`: what a checkpointed
/// run, which does not keep them in memory, reads back at its end.
pub(crate) fn episode_records(dir: &Path, count: usize) -> Result<Vec<EpisodeRecord>> {
    let mut records = Vec::with_capacity(count);
    read_records(&episodes_file(dir), count, |r| records.push(r))?;
    Ok(records)
}

/// Reads the first `count` records of the episodes' file `path` one line at a time, handing
/// each to `each`; the bytes those lines take.
fn read_records(path: &Path, count: usize, mut each: impl FnMut(EpisodeRecord)) -> Result<u64> {
    let file = fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = std::io::BufReader::new(file);
    let (mut read, mut kept, mut line) = (0, 0u64, Vec::new());
    while read < count {
        line.clear();
        let n = reader
            .read_until(b'\n', &mut line)
            .map_err(|e| Error::io(path, e))?;
        if n == 0 || line.last() != Some(&b'\n') {
            return Err(Error::Corrupt {
                path: path.to_path_buf(),
                reason: format!("{read} complete episode records, the checkpoint counts {count}"),
            });
        }
        kept += n as u64;
        let record: EpisodeRecord = serde_json::from_slice(&line).map_err(|e| Error::Corrupt {
            path: path.to_path_buf(),
            reason: format!("episode record {read}: {e}"),
        })?;
        each(record);
        read += 1;
    }
    Ok(kept)
}
