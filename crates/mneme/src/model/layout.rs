//! Where each named parameter tensor lives in the network's flat parameter vector.

use super::config::{NetworkConfig, PrecisionDiag};

/// Length of a packed lower triangle of a `p x p` matrix.
pub const fn tri_len(p: usize) -> usize {
    p * (p + 1) / 2
}

/// Index of element `(j, k)`, `k <= j`, in a packed lower triangle (row-major: row `j` holds
/// `(j, 0), .., (j, j)`).
pub const fn tri_index(j: usize, k: usize) -> usize {
    j * (j + 1) / 2 + k
}

/// One named parameter tensor inside the network's flat parameter vector.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorInfo {
    /// Name, as stored in the safetensors file (`hidden.0.weight`, `mean_head`, ...).
    pub name: String,
    /// Shape, row-major.
    pub shape: Vec<usize>,
    /// Offset in [`Network::params`](super::Network::params).
    pub offset: usize,
    /// Decoupled weight decay applies to it (weight matrices only).
    pub decay: bool,
}

impl TensorInfo {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// True when the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Where each parameter group lives in the flat vector.
#[derive(Clone, Debug)]
pub(crate) struct Layout {
    /// Per hidden layer: (weight offset, bias offset, fan-in).
    pub hidden: Vec<(usize, usize, usize)>,
    pub mean: usize,
    pub cov: usize,
    /// Offset of the `[lower (p), upper (p)]` log-precision bounds, when learned.
    pub bounds: Option<usize>,
    pub total: usize,
    pub tensors: Vec<TensorInfo>,
}

impl Layout {
    pub(crate) fn new(cfg: &NetworkConfig, input_dim: usize, output_dim: usize) -> Self {
        let mut tensors = Vec::new();
        let mut off = 0;
        let mut push = |name: String, shape: Vec<usize>, decay: bool| {
            let t = TensorInfo {
                name,
                shape,
                offset: off,
                decay,
            };
            off += t.len();
            let o = t.offset;
            tensors.push(t);
            o
        };
        let w = cfg.hidden_width;
        let mut hidden = Vec::new();
        let mut fan_in = input_dim;
        for l in 0..cfg.hidden_layers {
            let wo = push(format!("hidden.{l}.weight"), vec![fan_in, w], true);
            let bo = push(format!("hidden.{l}.bias"), vec![w], false);
            hidden.push((wo, bo, fan_in));
            fan_in = w;
        }
        let skip = if cfg.input_skip && cfg.hidden_layers > 0 {
            input_dim
        } else {
            0
        };
        let d = fan_in + skip + 1;
        let mean = push("mean_head".into(), vec![d, output_dim], true);
        let cov = push("cov_head".into(), vec![d, tri_len(output_dim)], true);
        let bounds = match cfg.precision_diag {
            PrecisionDiag::SoftBoundedLog => Some(push(
                "log_precision_bounds".into(),
                vec![2, output_dim],
                false,
            )),
            PrecisionDiag::Softplus => None,
        };
        Self {
            hidden,
            mean,
            cov,
            bounds,
            total: off,
            tensors,
        }
    }
}

impl PartialEq for Layout {
    fn eq(&self, other: &Self) -> bool {
        self.tensors == other.tensors
    }
}
