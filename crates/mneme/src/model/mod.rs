//! The probabilistic network (DESIGN.md §2): a feature map `phi(x) = [h_L(x), 1]`, a linear mean
//! head `y_hat = Z^T phi(x)` and a covariance head giving the lower-triangular Cholesky factor
//! `C(x)` of the precision `Sigma(x)^-1 = C C^T`, trained by Gaussian NLL; z-scoring of inputs and
//! targets; batched inference; safetensors persistence; evaluation in original units.
//!
//! For the Bayesian last layer: [`Network::forward`] gives, for `n` rows at once, the features
//! (`n x d`, constant 1 last), the packed per-row precision factors and the mean-head outputs, all
//! z-scored; [`Network::mean_head`] is the trained `Z`; [`Network::normalizer`] converts units.

mod backward;
mod config;
mod eval;
mod gemm;
mod layout;
mod math;
mod network;
mod norm;
mod persist;
mod train;
mod workspace;

pub use config::{Activation, ModelConfig, NetworkConfig, PrecisionDiag, TrainConfig};
pub use eval::{
    Evaluation, Predictions, chi2_quantile, covariance_from_precision_chol, evaluate,
    gaussian_nll_precision_chol, predict,
};
pub use gemm::gemm_gflops_1core;
pub use layout::{TensorInfo, tri_index, tri_len};
pub use network::Network;
pub use norm::Normalizer;
pub use persist::{FORMAT_NAME, FORMAT_VERSION, METADATA_FILE, WEIGHTS_FILE};
pub use train::{Dataset, EpochStats, TrainReport, train};
pub use workspace::{Forward, Workspace};

#[cfg(test)]
mod gradcheck;
#[cfg(test)]
mod synthetic;
#[cfg(test)]
mod tests;
