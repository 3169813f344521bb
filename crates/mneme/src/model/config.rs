//! Settings of the network (architecture) and of its training, validated once.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Hidden-layer non-linearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// SiLU / swish, `x * sigmoid(x)` (the default, as in PETS and the seed).
    Silu,
    /// Hyperbolic tangent.
    Tanh,
    /// Rectified linear unit.
    Relu,
}

impl Activation {
    #[inline(always)]
    pub(crate) fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Silu => crate::math::silu(x),
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.max(0.0),
        }
    }

    /// Derivative with respect to the pre-activation `x`.
    #[inline(always)]
    pub(crate) fn derivative(self, x: f32) -> f32 {
        match self {
            Activation::Silu => {
                let s = crate::math::sigmoid(x);
                s * (1.0 + x * (1.0 - s))
            }
            Activation::Tanh => {
                let t = x.tanh();
                1.0 - t * t
            }
            Activation::Relu => {
                if x > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// How the covariance head maps its raw outputs to the diagonal of the precision factor `C(x)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PrecisionDiag {
    /// `C_jj = softplus(a) + precision_floor`: bounds each conditional standard deviation above.
    Softplus,
    /// PETS-style soft bounds on `log C_jj` between learned per-output limits, which the
    /// variance-bound penalty pulls together: guards against variance collapse and explosion.
    SoftBoundedLog,
}

/// Architecture of the probabilistic network.
///
/// ```
/// let cfg = mneme::model::NetworkConfig { hidden_width: 32, ..Default::default() };
/// assert!(cfg.validate().is_ok());
/// assert_eq!(cfg.hidden_layers, 3);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetworkConfig {
    /// Number of hidden layers of the feature map (0 gives features `[x, 1]`).
    pub hidden_layers: usize,
    /// Width of every hidden layer; the feature dimension is `hidden_width + 1`, plus the input
    /// dimension with [`NetworkConfig::input_skip`].
    pub hidden_width: usize,
    /// Append the z-scored input to the learned features, `phi = [h_L(x), x, 1]`, so the last
    /// layer (and its Bayesian posterior) holds an exact linear model of the inputs besides the
    /// learned non-linear part. Ignored without hidden layers (the features are `[x, 1]` then).
    /// On by default (docs/EXPERIMENTS.md, "The input skip").
    pub input_skip: bool,
    /// Input columns (0-based indices of the model's input) that the hidden layers do not see:
    /// they enter the features only through [`NetworkConfig::input_skip`], so the prediction is
    /// affine in them given the other inputs. For a dynamics model whose input ends with the
    /// action, listing the action's columns gives `y = a(s) + B u` with a constant `B` in the
    /// last layer. Empty by default (every input feeds the hidden layers); needs `input_skip`
    /// and hidden layers; each index below the input dimension, none twice. On the arm it
    /// separates the environments less (docs/EXPERIMENTS.md, "A network affine in the action").
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub linear_inputs: Vec<usize>,
    /// Hidden-layer non-linearity.
    pub activation: Activation,
    /// Parameterisation of the diagonal of the precision Cholesky factor.
    pub precision_diag: PrecisionDiag,
    /// Floor added to the softplus diagonal (z-scored units); used by [`PrecisionDiag::Softplus`].
    pub precision_floor: f32,
    /// Initial `[lower, upper]` bounds of `log C_jj` (z-scored units); used by
    /// [`PrecisionDiag::SoftBoundedLog`]. `log C_jj = -log sigma` for one output, so the default
    /// `[-1.0, 5.0]` allows standard deviations from about 0.007 to 2.7 target standard deviations.
    pub log_precision_bounds: [f32; 2],
}

// Defaults measured on the synthetic calibration problem (`model/synthetic.rs`): see
// docs/EXPERIMENTS.md, "Network defaults".
impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            hidden_layers: 3,
            hidden_width: 64,
            input_skip: true,
            linear_inputs: Vec::new(),
            activation: Activation::Silu,
            precision_diag: PrecisionDiag::SoftBoundedLog,
            precision_floor: 1e-3,
            log_precision_bounds: [-1.0, 5.0],
        }
    }
}

