//! The network's feature map re-laid out for rollouts, and the register-blocked dense kernel
//! the rollout's layers and heads run on (hand-written: see [`dense`] for why and what it
//! measured).

use crate::math::silu;
use crate::model::{Activation, Network, tri_len};

/// Layer widths are padded to a multiple of this many columns (two 8-lane or one 16-lane
/// vector), the narrowest register block of [`dense`].
pub(super) const NB: usize = 16;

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
    /// Width of the head's input: the last padded hidden width (plus D with the input skip),
    /// or D.
    pub(super) k_in: usize,
    /// Padded width of the last hidden layer (D without hidden layers).
    k_hidden: usize,
    /// Inputs appended to the features (D with the input skip, else 0).
    pub(super) skip: usize,
    /// Real feature count excluding the constant (last hidden width plus `skip`, or D).
    pub(super) k_real: usize,
    /// Covariance head `W_c`, `(k_real + 1) x q`, bias row last.
    pub(super) cov: Vec<f32>,
    /// Per output `[hi, e^lo, e^hi]` of the log-precision bounds `[lo, hi]`, or (`None`) the
    /// softplus floor.
    pub(super) bounds: Option<Vec<[f32; 3]>>,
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
        let skip = if net.layout.hidden.is_empty() {
            0
        } else {
            k_real - w
        };
        let q = tri_len(net.output_dim());
        let p = net.output_dim();
        Self {
            x_mean: norm.x_mean.iter().map(|&v| v as f32).collect(),
            x_inv_std: norm.x_std.iter().map(|&v| (1.0 / v) as f32).collect(),
            layers,
            activation: net.config().activation,
            k_in: k + skip,
            k_hidden: k,
            skip,
            k_real,
            cov: params[net.layout.cov..net.layout.cov + (k_real + 1) * q].to_vec(),
            bounds: net.layout.bounds.map(|b| {
                let (lo, hi) = params[b..b + 2 * p].split_at(p);
                let exp = |v: f32| f64::from(v).exp() as f32;
                lo.iter()
                    .zip(hi)
                    .map(|(&l, &h)| [h, exp(l), exp(h)])
                    .collect()
            }),
            floor: net.config().precision_floor,
        }
    }

    /// Largest padded hidden width (0 without hidden layers).
    pub(super) fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.n).max().unwrap_or(0)
    }

    /// Row of head-input feature `l` of the network (`l < k_real`): the hidden units, then the
    /// skipped inputs after the padding.
    pub(super) fn head_row(&self, l: usize) -> usize {
        let w = self.k_real - self.skip;
        if l < w { l } else { self.k_hidden + l - w }
    }

    /// Features of `n` rows of raw inputs `x` (`n x D`, z-scored in place) into `h0`/`h1` (and
    /// `hs`, `n x k_in`, with the input skip); returns the features (`n x k_in`, without the
    /// constant). `WIDE`: see [`dense`].
    #[inline(always)]
    pub(super) fn features<'b, const WIDE: bool>(
        &self,
        x: &'b mut [f32],
        h0: &'b mut [f32],
        h1: &'b mut [f32],
        hs: &'b mut [f32],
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
            dense::<WIDE>(
                a,
                layer.k,
                &layer.weight,
                layer.n,
                &layer.bias,
                out,
                Some(self.activation),
            );
        }
        let hidden = match self.layers.len() {
            0 => return x,
            l if l % 2 == 1 => &h0[..n * self.k_hidden],
            _ => &h1[..n * self.k_hidden],
        };
        if self.skip == 0 {
            return hidden;
        }
        let out = &mut hs[..n * self.k_in];
        for ((o, h), xi) in out
            .chunks_exact_mut(self.k_in)
            .zip(hidden.chunks_exact(self.k_hidden))
            .zip(x.chunks_exact(dim))
        {
            o[..self.k_hidden].copy_from_slice(h);
            o[self.k_hidden..].copy_from_slice(xi);
        }
        out
    }
}

/// `c = act(a b + bias)` (bias broadcast over rows; no activation for `None`), `a` is `m x k`,
/// `b` is `k x n` with `n` a multiple of [`NB`], `c` is `m x n`, all row-major; `WIDE`: compiled
/// for AVX-512 (see [`crate::simd::Kernel`]).
///
/// Why not matrixmultiply (the network's GEMM): it allocates and packs both operands on every
/// call, which at a rollout's shapes (a few dozen rows times 64 or 32 columns) cost as much as
/// the multiply, and allocating in the rollout's inner loop is what we avoid.
///
/// Register blocks, measured at 125 x 64 x 64 (a rollout chunk's hidden layer) on one core of
/// this machine, GFLOP/s without the activation: AVX2 4 x 16 80-86 (6 x 16 the same, 4 x 32 and
/// 2 x 64 slower, out of registers); AVX-512 4 x 64 (16 accumulators) 118-143, 4 x 32 124,
/// 4 x 16 98 (4 accumulators cannot hide the FMA latency). matrixmultiply's AVX-512 kernel
/// reaches 120-139 at 4096 x 64 x 64. With AVX-512, 64-column blocks take 4 x 64, then a
/// 32-column block (the heads) 4 x 32 (heads 1.5 -> 1.15 ms per control step against 4 x 16),
/// then a last 16 columns 4 x 16. The activation runs as one pass over the output, which
/// vectorises reliably; fused into the register block it was no faster with AVX-512 and
/// scalarised by the compiler with AVX2 (25x slower).
#[inline(always)]
pub(super) fn dense<const WIDE: bool>(
    a: &[f32],
    k: usize,
    b: &[f32],
    n: usize,
    bias: &[f32],
    c: &mut [f32],
    act: Option<Activation>,
) {
    let m = a.len() / k.max(1);
    assert!(
        n % NB == 0 && b.len() >= k * n && bias.len() == n && c.len() >= m * n,
        "dense layer shapes"
    );
    let b = &b[..k * n];
    let c = &mut c[..m * n];
    if WIDE {
        let w64 = n / 64 * 64;
        let w32 = w64 + (n - w64) / 32 * 32;
        dense_cols::<4, 64>(a, k, b, bias, c, 0..w64);
        dense_cols::<4, 32>(a, k, b, bias, c, w64..w32);
        dense_cols::<4, NB>(a, k, b, bias, c, w32..n);
    } else {
        dense_cols::<4, NB>(a, k, b, bias, c, 0..n);
    }
    if let Some(act) = act {
        activate(act, c);
    }
}

