//! The network: feature map phi(x) = [h_L(x), 1], linear mean head Z, and the covariance head
//! giving the lower-triangular Cholesky factor C(x) of the precision, all in z-scored units.

use rand::Rng;

use super::config::{NetworkConfig, PrecisionDiag};
use super::gemm::{Mat, MatMut, gemm};
use super::layout::{Layout, TensorInfo, tri_index, tri_len};
use super::norm::Normalizer;
use super::workspace::{Forward, Workspace};
use crate::math::{exp_f32, ln_f32, softplus};
use crate::simd::vectorized;
use crate::{Error, Result};

/// The probabilistic network `x -> (phi(x), y_hat(x) = Z^T phi(x), C(x))`, with its normaliser.
///
/// All outputs of [`Network::forward`] are in z-scored units; [`Normalizer`] converts them.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    config: NetworkConfig,
    input_dim: usize,
    output_dim: usize,
    pub(crate) layout: Layout,
    pub(crate) params: Vec<f32>,
    /// `[Z | W_c]`, derived from `params` by [`Network::refresh_heads`].
    heads: Vec<f32>,
    norm: Normalizer,
}

impl Network {
    /// A freshly initialised network (LeCun-uniform weights, zero biases, `C(x)` near the
    /// identity) for `norm.input_dim()` inputs and `norm.output_dim()` outputs.
    pub fn init(config: &NetworkConfig, norm: Normalizer, rng: &mut impl Rng) -> Result<Self> {
        config.validate()?;
        norm.validate()?;
        let (input_dim, output_dim) = (norm.input_dim(), norm.output_dim());
        if input_dim == 0 || output_dim == 0 {
            return Err(Error::config(
                "network",
                "needs at least one input and one output",
            ));
        }
        check_linear_inputs(config, input_dim)?;
        let layout = Layout::new(config, input_dim, output_dim);
        let mut params = vec![0.0f32; layout.total];
        let mut uniform = |slice: &mut [f32], fan_in: usize, gain: f32| {
            let limit = gain * (3.0 / fan_in as f32).sqrt();
            for v in slice {
                *v = rng.random_range(-limit..limit);
            }
        };
        for &(wo, _, fan_in) in &layout.hidden {
            uniform(
                &mut params[wo..wo + fan_in * config.hidden_width],
                fan_in,
                1.0,
            );
        }
        let d = feature_dim(config, input_dim);
        let q = tri_len(output_dim);
        uniform(
            &mut params[layout.mean..layout.mean + d * output_dim],
            d,
            1.0,
        );
        uniform(&mut params[layout.cov..layout.cov + d * q], d, 0.1);
        // Bias row (the constant feature is last): start the diagonal at C_jj = 1.
        let diag_bias = match config.precision_diag {
            PrecisionDiag::Softplus => {
                let c = (1.0 - config.precision_floor).max(0.05);
                (c.exp() - 1.0).ln()
            }
            PrecisionDiag::SoftBoundedLog => 0.0,
        };
        for j in 0..output_dim {
            params[layout.cov + (d - 1) * q + tri_index(j, j)] = diag_bias;
        }
        for r in linear_rows(config, &layout) {
            params[r].fill(0.0);
        }
        if let Some(b) = layout.bounds {
            let [lo, hi] = config.log_precision_bounds;
            params[b..b + output_dim].fill(lo);
            params[b + output_dim..b + 2 * output_dim].fill(hi);
        }
        let mut net = Self {
            config: config.clone(),
            input_dim,
            output_dim,
            layout,
            params,
            heads: Vec::new(),
            norm,
        };
        net.refresh_heads();
        Ok(net)
    }

    /// A zero-parameter network of the given architecture (the loader's template).
    pub(crate) fn from_layout_only(config: &NetworkConfig, norm: Normalizer) -> Self {
        let layout = Layout::new(config, norm.input_dim(), norm.output_dim());
        Self {
            config: config.clone(),
            input_dim: norm.input_dim(),
            output_dim: norm.output_dim(),
            params: vec![0.0; layout.total],
            heads: Vec::new(),
            layout,
            norm,
        }
    }

