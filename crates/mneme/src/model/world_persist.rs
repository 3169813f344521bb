//! Saving and loading a world model: the network's files plus `posterior.safetensors` (f64
//! tensors: mean, prior mean, precision Lambda and its Cholesky factor, prior output covariance)
//! and `posterior.json` (format, sizes, alpha, evidence, settings). Each file is written
//! atomically; loading checks every size and names the offending file.

use std::collections::HashMap;
use std::fs;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use super::blr::{BlrConfig, Posterior, PosteriorParts};
use super::{Network, WorldModel};
use crate::io::atomic_write;
use crate::{Error, Result};

/// File of the posterior's arrays inside a model directory.
pub const POSTERIOR_WEIGHTS_FILE: &str = "posterior.safetensors";
/// File of the posterior's metadata inside a model directory.
pub const POSTERIOR_METADATA_FILE: &str = "posterior.json";
/// `format` field of `posterior.json`.
pub const POSTERIOR_FORMAT_NAME: &str = "mneme-blr";
/// Current posterior format version.
pub const POSTERIOR_FORMAT_VERSION: u32 = 1;

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PosteriorMetadata {
    format: String,
    format_version: u32,
    feature_dim: usize,
    output_dim: usize,
    alpha: f64,
    log_evidence: f64,
    jitter: f64,
    data_rank: usize,
    blr: BlrConfig,
    /// kappa (see [`WorldModel::calibration_scale`]); 1 in files written before calibration.
    #[serde(default = "unit_scale")]
    calibration_scale: f64,
}

fn unit_scale() -> f64 {
    1.0
}

fn corrupt(path: &Path, reason: impl Into<String>) -> Error {
    Error::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

impl WorldModel {
    /// Writes the model into `dir` (created if missing).
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.network().save(dir)?;
        let parts = self.posterior().to_parts();
        let (d, p) = (parts.d, parts.p);
        let dp = d * p;
        let tensors: [(&str, &Vec<f64>, Vec<usize>); 5] = [
            ("mean", &parts.mean, vec![dp]),
            ("prior_mean", &parts.prior_mean, vec![dp]),
            ("precision", &parts.lambda, vec![dp, dp]),
            ("precision_chol", &parts.chol, vec![dp, dp]),
            ("prior_output_cov", &parts.v0, vec![p, p]),
        ];
        let path = dir.join(POSTERIOR_WEIGHTS_FILE);
        let bytes: Vec<Vec<u8>> = tensors
            .iter()
            .map(|(_, v, _)| v.iter().flat_map(|x| x.to_le_bytes()).collect())
            .collect();
        let mut views = Vec::new();
        for ((name, _, shape), b) in tensors.iter().zip(&bytes) {
            let view = TensorView::new(Dtype::F64, shape.clone(), b)
                .map_err(|e| corrupt(&path, e.to_string()))?;
            views.push((name.to_string(), view));
        }
        let info = HashMap::from([("format".to_string(), POSTERIOR_FORMAT_NAME.to_string())]);
        let data =
            safetensors::serialize(views, Some(info)).map_err(|e| corrupt(&path, e.to_string()))?;
        atomic_write(&path, &data)?;
        let meta = PosteriorMetadata {
            format: POSTERIOR_FORMAT_NAME.into(),
            format_version: POSTERIOR_FORMAT_VERSION,
            feature_dim: d,
            output_dim: p,
            alpha: parts.alpha,
            log_evidence: parts.log_evidence,
            jitter: parts.jitter,
            data_rank: parts.rank,
            blr: self.blr_config().clone(),
            calibration_scale: self.calibration_scale(),
        };
        let meta_path = dir.join(POSTERIOR_METADATA_FILE);
        let json =
            serde_json::to_vec_pretty(&meta).map_err(|e| corrupt(&meta_path, e.to_string()))?;
        atomic_write(&meta_path, &json)
    }

    /// Reads a model written by [`WorldModel::save`].
    pub fn load(dir: &Path) -> Result<Self> {
        let net = Network::load(dir)?;
        let meta_path = dir.join(POSTERIOR_METADATA_FILE);
        let text = fs::read(&meta_path).map_err(|e| Error::io(&meta_path, e))?;
        let meta: PosteriorMetadata = serde_json::from_slice(&text)
            .map_err(|e| corrupt(&meta_path, format!("not mneme posterior metadata: {e}")))?;
        if meta.format != POSTERIOR_FORMAT_NAME || meta.format_version != POSTERIOR_FORMAT_VERSION {
            return Err(corrupt(
                &meta_path,
                format!(
                    "format `{}` version {}, expected `{POSTERIOR_FORMAT_NAME}` version {POSTERIOR_FORMAT_VERSION}",
                    meta.format, meta.format_version
                ),
            ));
        }
        if meta.feature_dim != net.feature_dim() || meta.output_dim != net.output_dim() {
            return Err(corrupt(
                &meta_path,
                "posterior sizes disagree with the network",
            ));
        }
        let (d, p) = (meta.feature_dim, meta.output_dim);
        let dp = d * p;
        let path = dir.join(POSTERIOR_WEIGHTS_FILE);
        let bytes = fs::read(&path).map_err(|e| Error::io(&path, e))?;
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| corrupt(&path, format!("not a valid safetensors file: {e}")))?;
        let read = |name: &str, shape: &[usize]| -> Result<Vec<f64>> {
            let view = st
                .tensor(name)
                .map_err(|_| corrupt(&path, format!("tensor `{name}` is missing")))?;
            if view.dtype() != Dtype::F64 || view.shape() != shape {
                return Err(corrupt(
                    &path,
                    format!(
                        "tensor `{name}` is {:?} {:?}, expected F64 {shape:?}",
                        view.dtype(),
                        view.shape()
                    ),
                ));
            }
            Ok(view
                .data()
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect())
        };
        let parts = PosteriorParts {
            d,
            p,
            mean: read("mean", &[dp])?,
            prior_mean: read("prior_mean", &[dp])?,
            lambda: read("precision", &[dp, dp])?,
            chol: read("precision_chol", &[dp, dp])?,
            jitter: meta.jitter,
            alpha: meta.alpha,
            v0: read("prior_output_cov", &[p, p])?,
            log_evidence: meta.log_evidence,
            rank: meta.data_rank,
        };
        let posterior = Posterior::from_parts(parts).map_err(|e| corrupt(&path, e.to_string()))?;
        WorldModel::from_parts(net, posterior, meta.blr, meta.calibration_scale)
            .map_err(|e| corrupt(&meta_path, e.to_string()))
    }
}
