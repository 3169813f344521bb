//! The memory on disk, readable from other tools:
//!
//! ```text
//! DIR/manifest.json                 format, version, generation, blocks, SHA-256 of every file
//! DIR/gen-N/block-ID/model/...      each block's world model (the world-model format)
//! DIR/gen-N/block-ID/members/K/...  an ensemble block's member K = 1..N-1 (the same format;
//!                                   absent for the method's blocks)
//! DIR/gen-N/block-ID/inputs.npy     its transitions' model inputs (n x D, f64)
//! DIR/gen-N/block-ID/targets.npy    their targets s' - s (n x p, f64)
//! DIR/gen-N/block-ID/reference.npy  each transition's log-density under its episode's own
//!                                   half-model (n x 1, f64; NaN: unknown; absent in older
//!                                   memories)
//! ```
//!
//! A save writes a complete new generation beside the old one, fsyncs it, then atomically
//! replaces `manifest.json` (the commit point) and only then removes the old generation: a crash
//! or error at any moment leaves a loadable memory, the old one or the new one.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::block::{Block, BlockEvent, Memory, MemoryConfig, held_lengths};
use super::npy::{from_npy, to_npy};
use crate::io::atomic_write;
use crate::model::{Dataset, WorldModel};
use crate::{Error, Result};

/// A block's reference log-densities ([`super::Block::reference`], n x 1).
const REFERENCE_FILE: &str = "reference.npy";
/// Name of the manifest inside a memory directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// `format` field of the manifest.
pub const MEMORY_FORMAT_NAME: &str = "mneme-memory";
/// Current memory format version.
pub const MEMORY_FORMAT_VERSION: u32 = 1;

/// One block's entry in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockManifest {
    /// Block id.
    pub id: usize,
    /// Transitions in its data.
    pub transitions: usize,
    /// Creation and merge events.
    pub history: Vec<BlockEvent>,
    /// Hold-out NLL of its last training (z-scored units).
    pub train_loss: f64,
    /// Last episode in which it drove a step.
    pub last_used_episode: Option<usize>,
    /// An ensemble block's members beyond its model, in `members/1..` of its directory
    /// (`memory.ensemble - 1`); 0, and absent from the JSON, for the method's blocks (and in
    /// memories saved before ensembles existed).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub members: usize,
    /// Its directory, relative to the memory directory.
    pub dir: String,
}

/// The manifest: everything but the arrays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always `mneme-memory`.
    pub format: String,
    /// Format version.
    pub format_version: u32,
    /// Generation counter; files live under `gen-<generation>/`.
    pub generation: u64,
    /// Model input dimension D.
    pub input_dim: usize,
    /// Target dimension p.
    pub output_dim: usize,
    /// Id the next block gets.
    pub next_id: usize,
    /// Block used last.
    pub last_used: Option<usize>,
    /// The memory's settings.
    pub config: MemoryConfig,
    /// The blocks.
    pub blocks: Vec<BlockManifest>,
    /// SHA-256 (hex) of every file, by path relative to the memory directory.
    pub checksums: BTreeMap<String, String>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Where member `k` (1-based beyond the model) of the block in `block_dir` lives.
fn member_dir(block_dir: &Path, k: usize) -> PathBuf {
    block_dir.join("members").join(k.to_string())
}

fn corrupt(path: &Path, reason: impl Into<String>) -> Error {
    Error::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Reads and validates the manifest of `dir`.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST_FILE);
    let text = fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let m: Manifest = serde_json::from_slice(&text)
        .map_err(|e| corrupt(&path, format!("not a mneme memory manifest: {e}")))?;
    if m.format != MEMORY_FORMAT_NAME || m.format_version != MEMORY_FORMAT_VERSION {
        return Err(corrupt(
            &path,
            format!(
                "format `{}` version {}, expected `{MEMORY_FORMAT_NAME}` version {MEMORY_FORMAT_VERSION}",
                m.format, m.format_version
            ),
        ));
    }
    Ok(m)
}

/// Every file under `root`, as (path relative to `base`, absolute path), sorted.
fn files_under(base: &Path, root: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d).map_err(|e| Error::io(&d, e))? {
            let path = entry.map_err(|e| Error::io(&d, e))?.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path
                    .strip_prefix(base)
                    .map_err(|_| corrupt(&path, "outside the memory directory"))?
                    .to_string_lossy()
                    .replace('\\', "/");
                out.push((rel, path));
            }
        }
    }
    out.sort();
    Ok(out)
}

