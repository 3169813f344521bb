//! Saving and loading a network: `weights.safetensors` (f32 tensors, little-endian) plus
//! `model.json` (format name and version, architecture, dimensions, normaliser), each written
//! atomically. Loading checks everything and names the offending file on failure.

use std::collections::HashMap;
use std::fs;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use super::config::NetworkConfig;
use super::network::Network;
use super::norm::Normalizer;
use crate::io::atomic_write;
use crate::{Error, Result};

/// File name of the weights inside a model directory.
pub const WEIGHTS_FILE: &str = "weights.safetensors";
/// File name of the metadata inside a model directory.
pub const METADATA_FILE: &str = "model.json";
/// Value of the `format` field of `model.json`.
pub const FORMAT_NAME: &str = "mneme-network";
/// Current format version; loading any other version is an error.
pub const FORMAT_VERSION: u32 = 1;

/// The content of `model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Metadata {
    format: String,
    format_version: u32,
    input_dim: usize,
    output_dim: usize,
    network: NetworkConfig,
    normalizer: Normalizer,
}

fn corrupt(path: &Path, reason: impl Into<String>) -> Error {
    Error::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

impl Network {
    /// Writes the network into directory `dir` (created if missing): weights, then metadata.
    pub fn save(&self, dir: &Path) -> Result<()> {
        fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let bytes: Vec<Vec<u8>> = self
            .tensors()
            .iter()
            .map(|t| {
                self.params()[t.offset..t.offset + t.len()]
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect()
            })
            .collect();
        let weights_path = dir.join(WEIGHTS_FILE);
        let mut views = Vec::new();
        for (t, b) in self.tensors().iter().zip(&bytes) {
            let view = TensorView::new(Dtype::F32, t.shape.clone(), b)
                .map_err(|e| corrupt(&weights_path, e.to_string()))?;
            views.push((t.name.clone(), view));
        }
        let info = HashMap::from([("format".to_string(), FORMAT_NAME.to_string())]);
        let data = safetensors::serialize(views, Some(info))
            .map_err(|e| corrupt(&weights_path, e.to_string()))?;
        atomic_write(&weights_path, &data)?;
        let meta = Metadata {
            format: FORMAT_NAME.into(),
            format_version: FORMAT_VERSION,
            input_dim: self.input_dim(),
            output_dim: self.output_dim(),
            network: self.config().clone(),
            normalizer: self.normalizer().clone(),
        };
        let meta_path = dir.join(METADATA_FILE);
        let json =
            serde_json::to_vec_pretty(&meta).map_err(|e| corrupt(&meta_path, e.to_string()))?;
        atomic_write(&meta_path, &json)
    }

    /// Reads a network written by [`Network::save`]. A missing, foreign, truncated or
    /// inconsistent file gives [`Error::Io`] or [`Error::Corrupt`] naming it.
    pub fn load(dir: &Path) -> Result<Self> {
        let meta_path = dir.join(METADATA_FILE);
        let text = fs::read(&meta_path).map_err(|e| Error::io(&meta_path, e))?;
        let meta: Metadata = serde_json::from_slice(&text)
            .map_err(|e| corrupt(&meta_path, format!("not mneme network metadata: {e}")))?;
        if meta.format != FORMAT_NAME {
            return Err(corrupt(
                &meta_path,
                format!("format is `{}`, expected `{FORMAT_NAME}`", meta.format),
            ));
        }
        if meta.format_version != FORMAT_VERSION {
            return Err(corrupt(
                &meta_path,
                format!(
                    "format version {} is not supported (this build reads {FORMAT_VERSION})",
                    meta.format_version
                ),
            ));
        }
        if meta.normalizer.input_dim() != meta.input_dim
            || meta.normalizer.output_dim() != meta.output_dim
        {
            return Err(corrupt(
                &meta_path,
                "normaliser sizes disagree with input_dim/output_dim",
            ));
        }
        meta.normalizer
            .validate()
            .map_err(|e| corrupt(&meta_path, e.to_string()))?;
        meta.network
            .validate()
            .map_err(|e| corrupt(&meta_path, e.to_string()))?;
        // An empty-parameter template gives the expected tensor list for this architecture.
        let template = Network::from_layout_only(&meta.network, meta.normalizer.clone());
        let weights_path = dir.join(WEIGHTS_FILE);
        let bytes = fs::read(&weights_path).map_err(|e| Error::io(&weights_path, e))?;
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| corrupt(&weights_path, format!("not a valid safetensors file: {e}")))?;
        if st.len() != template.tensors().len() {
            return Err(corrupt(
                &weights_path,
                format!(
                    "holds {} tensors, the architecture in {METADATA_FILE} needs {}",
                    st.len(),
                    template.tensors().len()
                ),
            ));
        }
        let mut params = vec![0.0f32; template.params().len()];
        for t in template.tensors() {
            let view = st
                .tensor(&t.name)
                .map_err(|_| corrupt(&weights_path, format!("tensor `{}` is missing", t.name)))?;
            if view.dtype() != Dtype::F32 {
                return Err(corrupt(
                    &weights_path,
                    format!("tensor `{}` is {:?}, expected F32", t.name, view.dtype()),
                ));
            }
            if view.shape() != t.shape.as_slice() {
                return Err(corrupt(
                    &weights_path,
                    format!(
                        "tensor `{}` has shape {:?}, expected {:?}",
                        t.name,
                        view.shape(),
                        t.shape
                    ),
                ));
            }
            for (o, b) in params[t.offset..t.offset + t.len()]
                .iter_mut()
                .zip(view.data().chunks_exact(4))
            {
                *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
        Network::from_parts(&meta.network, meta.normalizer, params)
            .map_err(|e| corrupt(&weights_path, e.to_string()))
    }
}
