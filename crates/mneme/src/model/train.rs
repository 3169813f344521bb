//! Training data and the NLL training loop: Adam with decoupled weight decay, shuffled
//! minibatches, a hold-out split with early stopping, all from one seed.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::ops::Range;

use super::backward::{GradWorkspace, LossOptions, loss_and_grad, mean_nll};
use super::config::ModelConfig;
use super::network::Network;
use super::norm::Normalizer;
use super::workspace::Workspace;
use crate::simd::vectorized;
use crate::{Error, Result};

/// Transitions `(x_i, y_i)` in original units, row-major f64, all finite.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    inputs: Vec<f64>,
    targets: Vec<f64>,
    input_dim: usize,
    output_dim: usize,
}

fn first_non_finite(what: &str, data: &[f64], cols: usize) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::non_finite(format!(
            "{what} row {} column {}",
            i / cols,
            i % cols + 1
        ))),
    }
}

impl Dataset {
    /// Builds a data set from row-major inputs (`n x input_dim`) and targets (`n x output_dim`).
    /// A NaN or infinity is an error naming its (0-based) row and (1-based) column.
    pub fn new(
        inputs: Vec<f64>,
        targets: Vec<f64>,
        input_dim: usize,
        output_dim: usize,
    ) -> Result<Self> {
        if input_dim == 0 || output_dim == 0 {
            return Err(Error::config(
                "dataset",
                "needs at least one input and one target column",
            ));
        }
        if inputs.len() % input_dim != 0 {
            return Err(Error::dims(
                "dataset inputs (a multiple of input_dim)",
                input_dim,
                inputs.len(),
            ));
        }
        let n = inputs.len() / input_dim;
        if targets.len() != n * output_dim {
            return Err(Error::dims(
                "dataset targets",
                n * output_dim,
                targets.len(),
            ));
        }
        first_non_finite("dataset inputs", &inputs, input_dim)?;
        first_non_finite("dataset targets", &targets, output_dim)?;
        Ok(Self {
            inputs,
            targets,
            input_dim,
            output_dim,
        })
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.inputs.len() / self.input_dim
    }

    /// Input dimension `D`.
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    /// Target dimension `p`.
    pub fn output_dim(&self) -> usize {
        self.output_dim
    }

    /// All inputs, row-major.
    pub fn inputs(&self) -> &[f64] {
        &self.inputs
    }

    /// All targets, row-major.
    pub fn targets(&self) -> &[f64] {
        &self.targets
    }

    /// Rows `rows` (a range within `0..self.rows()`) as a data set of their own.
    pub fn slice_rows(&self, rows: std::ops::Range<usize>) -> Result<Self> {
        if rows.start > rows.end || rows.end > self.rows() {
            return Err(Error::config(
                "dataset",
                format!("rows {rows:?} are outside 0..{}", self.rows()),
            ));
        }
        let (dx, dy) = (self.input_dim, self.output_dim);
        Self::new(
            self.inputs[rows.start * dx..rows.end * dx].to_vec(),
            self.targets[rows.start * dy..rows.end * dy].to_vec(),
            dx,
            dy,
        )
    }

    /// The same rows with each input extended by the one-hot code of block `k` of `blocks`
    /// (`blocks` more columns, 1 in column `D + k`): the inputs of a feature network shared by
    /// blocks ([`crate::memory::MemoryConfig::shared_features`]).
    pub fn with_one_hot(&self, k: usize, blocks: usize) -> Result<Self> {
        if k >= blocks {
            return Err(Error::dims(
                "one-hot code (below the number of blocks)",
                blocks,
                k,
            ));
        }
        let dx = self.input_dim;
        let mut x = Vec::with_capacity(self.rows() * (dx + blocks));
        for row in self.inputs.chunks_exact(dx) {
            x.extend_from_slice(row);
            x.extend((0..blocks).map(|j| f64::from(u8::from(j == k))));
        }
        Self::new(x, self.targets.clone(), dx + blocks, self.output_dim)
    }

