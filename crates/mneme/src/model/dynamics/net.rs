//! The network's feature map re-laid out for rollouts, and the register-blocked dense kernel
//! the rollout's layers and heads run on.

use super::super::Network;
use super::super::config::Activation;
use super::super::layout::tri_len;
use super::super::math::sigmoid;

/// Output columns per block of the GEMM kernel (two 8-lane vectors).
pub(super) const NB: usize = 16;
/// Rows per block of the GEMM kernel.
const MB: usize = 4;

pub(super) fn pad(n: usize) -> usize {
    n.div_ceil(NB) * NB
}

/// One hidden layer, its output width padded to a multiple of [`NB`] with zero weights.
#[derive(Clone, Debug)]
struct Layer {
    /// `k x n` row-major (k = the previous layer's padded width, or D).
    weight: Vec<f32>,
    bias: Vec<f32>,
    k: usize,
    n: usize,
}

/// The network's feature map laid out for rollouts (see the module docs); the covariance head
/// is kept here and fused with each particle's mean head in [`crate::plan::DynamicsModel::begin_rollout`].
#[derive(Clone, Debug)]
pub(super) struct RolloutNet {
    x_mean: Vec<f32>,
    x_inv_std: Vec<f32>,
    layers: Vec<Layer>,
    activation: Activation,
    /// Width of the head's input (last padded hidden width, or D).
    pub(super) k_in: usize,
    /// Real feature count excluding the constant (last hidden width, or D).
    pub(super) k_real: usize,
    /// Covariance head `W_c`, `(k_real + 1) x q`, bias row last.
    pub(super) cov: Vec<f32>,
    /// `[lower (p), upper (p)]` log-precision bounds, or the softplus floor.
    pub(super) bounds: Option<Vec<f32>>,
    pub(super) floor: f32,
}

impl RolloutNet {
    pub(super) fn new(net: &Network) -> Self {
        let norm = net.normalizer();
        let params = net.params();
        let w = net.config().hidden_width;
        let mut layers = Vec::new();
        let mut k = net.input_dim();
        for &(wo, bo, fan_in) in &net.layout.hidden {
            let n = pad(w);
            let mut weight = vec![0.0f32; k * n];
            for r in 0..fan_in {
                weight[r * n..r * n + w].copy_from_slice(&params[wo + r * w..wo + (r + 1) * w]);
            }
            let mut bias = vec![0.0f32; n];
            bias[..w].copy_from_slice(&params[bo..bo + w]);
            layers.push(Layer { weight, bias, k, n });
            k = n;
        }
        let k_real = net.feature_dim() - 1;
        let q = tri_len(net.output_dim());
        let p = net.output_dim();
        Self {
            x_mean: norm.x_mean.iter().map(|&v| v as f32).collect(),
            x_inv_std: norm.x_std.iter().map(|&v| (1.0 / v) as f32).collect(),
            layers,
            activation: net.config().activation,
            k_in: k,
            k_real,
            cov: params[net.layout.cov..net.layout.cov + (k_real + 1) * q].to_vec(),
            bounds: net.layout.bounds.map(|b| params[b..b + 2 * p].to_vec()),
            floor: net.config().precision_floor,
        }
    }

    /// Largest padded hidden width (0 without hidden layers).
    pub(super) fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.n).max().unwrap_or(0)
    }

    /// Features of `n` rows of raw inputs `x` (`n x D`, z-scored in place) into `h0`/`h1`;
    /// returns the features (`n x k_in`, without the constant).
    pub(super) fn features<'b>(
        &self,
        x: &'b mut [f32],
        h0: &'b mut [f32],
        h1: &'b mut [f32],
    ) -> &'b [f32] {
        let dim = self.x_mean.len();
        for row in x.chunks_exact_mut(dim) {
            for ((v, m), s) in row.iter_mut().zip(&self.x_mean).zip(&self.x_inv_std) {
                *v = (*v - m) * s;
            }
        }
        let n = x.len() / dim;
        for (l, layer) in self.layers.iter().enumerate() {
            let (src, dst): (&[f32], &mut [f32]) = match (l, l % 2) {
                (0, _) => (&x[..], &mut h0[..]),
                (_, 1) => (&h0[..], &mut h1[..]),
                _ => (&h1[..], &mut h0[..]),
            };
            let out = &mut dst[..n * layer.n];
            let a = &src[..n * layer.k];
            dense(
                a,
                layer.k,
                &layer.weight,
                layer.n,
                &layer.bias,
                out,
                Some(self.activation),
            );
        }
        match self.layers.len() {
            0 => x,
            l if l % 2 == 1 => &h0[..n * self.k_in],
            _ => &h1[..n * self.k_in],
        }
    }
}