impl NetworkConfig {
    /// Checks ranges; called by everything that builds a network from a config.
    pub fn validate(&self) -> Result<()> {
        if self.hidden_layers > 0 && self.hidden_width == 0 {
            return Err(Error::config("network.hidden_width", "must be at least 1"));
        }
        if !(self.precision_floor.is_finite() && self.precision_floor >= 0.0) {
            return Err(Error::config(
                "network.precision_floor",
                "must be finite and >= 0",
            ));
        }
        if !self.linear_inputs.is_empty() {
            if self.hidden_layers == 0 || !self.input_skip {
                return Err(Error::config(
                    "network.linear_inputs",
                    "needs hidden layers and input_skip = true (the listed inputs reach the \
                     features only through the skip)",
                ));
            }
            let mut seen = self.linear_inputs.clone();
            seen.sort_unstable();
            if seen.windows(2).any(|w| w[0] == w[1]) {
                return Err(Error::config(
                    "network.linear_inputs",
                    "lists an input twice",
                ));
            }
        }
        let [lo, hi] = self.log_precision_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Error::config(
                "network.log_precision_bounds",
                "must be finite with lower < upper",
            ));
        }
        Ok(())
    }
}

/// Settings of NLL training (Adam with decoupled weight decay, minibatches, early stopping).
///
/// ```
/// let cfg = mneme::model::TrainConfig { seed: 7, ..Default::default() };
/// assert!(cfg.validate().is_ok());
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The one seed: initialisation, hold-out split and shuffling use streams derived from it.
    pub seed: u64,
    /// Upper limit on passes over the training rows.
    pub max_epochs: usize,
    /// Rows per minibatch.
    pub batch_size: usize,
    /// Adam step size.
    pub learning_rate: f32,
    /// Decoupled (AdamW) weight decay on weight matrices (not biases or bounds).
    pub weight_decay: f32,
    /// Fraction of rows held out for early stopping (0 trains for `max_epochs` and keeps the last
    /// weights).
    pub holdout_fraction: f64,
    /// Epochs without hold-out improvement before stopping; the best weights are kept.
    pub patience: usize,
    /// beta-NLL exponent (Seitzer et al. 2022): each row's loss is weighted by the (stopped)
    /// geometric-mean variance to the power beta; 0 is the plain NLL.
    pub beta_nll: f32,
    /// PETS variance-bound penalty: `coef * sum_j (upper_j - lower_j)` of the learned
    /// log-precision bounds (only with [`PrecisionDiag::SoftBoundedLog`]).
    pub var_bound_penalty: f32,
    /// Epochs of mean-squared-error training of the trunk and mean head before the NLL.
    pub warm_start_epochs: usize,
}

// Batch 32 and step 3e-3 (was 128 and 1e-3) for the small data a memory block holds (100-1000
// transitions: 128 gave one or a few steps per epoch): on the arm, MPC with one model retrained
// on all data of one environment (6 episodes x 4 seeds, input skip on) reached the target in
// 18/24 episodes against 14/24. The synthetic calibration problem (4000 rows) had preferred 128.
impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            max_epochs: 400,
            batch_size: 32,
            learning_rate: 3e-3,
            weight_decay: 1e-4,
            holdout_fraction: 0.15,
            patience: 50,
            beta_nll: 0.0,
            var_bound_penalty: 0.01,
            warm_start_epochs: 0,
        }
    }
}

impl TrainConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        if self.max_epochs == 0 {
            return Err(Error::config("train.max_epochs", "must be at least 1"));
        }
        if self.batch_size == 0 {
            return Err(Error::config("train.batch_size", "must be at least 1"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::config(
                "train.learning_rate",
                "must be finite and > 0",
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(Error::config(
                "train.weight_decay",
                "must be finite and >= 0",
            ));
        }
        if !(0.0..0.9).contains(&self.holdout_fraction) {
            return Err(Error::config(
                "train.holdout_fraction",
                "must be in [0, 0.9)",
            ));
        }
        if !(self.beta_nll.is_finite() && (0.0..=1.0).contains(&self.beta_nll)) {
            return Err(Error::config("train.beta_nll", "must be in [0, 1]"));
        }
        if !(self.var_bound_penalty.is_finite() && self.var_bound_penalty >= 0.0) {
            return Err(Error::config(
                "train.var_bound_penalty",
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// The whole `model.toml`: `[network]`, `[train]` and `[blr]` tables and `calibration`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// How the predictive's scale is calibrated on held-out rows when a model is fitted with
    /// [`super::WorldModel::fit_calibrated`] (the memory's models, `mneme train`); see
    /// [`super::Calibration`]. Default `none`.
    pub calibration: super::Calibration,
    /// Architecture.
    pub network: NetworkConfig,
    /// Training.
    pub train: TrainConfig,
    /// The Bayesian last layer fitted on the trained features.
    pub blr: super::blr::BlrConfig,
}

impl ModelConfig {
    /// Parses TOML text (`source_name` labels errors) and validates it.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self> {
        crate::io::parse_config(text, source_name, Self::validate)
    }

    /// Validates both parts.
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        self.train.validate()?;
        self.blr.validate()
    }
}