    /// The rows of `parts` (of equal dimensions) one after another; `None` for no parts.
    pub fn concat(parts: &[&Dataset]) -> Result<Option<Self>> {
        let Some(first) = parts.first() else {
            return Ok(None);
        };
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for d in parts {
            crate::error::check_len("concatenated input dimension", first.input_dim, d.input_dim)?;
            crate::error::check_len(
                "concatenated output dimension",
                first.output_dim,
                d.output_dim,
            )?;
            x.extend_from_slice(&d.inputs);
            y.extend_from_slice(&d.targets);
        }
        Self::new(x, y, first.input_dim, first.output_dim).map(Some)
    }
}

/// Progress of one epoch.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpochStats {
    /// 0-based epoch.
    pub epoch: usize,
    /// Mean minibatch loss (z-scored units; MSE during the warm start).
    pub train_loss: f64,
    /// Mean hold-out NLL per row in z-scored units, including `0.5 p log 2 pi` (None without a
    /// hold-out set).
    pub holdout_nll: Option<f64>,
    /// Whether this epoch was MSE warm start.
    pub warm_start: bool,
}

/// Summary of a training run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainReport {
    /// Rows used for gradient steps.
    pub train_rows: usize,
    /// Rows held out for early stopping.
    pub holdout_rows: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
    /// Hold-out NLL of the kept weights (z-scored units, per row), if there was a hold-out set.
    pub best_holdout_nll: Option<f64>,
    /// Per-epoch statistics.
    pub history: Vec<EpochStats>,
}

const ADAM_BETA1: f32 = 0.9;
const ADAM_BETA2: f32 = 0.999;
const ADAM_EPS: f32 = 1e-8;
const EVAL_CHUNK: usize = 2048;

/// Mean hold-out NLL (z-scored, with the constant) over rows `idx` of `xz`/`yz`.
fn holdout_nll(
    net: &Network,
    xz: &[f32],
    yz: &[f32],
    idx: &[usize],
    ws: &mut Workspace,
    yb: &mut Vec<f32>,
) -> f64 {
    let p = net.output_dim();
    let mut total = 0.0;
    for chunk in idx.chunks(EVAL_CHUNK) {
        gather(net, chunk, xz, yz, ws, yb);
        net.forward_z(chunk.len(), ws);
        total += mean_nll(net, chunk.len(), ws, yb) * chunk.len() as f64;
    }
    total / idx.len() as f64 + 0.5 * p as f64 * (2.0 * std::f64::consts::PI).ln()
}

/// Copies rows `idx` of the z-scored data into the workspace input and `yb`.
fn gather(
    net: &Network,
    idx: &[usize],
    xz: &[f32],
    yz: &[f32],
    ws: &mut Workspace,
    yb: &mut Vec<f32>,
) {
    let (dim, p) = (net.input_dim(), net.output_dim());
    ws.prepare(net, idx.len());
    yb.clear();
    for (b, &i) in idx.iter().enumerate() {
        ws.xz[b * dim..(b + 1) * dim].copy_from_slice(&xz[i * dim..(i + 1) * dim]);
        yb.extend_from_slice(&yz[i * p..(i + 1) * p]);
    }
}

/// Trains a network on `data`: z-scoring fitted on all of `data`, then `train.holdout_fraction`
/// of the rows held out (seeded split) for early stopping; `progress` is called after each epoch.
/// Same config and data give bitwise the same network.
pub fn train(
    data: &Dataset,
    config: &ModelConfig,
    progress: impl FnMut(&EpochStats),
) -> Result<(Network, TrainReport)> {
    config.validate()?;
    let n = data.rows();
    if n < 2 {
        return Err(Error::config(
            "dataset",
            format!("needs at least 2 rows to train, got {n}"),
        ));
    }
    let (dim, p) = (data.input_dim(), data.output_dim());
    let norm = Normalizer::fit(data.inputs(), dim, data.targets(), p);
    let (xz, mut yz) = (z_inputs(&norm, data.inputs()), vec![0.0f32; n * p]);
    for (y, out) in data.targets().chunks_exact(p).zip(yz.chunks_exact_mut(p)) {
        norm.normalize_target(y, out);
    }
    let net = Network::init(&config.network, norm, &mut stream(config.train.seed, 1))?;
    // The first-layer rows of `network.linear_inputs` get no gradient, so they stay at zero.
    let frozen: Vec<Range<usize>> =
        super::network::linear_rows(&config.network, &net.layout).collect();
    fit_params(net, &xz, &yz, config, &frozen, progress)
}

