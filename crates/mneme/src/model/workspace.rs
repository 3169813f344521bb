//! Reusable buffers for batched passes, and the view a forward pass returns.

use super::layout::tri_len;
use super::network::Network;

/// What [`Network::forward`] returns: views into the workspace, all z-scored, row-major.
#[derive(Clone, Copy, Debug)]
pub struct Forward<'w> {
    /// Number of rows `n`.
    pub rows: usize,
    /// Feature dimension `d`.
    pub feature_dim: usize,
    /// Output dimension `p`.
    pub output_dim: usize,
    /// Features `phi(x)` with the constant 1 last: `n x d`.
    pub features: &'w [f32],
    /// Mean-head predictions `Z^T phi(x)`: `n x p`.
    pub mean: &'w [f32],
    /// Per row, the packed lower-triangular precision factor `C(x)` (see [`tri_index`](super::tri_index)):
    /// `n x p(p+1)/2`, with `Sigma(x)^-1 = C C^T` and positive diagonal.
    pub precision_chol: &'w [f32],
    /// Per row, `log C_jj`: `n x p` (more accurate than the log of the diagonal).
    pub log_diag: &'w [f32],
}

/// Reusable buffers for batched forward (and backward) passes; grows, never shrinks.
///
/// ```
/// use mneme::model::{Network, NetworkConfig, Normalizer, Workspace};
/// use rand::SeedableRng;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let net = Network::init(&NetworkConfig::default(), Normalizer::identity(2, 3), &mut rng)?;
/// let mut ws = Workspace::default();
/// let out = net.forward(&[0.1, 0.2, 0.3, 0.4], &mut ws)?; // two rows
/// assert_eq!(out.rows, 2);
/// assert_eq!(out.features.len(), 2 * net.feature_dim());
/// assert_eq!(out.precision_chol.len(), 2 * 6);
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    pub(crate) xz: Vec<f32>,
    pub(crate) pre: Vec<Vec<f32>>,
    pub(crate) act: Vec<Vec<f32>>,
    pub(crate) phi: Vec<f32>,
    pub(crate) heads_out: Vec<f32>,
    pub(crate) mean: Vec<f32>,
    pub(crate) raw: Vec<f32>,
    pub(crate) chol: Vec<f32>,
    pub(crate) log_diag: Vec<f32>,
    pub(crate) scratch: Vec<f32>,
}

fn grow(buf: &mut Vec<f32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
}

impl Workspace {
    /// Sizes every buffer for `n` rows of `net`.
    pub(crate) fn prepare(&mut self, net: &Network, n: usize) {
        let (w, d, p) = (
            net.config().hidden_width,
            net.feature_dim(),
            net.output_dim(),
        );
        let layers = net.layout.hidden.len();
        grow(&mut self.xz, n * net.input_dim());
        if self.pre.len() < layers {
            self.pre.resize_with(layers, Vec::new);
            self.act.resize_with(layers, Vec::new);
        }
        for l in 0..layers {
            grow(&mut self.pre[l], n * w);
            grow(&mut self.act[l], n * w);
        }
        grow(&mut self.phi, n * d);
        grow(&mut self.heads_out, n * (p + tri_len(p)));
        grow(&mut self.mean, n * p);
        grow(&mut self.raw, n * tri_len(p));
        grow(&mut self.chol, n * tri_len(p));
        grow(&mut self.log_diag, n * p);
        grow(&mut self.scratch, 2 * n);
    }

    pub(crate) fn view(&self, net: &Network, n: usize) -> Forward<'_> {
        let (d, p) = (net.feature_dim(), net.output_dim());
        Forward {
            rows: n,
            feature_dim: d,
            output_dim: p,
            features: &self.phi[..n * d],
            mean: &self.mean[..n * p],
            precision_chol: &self.chol[..n * tri_len(p)],
            log_diag: &self.log_diag[..n * p],
        }
    }
}
