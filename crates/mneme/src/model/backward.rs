//! The training loss (Gaussian NLL in the precision-factor form, optional beta-NLL weighting,
//! the variance-bound penalty, or MSE for the warm start) and its hand-written gradient.
//!
//! Per row, with residual `r = y - Z^T phi` and `u = C^T r`:
//! `nll = 0.5 |u|^2 - sum_j log C_jj` (half the seed's `log|Sigma| + r^T Sigma^-1 r`, without the
//! constant). Its derivatives: `d/dy_hat = -C u`, `d/dC_jk = u_k r_j` (`j > k`) and
//! `d/dlog C_jj = u_j r_j C_jj - 1`.

use super::config::PrecisionDiag;
use super::gemm::{Mat, MatMut, gemm};
use super::layout::{tri_index, tri_len};
use super::network::Network;
use super::workspace::Workspace;
use crate::math::{sigmoid, softplus};
use crate::simd::vectorized;

/// What the loss includes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LossOptions {
    /// beta-NLL exponent (0: plain NLL). The weight is treated as a constant (stop-gradient).
    pub beta_nll: f32,
    /// Coefficient of `sum_j (upper_j - lower_j)` on the learned log-precision bounds.
    pub var_bound_penalty: f32,
    /// Mean-squared error of the mean head only (warm start); the covariance head gets no gradient.
    pub mse: bool,
}

/// Gradient buffers, reused across minibatches.
#[derive(Clone, Debug, Default)]
pub(crate) struct GradWorkspace {
    dmean: Vec<f32>,
    draw: Vec<f32>,
    dphi: Vec<f32>,
    dpre: Vec<f32>,
    dact: Vec<f32>,
}

fn sized(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    &mut buf[..len]
}

/// Mean NLL per row (z-scored units, without `0.5 p log 2 pi`) of the `n` rows whose forward
/// pass is in `ws`, against z-scored targets `yz`. No penalty, no weighting.
pub(crate) fn mean_nll(net: &Network, n: usize, ws: &Workspace, yz: &[f32]) -> f64 {
    let p = net.output_dim();
    let q = tri_len(p);
    let mut total = 0.0f64;
    let mut r = vec![0.0f32; p];
    for i in 0..n {
        let c = &ws.chol[i * q..(i + 1) * q];
        for j in 0..p {
            r[j] = yz[i * p + j] - ws.mean[i * p + j];
        }
        let mut quad = 0.0f64;
        for k in 0..p {
            let u: f32 = (k..p).map(|j| c[tri_index(j, k)] * r[j]).sum();
            quad += (u as f64) * (u as f64);
        }
        let logdet: f64 = ws.log_diag[i * p..(i + 1) * p]
            .iter()
            .map(|v| *v as f64)
            .sum();
        total += 0.5 * quad - logdet;
    }
    total / n.max(1) as f64
}

/// Loss of the `n` rows in `ws` (after [`Network::forward_z`]) and its gradient, written (not
/// added) into `grad` (same layout as the parameters). Compiled for [`crate::simd::level`].
pub(crate) fn loss_and_grad(
    net: &Network,
    n: usize,
    ws: &Workspace,
    yz: &[f32],
    opts: LossOptions,
    gws: &mut GradWorkspace,
    grad: &mut [f32],
) -> f64 {
    vectorized(
        #[inline(always)]
        || loss_and_grad_body(net, n, ws, yz, opts, gws, grad),
    )
}