    /// Rebuilds a network from stored parts, checking sizes and finiteness.
    pub fn from_parts(config: &NetworkConfig, norm: Normalizer, params: Vec<f32>) -> Result<Self> {
        config.validate()?;
        norm.validate()?;
        let layout = Layout::new(config, norm.input_dim(), norm.output_dim());
        if params.len() != layout.total {
            return Err(Error::dims(
                "network parameters",
                layout.total,
                params.len(),
            ));
        }
        if let Some(i) = params.iter().position(|v| !v.is_finite()) {
            return Err(Error::non_finite(format!("network parameter {i}")));
        }
        check_linear_inputs(config, norm.input_dim())?;
        if linear_rows(config, &layout).any(|r| params[r].iter().any(|&v| v != 0.0)) {
            return Err(Error::config(
                "network.linear_inputs",
                "a listed input has non-zero first-layer weights in the stored parameters",
            ));
        }
        let mut net = Self {
            config: config.clone(),
            input_dim: norm.input_dim(),
            output_dim: norm.output_dim(),
            layout,
            params,
            heads: Vec::new(),
            norm,
        };
        net.refresh_heads();
        Ok(net)
    }

    /// This network with some inputs held at constants and removed: `fixed` lists `(column,
    /// value)` pairs, values in original units. Each fixed input's contribution through the
    /// first hidden layer is folded into that layer's bias, and through the input skip into the
    /// heads' bias rows, so for every remaining input `x` the returned network gives the hidden
    /// features, the mean and the covariance head this one gives at `x` with the fixed columns
    /// put back (to f32 rounding); its features drop the fixed inputs' skip entries. A memory
    /// whose blocks share one network with a block code among its inputs gives each block the
    /// network with its code fixed. Errors on a column out of range, a column listed twice,
    /// a non-finite value, or fixing every input.
    pub fn with_inputs_fixed(&self, fixed: &[(usize, f64)]) -> Result<Self> {
        let dim = self.input_dim;
        let mut value = vec![None; dim];
        for &(c, v) in fixed {
            if c >= dim {
                return Err(Error::dims(
                    "fixed input column (below the input dimension)",
                    dim,
                    c,
                ));
            }
            if value[c].is_some() {
                return Err(Error::config(
                    "fixed inputs",
                    format!("column {c} is listed twice"),
                ));
            }
            if !v.is_finite() {
                return Err(Error::non_finite(format!(
                    "fixed value of input column {c}"
                )));
            }
            value[c] = Some(((v - self.norm.x_mean[c]) / self.norm.x_std[c]) as f32);
        }
        let kept: Vec<usize> = (0..dim).filter(|&c| value[c].is_none()).collect();
        if kept.is_empty() {
            return Err(Error::config("fixed inputs", "every input is fixed"));
        }
        let norm = Normalizer {
            x_mean: kept.iter().map(|&c| self.norm.x_mean[c]).collect(),
            x_std: kept.iter().map(|&c| self.norm.x_std[c]).collect(),
            y_mean: self.norm.y_mean.clone(),
            y_std: self.norm.y_std.clone(),
        };
        let mut config = self.config.clone();
        config.linear_inputs = kept
            .iter()
            .enumerate()
            .filter(|(_, c)| self.config.linear_inputs.contains(c))
            .map(|(i, _)| i)
            .collect();
        let mut out = Self::from_layout_only(&config, norm);
        let (w, p, q) = (
            self.config.hidden_width,
            self.output_dim,
            tri_len(self.output_dim),
        );
        let (d_old, d_new) = (self.feature_dim(), out.feature_dim());
        for (l, (&(wo, bo, fan_in), &(nwo, nbo, _))) in self
            .layout
            .hidden
            .iter()
            .zip(&out.layout.hidden)
            .enumerate()
        {
            let mut bias = self.params[bo..bo + w].to_vec();
            let weight = |r: usize| &self.params[wo + r * w..wo + (r + 1) * w];
            if l == 0 {
                for (r, z) in value.iter().enumerate() {
                    if let Some(z) = z {
                        for (b, wv) in bias.iter_mut().zip(weight(r)) {
                            *b += z * wv;
                        }
                    }
                }
                for (i, &r) in kept.iter().enumerate() {
                    out.params[nwo + i * w..nwo + (i + 1) * w].copy_from_slice(weight(r));
                }
            } else {
                out.params[nwo..nwo + fan_in * w]
                    .copy_from_slice(&self.params[wo..wo + fan_in * w]);
            }
            out.params[nbo..nbo + w].copy_from_slice(&bias);
        }
        // The heads' rows: features [h, x_z, 1] (or [x_z, 1] without hidden layers); a fixed
        // input's skip row folds into the bias row, the last.
        let offset = if self.layout.hidden.is_empty() { 0 } else { w };
        let skip = d_old - 1 > offset;
        for (head, new_head, width) in [
            (self.layout.mean, out.layout.mean, p),
            (self.layout.cov, out.layout.cov, q),
        ] {
            let row = |r: usize| &self.params[head + r * width..head + (r + 1) * width];
            let mut bias = row(d_old - 1).to_vec();
            let mut rows: Vec<usize> = (0..offset).collect();
            if skip {
                for (c, z) in value.iter().enumerate() {
                    match z {
                        Some(z) => {
                            for (b, v) in bias.iter_mut().zip(row(offset + c)) {
                                *b += z * v;
                            }
                        }
                        None => rows.push(offset + c),
                    }
                }
            }
            for (i, &r) in rows.iter().enumerate() {
                out.params[new_head + i * width..new_head + (i + 1) * width]
                    .copy_from_slice(row(r));
            }
            out.params[new_head + (d_new - 1) * width..new_head + d_new * width]
                .copy_from_slice(&bias);
        }
        if let (Some(b), Some(nb)) = (self.layout.bounds, out.layout.bounds) {
            out.params[nb..nb + 2 * p].copy_from_slice(&self.params[b..b + 2 * p]);
        }
        out.refresh_heads();
        Ok(out)
    }