/// `net` with its covariance head (and its log-precision bounds) trained again, from its current
/// weights, on rows whose residuals from the mean are `residuals` (original units, `n x p`, row
/// i the residual at row i of `inputs`, `n x D`); the hidden layers and the mean head are held.
/// For a head fitted on residuals the mean did not see, such as a cross-fit's (the example
/// `residual_head_probe`, docs/EXPERIMENTS.md). Settings as [`train`] (the hold-out split and
/// the early stopping of `config.train`); deterministic.
pub fn refit_covariance(
    net: &Network,
    inputs: &[f64],
    residuals: &[f64],
    config: &ModelConfig,
) -> Result<(Network, TrainReport)> {
    config.validate()?;
    let (dim, p) = (net.input_dim(), net.output_dim());
    let n = inputs.len() / dim;
    crate::error::check_len("inputs (rows x the input dimension)", n * dim, inputs.len())?;
    crate::error::check_len(
        "residuals (rows x the output dimension)",
        n * p,
        residuals.len(),
    )?;
    if n < 2 {
        return Err(Error::config(
            "covariance refit",
            format!("needs at least 2 rows, got {n}"),
        ));
    }
    let norm = net.normalizer();
    let xz = z_inputs(norm, inputs);
    let mut ws = Workspace::default();
    ws.prepare(net, n);
    ws.xz[..n * dim].copy_from_slice(&xz);
    net.forward_z(n, &mut ws);
    let yz: Vec<f32> = (0..n * p)
        .map(|t| ws.mean[t] + (residuals[t] / norm.y_std[t % p]) as f32)
        .collect();
    let frozen: Vec<Range<usize>> = net
        .tensors()
        .iter()
        .filter(|t| t.name != "cov_head" && t.name != "log_precision_bounds")
        .map(|t| t.offset..t.offset + t.len())
        .collect();
    fit_params(net.clone(), &xz, &yz, config, &frozen, |_| {})
}

/// Stream `k` of the ChaCha8 generator seeded with `seed` (1: initialisation, 2: the hold-out
/// split, 3: the minibatch order).
fn stream(seed: u64, k: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(k);
    r
}

/// Rows of raw `inputs` z-scored by `norm`, in f32.
fn z_inputs(norm: &Normalizer, inputs: &[f64]) -> Vec<f32> {
    let dim = norm.input_dim();
    let mut xz = vec![0.0f32; inputs.len()];
    for (x, out) in inputs.chunks_exact(dim).zip(xz.chunks_exact_mut(dim)) {
        let x: Vec<f32> = x.iter().map(|v| *v as f32).collect();
        norm.normalize_input(&x, out);
    }
    xz
}