impl Memory {
    /// Saves the memory into `dir` (created if missing) without ever leaving it unloadable.
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.save_with_hook(dir, &mut |_| Ok(()))
    }

    /// [`Memory::save`] calling `before_write` before each file or model it writes; an error
    /// from the hook aborts the save (used to simulate crashes in tests).
    pub(crate) fn save_with_hook(
        &self,
        dir: &Path,
        before_write: &mut dyn FnMut(&Path) -> Result<()>,
    ) -> Result<()> {
        let first = self
            .blocks()
            .first()
            .ok_or_else(|| Error::config("memory", "an empty memory is not saved"))?;
        fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let generation = read_manifest(dir).map_or(0, |m| m.generation + 1);
        let gen_name = format!("gen-{generation}");
        let gen_dir = dir.join(&gen_name);
        if gen_dir.exists() {
            // Left by an interrupted save: never referenced by the manifest.
            fs::remove_dir_all(&gen_dir).map_err(|e| Error::io(&gen_dir, e))?;
        }
        let mut blocks = Vec::new();
        for b in self.blocks() {
            let rel = format!("{gen_name}/block-{}", b.id);
            let bdir = dir.join(&rel);
            let model_dir = bdir.join("model");
            before_write(&model_dir)?;
            b.model.save(&model_dir)?;
            for (k, member) in b.members.iter().enumerate() {
                let dir = member_dir(&bdir, k + 1);
                before_write(&dir)?;
                member.save(&dir)?;
            }
            let (d, p) = (b.data.input_dim(), b.data.output_dim());
            for (name, data, cols) in [
                ("inputs.npy", b.data.inputs(), d),
                ("targets.npy", b.data.targets(), p),
                (REFERENCE_FILE, b.reference.as_slice(), 1),
            ] {
                let path = bdir.join(name);
                before_write(&path)?;
                atomic_write(&path, &to_npy(data, b.data.rows(), cols))?;
            }
            blocks.push(BlockManifest {
                id: b.id,
                transitions: b.data.rows(),
                history: b.history.clone(),
                train_loss: b.train_loss,
                last_used_episode: b.last_used_episode,
                members: b.members.len(),
                dir: rel,
            });
        }
        let mut checksums = BTreeMap::new();
        for (rel, path) in files_under(dir, &gen_dir)? {
            let bytes = fs::read(&path).map_err(|e| Error::io(&path, e))?;
            checksums.insert(rel, sha256_hex(&bytes));
        }
        let manifest = Manifest {
            format: MEMORY_FORMAT_NAME.into(),
            format_version: MEMORY_FORMAT_VERSION,
            generation,
            input_dim: first.data.input_dim(),
            output_dim: first.data.output_dim(),
            next_id: self.next_id(),
            last_used: self.last_used(),
            config: self.config().clone(),
            blocks,
            checksums,
        };
        let path = dir.join(MANIFEST_FILE);
        before_write(&path)?;
        let json =
            serde_json::to_vec_pretty(&manifest).map_err(|e| corrupt(&path, e.to_string()))?;
        atomic_write(&path, &json)?;
        // Committed: older generations are garbage now.
        for entry in fs::read_dir(dir).map_err(|e| Error::io(dir, e))?.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with("gen-") && name != gen_name {
                let _ = fs::remove_dir_all(entry.path());
            }
        }
        Ok(())
    }

    /// Loads a memory saved by [`Memory::save`], verifying every file's checksum.
    pub fn load(dir: &Path) -> Result<Self> {
        let m = read_manifest(dir)?;
        for (rel, sum) in &m.checksums {
            let path = dir.join(rel);
            let bytes = fs::read(&path).map_err(|e| Error::io(&path, e))?;
            if &sha256_hex(&bytes) != sum {
                return Err(corrupt(&path, "checksum does not match the manifest"));
            }
        }
        let mut blocks = Vec::new();
        for b in &m.blocks {
            let bdir = dir.join(&b.dir);
            let model = WorldModel::load(&bdir.join("model"))?;
            if b.members + 1 != m.config.ensemble {
                return Err(corrupt(
                    &dir.join(MANIFEST_FILE),
                    format!(
                        "block {} holds {} model(s), but memory.ensemble = {}",
                        b.id,
                        b.members + 1,
                        m.config.ensemble
                    ),
                ));
            }
            let held: usize = held_lengths(&b.history).iter().sum();
            if held != b.transitions {
                return Err(corrupt(
                    &dir.join(MANIFEST_FILE),
                    format!(
                        "block {}'s history holds {held} transitions, its data {}",
                        b.id, b.transitions
                    ),
                ));
            }
            let members = (1..=b.members)
                .map(|k| WorldModel::load(&member_dir(&bdir, k)))
                .collect::<Result<Vec<_>>>()?;
            let read = |name: &str, cols: usize| -> Result<Vec<f64>> {
                let path = bdir.join(name);
                if !m.checksums.contains_key(&format!("{}/{name}", b.dir)) {
                    return Err(corrupt(&path, "not listed in the manifest"));
                }
                let bytes = fs::read(&path).map_err(|e| Error::io(&path, e))?;
                let (data, rows, c) = from_npy(&bytes, &path)?;
                if rows != b.transitions || c != cols {
                    return Err(corrupt(
                        &path,
                        format!(
                            "shape ({rows}, {c}), manifest says ({}, {cols})",
                            b.transitions
                        ),
                    ));
                }
                Ok(data)
            };
            // Memories saved before consolidation existed have no references: unknown (NaN).
            let reference = if m
                .checksums
                .contains_key(&format!("{}/{REFERENCE_FILE}", b.dir))
            {
                read(REFERENCE_FILE, 1)?
            } else {
                vec![f64::NAN; b.transitions]
            };
            let data = Dataset::new(
                read("inputs.npy", m.input_dim)?,
                read("targets.npy", m.output_dim)?,
                m.input_dim,
                m.output_dim,
            )?;
            for (path, w) in std::iter::once((bdir.join("model"), &model)).chain(
                members
                    .iter()
                    .enumerate()
                    .map(|(k, w)| (member_dir(&bdir, k + 1), w)),
            ) {
                if w.input_dim() != m.input_dim || w.output_dim() != m.output_dim {
                    return Err(corrupt(
                        &path,
                        "model dimensions disagree with the manifest",
                    ));
                }
            }
            blocks.push(Block {
                id: b.id,
                model,
                members,
                data,
                history: b.history.clone(),
                train_loss: b.train_loss,
                last_used_episode: b.last_used_episode,
                reference,
            });
        }
        // A manifest whose settings are out of range names itself.
        m.config
            .validate()
            .map_err(|e| corrupt(&dir.join(MANIFEST_FILE), e.to_string()))?;
        Ok(Memory::from_parts(m.config, blocks, m.last_used, m.next_id))
    }
}