    /// Rebuilds the fused head matrix `[Z | W_c]` (`d x (p + q)`) from the parameters; called
    /// after every change of the parameters. One GEMM over the features then serves both heads
    /// (matrixmultiply packs its left operand on every call, so two narrow GEMMs cost twice).
    pub(crate) fn refresh_heads(&mut self) {
        let (d, p) = (self.feature_dim(), self.output_dim);
        let q = tri_len(p);
        self.heads.resize(d * (p + q), 0.0);
        let z = &self.params[self.layout.mean..self.layout.mean + d * p];
        let wc = &self.params[self.layout.cov..self.layout.cov + d * q];
        for ((row, zr), cr) in self
            .heads
            .chunks_exact_mut(p + q)
            .zip(z.chunks_exact(p))
            .zip(wc.chunks_exact(q))
        {
            row[..p].copy_from_slice(zr);
            row[p..].copy_from_slice(cr);
        }
    }

    /// Architecture.
    pub fn config(&self) -> &NetworkConfig {
        &self.config
    }

    /// Number of inputs `D`.
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    /// Number of outputs `p`.
    pub fn output_dim(&self) -> usize {
        self.output_dim
    }

    /// Feature dimension `d`: the last hidden width (plus `D` with the input skip), or `D`
    /// without hidden layers, plus the appended constant 1.
    pub fn feature_dim(&self) -> usize {
        feature_dim(&self.config, self.input_dim)
    }