/// Adam from `net`'s weights on the z-scored rows `xz`/`yz`, the parameters in `frozen` held,
/// with the hold-out split and early stopping of `config.train`.
fn fit_params(
    mut net: Network,
    xz: &[f32],
    yz: &[f32],
    config: &ModelConfig,
    frozen: &[Range<usize>],
    mut progress: impl FnMut(&EpochStats),
) -> Result<(Network, TrainReport)> {
    let tc = &config.train;
    let n = xz.len() / net.input_dim();
    let (mut split_rng, mut shuffle_rng) = (stream(tc.seed, 2), stream(tc.seed, 3));

    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut split_rng);
    let holdout = if tc.holdout_fraction > 0.0 {
        ((tc.holdout_fraction * n as f64).round() as usize).clamp(1, n - 1)
    } else {
        0
    };
    let (hold_idx, train_idx) = order.split_at(holdout);
    let (hold_idx, mut train_idx) = (hold_idx.to_vec(), train_idx.to_vec());

    let np = net.params.len();
    let decay: Vec<bool> = {
        let mut mask = vec![false; np];
        for t in net.tensors() {
            mask[t.offset..t.offset + t.len()].fill(t.decay);
        }
        // Held parameters get neither a gradient (below) nor weight decay.
        for r in frozen {
            mask[r.clone()].fill(false);
        }
        mask
    };
    let (mut m, mut v, mut grad) = (vec![0.0f32; np], vec![0.0f32; np], vec![0.0f32; np]);
    let mut step = 0i32;
    let (mut ws, mut gws, mut yb) = (Workspace::default(), GradWorkspace::default(), Vec::new());
    let mut best: Option<(f64, usize, Vec<f32>)> = None;
    let mut since_best = 0;
    let mut history = Vec::new();
    let opts = LossOptions {
        beta_nll: tc.beta_nll,
        var_bound_penalty: tc.var_bound_penalty,
        mse: false,
    };
    for epoch in 0..tc.max_epochs {
        let warm = epoch < tc.warm_start_epochs;
        let opts = LossOptions { mse: warm, ..opts };
        train_idx.shuffle(&mut shuffle_rng);
        let (mut loss_sum, mut batches) = (0.0, 0usize);
        for batch in train_idx.chunks(tc.batch_size) {
            gather(&net, batch, xz, yz, &mut ws, &mut yb);
            net.forward_z(batch.len(), &mut ws);
            let loss = loss_and_grad(&net, batch.len(), &ws, &yb, opts, &mut gws, &mut grad);
            for r in frozen {
                grad[r.clone()].fill(0.0);
            }
            if !loss.is_finite() || grad.iter().any(|g| !g.is_finite()) {
                return Err(Error::non_finite(format!(
                    "training loss or gradient at epoch {epoch} (try a smaller learning_rate)"
                )));
            }
            loss_sum += loss;
            batches += 1;
            step += 1;
            let (c1, c2) = (1.0 - ADAM_BETA1.powi(step), 1.0 - ADAM_BETA2.powi(step));
            let params = &mut net.params[..np];
            let (lr, weight_decay) = (tc.learning_rate, tc.weight_decay);
            let (m, v, grad, decay) = (&mut m, &mut v, &grad, &decay);
            // `move`: the scalars become the closure's own values, so the loop vectorises (read
            // through references, they were reloaded every iteration).
            vectorized(
                #[inline(always)]
                move || {
                    let moments = m.iter_mut().zip(v.iter_mut());
                    let rows = params.iter_mut().zip(grad).zip(decay).zip(moments);
                    for (((w, &g), &decays), (m, v)) in rows {
                        *m = ADAM_BETA1 * *m + (1.0 - ADAM_BETA1) * g;
                        *v = ADAM_BETA2 * *v + (1.0 - ADAM_BETA2) * g * g;
                        let update = (*m / c1) / ((*v / c2).sqrt() + ADAM_EPS);
                        let wd = if decays { weight_decay * *w } else { 0.0 };
                        *w -= lr * (update + wd);
                    }
                },
            );
            net.refresh_heads();
        }
        let holdout_nll =
            (!hold_idx.is_empty()).then(|| holdout_nll(&net, xz, yz, &hold_idx, &mut ws, &mut yb));
        let stats = EpochStats {
            epoch,
            train_loss: loss_sum / batches.max(1) as f64,
            holdout_nll,
            warm_start: warm,
        };
        progress(&stats);
        history.push(stats);
        if warm {
            continue;
        }
        match holdout_nll {
            Some(h) if !h.is_finite() => {
                return Err(Error::non_finite(format!("hold-out NLL at epoch {epoch}")));
            }
            Some(h) if best.as_ref().is_none_or(|b| h < b.0) => {
                best = Some((h, epoch, net.params.clone()));
                since_best = 0;
            }
            Some(_) => {
                since_best += 1;
                if since_best >= tc.patience {
                    break;
                }
            }
            None => {}
        }
    }
    let epochs = history.len();
    let (best_holdout_nll, best_epoch) = match best {
        Some((h, e, params)) => {
            net.params = params;
            net.refresh_heads();
            (Some(h), e)
        }
        None => (None, epochs - 1),
    };
    tracing::info!(epochs, best_epoch, ?best_holdout_nll, "trained network");
    let report = TrainReport {
        train_rows: train_idx.len(),
        holdout_rows: hold_idx.len(),
        epochs,
        best_epoch,
        best_holdout_nll,
        history,
    };
    Ok((net, report))
}

impl ModelConfig {
    /// [`train`] without a progress callback.
    pub fn fit(&self, data: &Dataset) -> Result<(Network, TrainReport)> {
        train(data, self, |_| {})
    }
}
