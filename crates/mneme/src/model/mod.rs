//! The probabilistic network (DESIGN.md §2): a feature map `phi(x) = [h_L(x), 1]`, a linear mean
//! head `y_hat = Z^T phi(x)` and a covariance head giving the lower-triangular Cholesky factor
//! `C(x)` of the precision `Sigma(x)^-1 = C C^T`, trained by Gaussian NLL; z-scoring of inputs and
//! targets; batched inference; safetensors persistence; evaluation in original units; and the
//! exact heteroskedastic Bayesian last layer over those features ([`blr`]).
//!
//! For the Bayesian last layer: [`Network::forward`] gives, for `n` rows at once, the features
//! (`n x d`, constant 1 last), the packed per-row precision factors and the mean-head outputs, all
//! z-scored; [`Network::mean_head`] is the trained `Z`; [`Network::normalizer`] converts units.
//!
//! ```
//! use mneme::model::{Dataset, ModelConfig, Workspace, tri_index};
//! // y = 2x + noise-free wiggle, 200 rows of one input and one target.
//! let x: Vec<f64> = (0..200).map(|i| i as f64 / 100.0 - 1.0).collect();
//! let y: Vec<f64> = x.iter().map(|v| 2.0 * v + 0.1 * (7.0 * v).sin()).collect();
//! let data = Dataset::new(x, y, 1, 1)?;
//! let mut cfg = ModelConfig::default();
//! cfg.network.hidden_width = 16;
//! cfg.train.max_epochs = 20;
//! let (net, report) = cfg.fit(&data)?;
//! assert!(report.epochs <= 20);
//!
//! let mut ws = Workspace::default(); // reuse across calls: no allocation once sized
//! let out = net.forward(&[0.5, -0.5], &mut ws)?; // two rows, original units
//! assert_eq!(out.features.len(), 2 * net.feature_dim()); // n x d, constant 1 last
//! assert_eq!(out.features[net.feature_dim() - 1], 1.0);
//! assert!(out.precision_chol[tri_index(0, 0)] > 0.0); // C(x) of row 0, z-scored units
//! # Ok::<(), mneme::Error>(())
//! ```

mod backward;
pub mod blr;
mod calibration;
mod config;
mod ensemble;
mod eval;
pub(crate) mod gemm;
mod layout;
mod network;
mod norm;
mod offset;
mod persist;
mod train;
mod workspace;
mod world;
mod world_persist;

pub use calibration::{Calibration, CrossFit, folds, scale_from_scores};
pub use config::{Activation, ModelConfig, NetworkConfig, PrecisionDiag, TrainConfig};
pub use ensemble::{EnsembleMoments, Predictive, member_seed};
pub use eval::{
    CURVE_LEVELS, CoveragePoint, Evaluation, Predictions, chi2_quantile,
    covariance_from_precision_chol, evaluate, gaussian_nll_precision_chol, predict,
};
#[cfg(feature = "bench")]
pub use gemm::{GemmProbe, gemm_gflops_1core};
pub use layout::{TensorInfo, tri_index, tri_len};
pub use network::Network;
pub use norm::Normalizer;
pub use offset::OffsetEstimator;
pub use persist::{FORMAT_NAME, FORMAT_VERSION, METADATA_FILE, WEIGHTS_FILE};
pub use train::{Dataset, EpochStats, TrainReport, refit_covariance, train};
pub use workspace::{Forward, Workspace};
pub(crate) use world::ZRows;
pub use world::{WorldModel, WorldPredictions};
pub use world_persist::{
    POSTERIOR_FORMAT_NAME, POSTERIOR_FORMAT_VERSION, POSTERIOR_METADATA_FILE,
    POSTERIOR_WEIGHTS_FILE,
};

#[cfg(test)]
mod gradcheck;
#[cfg(test)]
pub(crate) mod synthetic;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod world_tests;