    /// The z-scoring statistics.
    pub fn normalizer(&self) -> &Normalizer {
        &self.norm
    }

    /// All parameters, flat; [`Network::tensors`] says what lives where.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The named parameter tensors.
    pub fn tensors(&self) -> &[TensorInfo] {
        &self.layout.tensors
    }

    /// The trained mean head `Z` (`d x p`, row-major, z-scored units; its last row is the bias).
    pub fn mean_head(&self) -> &[f32] {
        let n = self.feature_dim() * self.output_dim;
        &self.params[self.layout.mean..self.layout.mean + n]
    }

    /// Batched forward pass on `n = x.len() / D` rows of raw (original-unit) inputs, row-major.
    /// Allocates only when `ws` has never held this many rows. A non-finite input is an error
    /// naming its row and column. Deterministic; a row's outputs do not depend on the other rows,
    /// but batches of at most 4 rows take a different GEMM loop, so they can differ from the same
    /// row in a larger batch in the last bits (never more than f32 rounding).
    pub fn forward<'w>(&self, x: &[f32], ws: &'w mut Workspace) -> Result<Forward<'w>> {
        let dim = self.input_dim;
        if x.len() % dim != 0 {
            return Err(Error::dims(
                "network input (a multiple of the input dimension)",
                dim,
                x.len(),
            ));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(Error::non_finite(format!(
                "network input row {} column {}",
                i / dim,
                i % dim + 1
            )));
        }
        let n = x.len() / dim;
        ws.prepare(self, n);
        for (row, out) in x.chunks_exact(dim).zip(ws.xz.chunks_exact_mut(dim)) {
            self.norm.normalize_input(row, out);
        }
        self.forward_z(n, ws);
        Ok(ws.view(self, n))
    }

    /// Forward pass on the `n` z-scored rows already in `ws.xz`, compiled for
    /// [`crate::simd::level`].
    pub(crate) fn forward_z(&self, n: usize, ws: &mut Workspace) {
        vectorized(
            #[inline(always)]
            || self.forward_z_body(n, ws),
        );
    }

    /// The body of [`Self::forward_z`], inlined into each [`crate::simd`] level.
    #[inline(always)]
    fn forward_z_body(&self, n: usize, ws: &mut Workspace) {
        let (w, d, p) = (
            self.config.hidden_width,
            self.feature_dim(),
            self.output_dim,
        );
        let q = tri_len(p);
        let act = self.config.activation;
        let layers = self.layout.hidden.len();
        let Workspace {
            xz,
            pre,
            act: acts,
            phi,
            heads_out,
            mean,
            raw,
            chol,
            log_diag,
            scratch,
        } = ws;
        if layers == 0 {
            for (src, dst) in xz[..n * self.input_dim]
                .chunks_exact(self.input_dim)
                .zip(phi.chunks_exact_mut(d))
            {
                dst[..self.input_dim].copy_from_slice(src);
            }
        }
        for (l, &(wo, bo, fan_in)) in self.layout.hidden.iter().enumerate() {
            let bias = &self.params[bo..bo + w];
            let pre_l = &mut pre[l][..n * w];
            let h = if l == 0 {
                &xz[..n * fan_in]
            } else {
                &acts[l - 1][..n * fan_in]
            };
            let weight = Mat::new(&self.params[wo..wo + fan_in * w], fan_in, w);
            gemm(
                1.0,
                Mat::new(h, n, fan_in),
                weight,
                0.0,
                MatMut::new(pre_l, n, w),
            );
            let out: &mut [f32] = if l + 1 < layers {
                &mut acts[l][..n * w]
            } else {
                &mut phi[..n * d]
            };
            let stride = if l + 1 < layers { w } else { d };
            // Bias and activation in one pass; `pre` keeps the biased pre-activation for backward.
            for (src, dst) in pre_l.chunks_exact_mut(w).zip(out.chunks_exact_mut(stride)) {
                for ((o, v), b) in dst.iter_mut().zip(src.iter_mut()).zip(bias) {
                    *v += b;
                    *o = act.apply(*v);
                }
            }
        }
        if layers > 0 && self.config.input_skip {
            let dim = self.input_dim;
            for (src, dst) in xz[..n * dim].chunks_exact(dim).zip(phi.chunks_exact_mut(d)) {
                dst[w..w + dim].copy_from_slice(src);
            }
        }
        for row in phi[..n * d].chunks_exact_mut(d) {
            row[d - 1] = 1.0;
        }
        let features = Mat::new(&phi[..n * d], n, d);
        let both = &mut heads_out[..n * (p + q)];
        gemm(
            1.0,
            features,
            Mat::new(&self.heads, d, p + q),
            0.0,
            MatMut::new(both, n, p + q),
        );
        for ((src, m), r) in both
            .chunks_exact(p + q)
            .zip(mean.chunks_exact_mut(p))
            .zip(raw.chunks_exact_mut(q))
        {
            m.copy_from_slice(&src[..p]);
            r.copy_from_slice(&src[p..]);
        }
        // The diagonal transform runs column by column over contiguous copies, so its
        // polynomial exp/log vectorise across rows (row by row it was most of the forward time).
        let bounds = self.layout.bounds.map(|b| &self.params[b..b + 2 * p]);
        let raw = &raw[..n * q];
        chol[..n * q].copy_from_slice(raw);
        let (logs, exps) = scratch[..2 * n].split_at_mut(n);
        for j in 0..p {
            let jj = tri_index(j, j);
            for (s, r) in logs.iter_mut().zip(raw.chunks_exact(q)) {
                *s = r[jj];
            }
            match bounds {
                None => {
                    let floor = self.config.precision_floor;
                    for s in logs.iter_mut() {
                        *s = ln_f32(softplus(*s) + floor);
                    }
                }
                Some(b) => {
                    let (lo, hi) = (b[j], b[p + j]);
                    for s in logs.iter_mut() {
                        let t = hi - softplus(hi - *s);
                        *s = lo + softplus(t - lo);
                    }
                }
            }
            for (e, s) in exps.iter_mut().zip(logs.iter()) {
                *e = exp_f32(*s);
            }
            for (i, (s, e)) in logs.iter().zip(exps.iter()).enumerate() {
                log_diag[i * p + j] = *s;
                chol[i * q + jj] = *e;
            }
        }
    }
}