/// `c = act(a b + bias)` (bias broadcast over rows; no activation for `None`), `a` is `m x k`,
/// `b` is `k x n` with `n` a multiple of [`NB`], `c` is `m x n`, all row-major.
///
/// Why not matrixmultiply (the network's GEMM): it allocates and packs both operands on every
/// call, which at a rollout's shapes (a few dozen rows times 64 or 32 columns) cost as much as
/// the multiply, and allocating in the rollout's inner loop is what we avoid. An AVX-512 build of
/// this kernel (runtime-dispatched) was measured 15% slower than this AVX2 one on this machine's
/// cores, so there is none.
pub(super) fn dense(
    a: &[f32],
    k: usize,
    b: &[f32],
    n: usize,
    bias: &[f32],
    c: &mut [f32],
    act: Option<Activation>,
) {
    assert!(
        n % NB == 0 && b.len() >= k * n && bias.len() == n && c.len() >= a.len() / k.max(1) * n,
        "dense layer shapes"
    );
    dense_kernel::<MB>(a, k, b, n, bias, c, act);
}

/// Register-blocked `R x NB` kernel of [`dense`]: the accumulators stay in vector registers,
/// fused multiply-adds over k, and the activation is applied before the block is stored.
#[inline(always)]
fn dense_kernel<const R: usize>(
    a: &[f32],
    k: usize,
    b: &[f32],
    n: usize,
    bias: &[f32],
    c: &mut [f32],
    act: Option<Activation>,
) {
    let m = a.len() / k.max(1);
    let b = &b[..k * n];
    let mut i = 0;
    while i + R <= m {
        let rows: [&[f32]; R] = std::array::from_fn(|r| &a[(i + r) * k..(i + r + 1) * k]);
        for jb in (0..n).step_by(NB) {
            let bias_b = &bias[jb..jb + NB];
            let mut acc = [[0.0f32; NB]; R];
            for r in acc.iter_mut() {
                r.copy_from_slice(bias_b);
            }
            for (l, brow) in b.chunks_exact(n).enumerate() {
                let bv = &brow[jb..jb + NB];
                for r in 0..R {
                    let av = rows[r][l];
                    for (acc, &bb) in acc[r].iter_mut().zip(bv) {
                        *acc = av.mul_add(bb, *acc);
                    }
                }
            }
            for (r, accr) in acc.iter_mut().enumerate() {
                if let Some(act) = act {
                    activate(act, accr);
                }
                c[(i + r) * n + jb..(i + r) * n + jb + NB].copy_from_slice(accr);
            }
        }
        i += R;
    }
    for i in i..m {
        let row = &a[i * k..(i + 1) * k];
        for jb in (0..n).step_by(NB) {
            let mut acc = [0.0f32; NB];
            acc.copy_from_slice(&bias[jb..jb + NB]);
            for (&av, brow) in row.iter().zip(b.chunks_exact(n)) {
                for (acc, &bb) in acc.iter_mut().zip(&brow[jb..jb + NB]) {
                    *acc = av.mul_add(bb, *acc);
                }
            }
            if let Some(act) = act {
                activate(act, &mut acc);
            }
            c[i * n + jb..i * n + jb + NB].copy_from_slice(&acc);
        }
    }
}

/// The hidden non-linearity in place, one tight loop per kind so that it vectorises.
#[inline(always)]
fn activate(act: Activation, v: &mut [f32]) {
    match act {
        Activation::Silu => v.iter_mut().for_each(|x| *x *= sigmoid(*x)),
        Activation::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
        Activation::Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
    }
}