/// The body of [`loss_and_grad`], inlined into each [`crate::simd`] level.
#[inline(always)]
fn loss_and_grad_body(
    net: &Network,
    n: usize,
    ws: &Workspace,
    yz: &[f32],
    opts: LossOptions,
    gws: &mut GradWorkspace,
    grad: &mut [f32],
) -> f64 {
    let (p, d, w) = (
        net.output_dim(),
        net.feature_dim(),
        net.config().hidden_width,
    );
    let q = tri_len(p);
    let layout = &net.layout;
    let params = &net.params;
    grad.fill(0.0);
    let dmean = sized(&mut gws.dmean, n * p);
    let draw = sized(&mut gws.draw, n * q);
    draw.fill(0.0);
    let bounds = layout.bounds.map(|b| (b, &params[b..b + 2 * p]));
    let floor = net.config().precision_floor;
    let inv_n = 1.0 / n.max(1) as f32;
    let mut loss = 0.0f64;
    let mut r = vec![0.0f32; p];
    let mut u = vec![0.0f32; p];
    for i in 0..n {
        for j in 0..p {
            r[j] = yz[i * p + j] - ws.mean[i * p + j];
        }
        let dm = &mut dmean[i * p..(i + 1) * p];
        if opts.mse {
            for j in 0..p {
                loss += 0.5 * (r[j] as f64).powi(2) * inv_n as f64;
                dm[j] = -r[j] * inv_n;
            }
            continue;
        }
        let c = &ws.chol[i * q..(i + 1) * q];
        let ld = &ws.log_diag[i * p..(i + 1) * p];
        let log_det_c: f32 = ld.iter().sum();
        let weight = if opts.beta_nll > 0.0 {
            (-(2.0 * opts.beta_nll / p as f32) * log_det_c).exp()
        } else {
            1.0
        };
        let s = weight * inv_n;
        let mut quad = 0.0f32;
        for k in 0..p {
            u[k] = (k..p).map(|j| c[tri_index(j, k)] * r[j]).sum();
            quad += u[k] * u[k];
        }
        loss += (s * (0.5 * quad - log_det_c)) as f64;
        let raw = &ws.raw[i * q..(i + 1) * q];
        let dr = &mut draw[i * q..(i + 1) * q];
        for j in 0..p {
            let cu: f32 = (0..=j).map(|k| c[tri_index(j, k)] * u[k]).sum();
            dm[j] = -s * cu;
            for k in 0..j {
                dr[tri_index(j, k)] = s * u[k] * r[j];
            }
            let jj = tri_index(j, j);
            let dlog = s * (u[j] * r[j] * c[jj] - 1.0);
            let a = raw[jj];
            match bounds {
                None => dr[jj] = dlog * sigmoid(a) / (softplus(a) + floor),
                Some((b0, b)) => {
                    let (lo, hi) = (b[j], b[p + j]);
                    let t = hi - softplus(hi - a);
                    let g_t = sigmoid(t - lo);
                    let s_a = sigmoid(hi - a);
                    dr[jj] = dlog * g_t * s_a;
                    grad[b0 + j] += dlog * (1.0 - g_t);
                    grad[b0 + p + j] += dlog * g_t * (1.0 - s_a);
                }
            }
        }
    }
    if let Some((b, vals)) = bounds {
        if !opts.mse && opts.var_bound_penalty > 0.0 {
            let k = opts.var_bound_penalty;
            for j in 0..p {
                loss += (k * (vals[p + j] - vals[j])) as f64;
                grad[b + j] -= k;
                grad[b + p + j] += k;
            }
        }
    }
    assert!(
        matches!(net.config().precision_diag, PrecisionDiag::SoftBoundedLog) == bounds.is_some()
    );

    // Heads: dZ = phi^T dmean, dWc = phi^T draw, dphi = dmean Z^T + draw Wc^T.
    let phi = Mat::new(&ws.phi[..n * d], n, d);
    let (mo, co) = (layout.mean, layout.cov);
    {
        let (head_grads, _) = grad.split_at_mut(co + d * q);
        let (gz, gc) = head_grads.split_at_mut(co);
        gemm(
            1.0,
            phi.t(),
            Mat::new(dmean, n, p),
            0.0,
            MatMut::new(&mut gz[mo..mo + d * p], d, p),
        );
        gemm(
            1.0,
            phi.t(),
            Mat::new(draw, n, q),
            0.0,
            MatMut::new(gc, d, q),
        );
    }
    let layers = layout.hidden.len();
    if layers == 0 {
        return loss;
    }
    let dphi = sized(&mut gws.dphi, n * d);
    gemm(
        1.0,
        Mat::new(dmean, n, p),
        Mat::new(&params[mo..mo + d * p], d, p).t(),
        0.0,
        MatMut::new(dphi, n, d),
    );
    gemm(
        1.0,
        Mat::new(draw, n, q),
        Mat::new(&params[co..co + d * q], d, q).t(),
        1.0,
        MatMut::new(dphi, n, d),
    );

    let act = net.config().activation;
    let dpre = sized(&mut gws.dpre, n * w);
    let dact = sized(&mut gws.dact, n * w);
    for l in (0..layers).rev() {
        let (wo, bo, fan_in) = layout.hidden[l];
        let pre = &ws.pre[l][..n * w];
        let (src, stride): (&[f32], usize) = if l + 1 == layers {
            (&*dphi, d)
        } else {
            (&*dact, w)
        };
        for ((dp, pr), g) in dpre
            .chunks_exact_mut(w)
            .zip(pre.chunks_exact(w))
            .zip(src.chunks(stride))
        {
            for ((o, x), gv) in dp.iter_mut().zip(pr).zip(g) {
                *o = gv * act.derivative(*x);
            }
        }
        let h = if l == 0 {
            &ws.xz[..n * fan_in]
        } else {
            &ws.act[l - 1][..n * fan_in]
        };
        gemm(
            1.0,
            Mat::new(h, n, fan_in).t(),
            Mat::new(dpre, n, w),
            0.0,
            MatMut::new(&mut grad[wo..wo + fan_in * w], fan_in, w),
        );
        let gb = &mut grad[bo..bo + w];
        for row in dpre.chunks_exact(w) {
            for (g, v) in gb.iter_mut().zip(row) {
                *g += v;
            }
        }
        if l > 0 {
            let weight = Mat::new(&params[wo..wo + fan_in * w], fan_in, w);
            gemm(
                1.0,
                Mat::new(dpre, n, w),
                weight.t(),
                0.0,
                MatMut::new(&mut dact[..n * fan_in], n, fan_in),
            );
        }
    }
    loss
}