/// Errors unless every index of `config.linear_inputs` is below `input_dim`.
fn check_linear_inputs(config: &NetworkConfig, input_dim: usize) -> Result<()> {
    match config.linear_inputs.iter().find(|&&c| c >= input_dim) {
        Some(&c) => Err(Error::dims(
            "network.linear_inputs index (below the input dimension)",
            input_dim,
            c,
        )),
        None => Ok(()),
    }
}

/// Parameter ranges of the first hidden layer's weight rows of `config.linear_inputs`: held at
/// zero, so those inputs reach the features only through the input skip.
pub(crate) fn linear_rows<'a>(
    config: &'a NetworkConfig,
    layout: &'a Layout,
) -> impl Iterator<Item = std::ops::Range<usize>> + 'a {
    let w = config.hidden_width;
    layout
        .hidden
        .first()
        .into_iter()
        .flat_map(move |&(wo, _, _)| {
            config
                .linear_inputs
                .iter()
                .map(move |&r| wo + r * w..wo + (r + 1) * w)
        })
}

/// The feature dimension of an architecture for `input_dim` inputs (see
/// [`Network::feature_dim`]).
fn feature_dim(config: &NetworkConfig, input_dim: usize) -> usize {
    match (config.hidden_layers, config.input_skip) {
        (0, _) => input_dim + 1,
        (_, false) => config.hidden_width + 1,
        (_, true) => config.hidden_width + input_dim + 1,
    }
}