/// Columns `cols` (a multiple of `NB` wide) of `c = a b + bias`, in register blocks of `R` rows
/// by `NB` columns (the last rows one at a time).
#[inline(always)]
fn dense_cols<const R: usize, const NB: usize>(
    a: &[f32],
    k: usize,
    b: &[f32],
    bias: &[f32],
    c: &mut [f32],
    cols: std::ops::Range<usize>,
) {
    if cols.is_empty() {
        return;
    }
    let m = a.len() / k.max(1);
    let mut i = 0;
    while i + R <= m {
        tile::<R, NB>(a, k, b, bias, c, i, cols.clone());
        i += R;
    }
    for i in i..m {
        tile::<1, NB>(a, k, b, bias, c, i, cols.clone());
    }
}

/// Rows `i..i + R`, columns `cols` of [`dense_cols`]: per `NB`-column block, `R x NB`
/// accumulators stay in vector registers over the fused multiply-adds along k.
#[inline(always)]
fn tile<const R: usize, const NB: usize>(
    a: &[f32],
    k: usize,
    b: &[f32],
    bias: &[f32],
    c: &mut [f32],
    i: usize,
    cols: std::ops::Range<usize>,
) {
    let n = bias.len();
    let rows: [&[f32]; R] = std::array::from_fn(|r| &a[(i + r) * k..(i + r + 1) * k]);
    for jb in cols.step_by(NB) {
        let mut acc = [[0.0f32; NB]; R];
        for accr in acc.iter_mut() {
            accr.copy_from_slice(&bias[jb..jb + NB]);
        }
        for (l, brow) in b.chunks_exact(n).enumerate() {
            // Two spellings of the same FMAs, each where it was measured faster: with the rows
            // zipped, 4 x 32 blocks were compiled to scalar code (12x slower heads); with the
            // B row as an array and indexed rows, 4 x 64 blocks ran 3% slower.
            if NB >= 64 {
                let bv = &brow[jb..jb + NB];
                for (accr, row) in acc.iter_mut().zip(&rows) {
                    let av = row[l];
                    for (x, &y) in accr.iter_mut().zip(bv) {
                        *x = av.mul_add(y, *x);
                    }
                }
            } else {
                let Some(bv) = brow[jb..].first_chunk::<NB>() else {
                    return;
                };
                for r in 0..R {
                    let av = rows[r][l];
                    for (x, &y) in acc[r].iter_mut().zip(bv) {
                        *x = av.mul_add(y, *x);
                    }
                }
            }
        }
        for (r, accr) in acc.iter().enumerate() {
            c[(i + r) * n + jb..(i + r) * n + jb + NB].copy_from_slice(accr);
        }
    }
}

/// The hidden non-linearity in place, one tight loop per kind so that it vectorises (plain `for`
/// loops: `for_each` is a call that may stay out of line, outside the AVX-512 instantiation).
#[inline(always)]
fn activate(act: Activation, v: &mut [f32]) {
    match act {
        Activation::Silu => {
            for x in v {
                *x = silu(*x);
            }
        }
        Activation::Tanh => {
            for x in v {
                *x = x.tanh();
            }
        }
        Activation::Relu => {
            for x in v {
                *x = x.max(0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both blockings against a naive f64 product, for row counts around the register block and
    /// widths with and without a 64-column part.
    #[test]
    fn dense_matches_a_naive_product() {
        for (m, k, n) in [
            (1, 3, 16),
            (7, 12, 64),
            (9, 64, 32),
            (13, 20, 80),
            (5, 65, 128),
        ] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
            let bias: Vec<f32> = (0..n).map(|j| j as f32 * 0.01 - 0.2).collect();
            let naive = |i: usize, j: usize| {
                let dot: f64 = (0..k)
                    .map(|l| f64::from(a[i * k + l]) * f64::from(b[l * n + j]))
                    .sum();
                dot + f64::from(bias[j])
            };
            let (mut narrow, mut wide) = (vec![0.0f32; m * n], vec![0.0f32; m * n]);
            dense::<false>(&a, k, &b, n, &bias, &mut narrow, None);
            dense::<true>(&a, k, &b, n, &bias, &mut wide, None);
            for i in 0..m {
                for j in 0..n {
                    let want = naive(i, j);
                    let got = f64::from(narrow[i * n + j]);
                    assert!(
                        (got - want).abs() < 1e-4,
                        "{m}x{k}x{n} ({i}, {j}): {got} vs {want}"
                    );
                }
            }
            // Same FMAs per element in the same order: bitwise equal.
            assert_eq!(narrow, wide, "{m}x{k}x{n}");
            let mut act = narrow.clone();
            dense::<true>(&a, k, &b, n, &bias, &mut act, Some(Activation::Silu));
            for (x, y) in act.iter().zip(&narrow) {
                assert_eq!(*x, silu(*y));
            }
        }
    }
}
