//! Are two data sets one regression function or two? A Gaussian-process Bayes factor, the merge
//! test [`super::MergeTest::GpBayesFactor`].
//!
//! Per output, a Gaussian process with a squared-exponential kernel with one length per input
//! (automatic relevance determination), a signal and a noise variance, over inputs and targets
//! each standardised by its mean and deviation over both data sets together. H1: the two data
//! sets are one draw of the process; H2: two independent draws of the same process. Each
//! hypothesis's hyperparameters maximise its own evidence (type-II maximum likelihood, Adam on
//! their logarithms from lengths 1, signal variance 1 and noise variance 0.1 of the standardised
//! target), and
//!
//! `log BF = log p(a, b | H1) - log p(a | H2) - log p(b | H2)`,
//!
//! summed over the outputs. It is a difference of two densities of the same rows, so it has no
//! unit (scaling any input or output leaves the standardised data, and the factor, unchanged),
//! and its threshold, prior odds of one, is no constant of the system. Where the two data sets'
//! inputs lie far apart, the process's prior correlation between them vanishes and the factor
//! goes to 0 (no evidence either way); where they overlap, one function that explains both wins
//! by the Occam factor of not needing a second, and two different functions win by the misfit
//! of one. Measured against the network-based tests: docs/EXPERIMENTS.md, "One smooth function
//! or two".
//!
//! The cost is cubic in the rows: [`SameFunctionSettings::max_rows`] bounds them (about 0.5 s
//! per block on two cores at the defaults, 100 + 100 rows and 6 outputs; docs/EXPERIMENTS.md,
//! "Its cost").
//!
//! Written here rather than taken from a Gaussian-process crate: it needs only the exact
//! evidence and its gradient for one kernel, on faer, which the crate already uses; the crates
//! that offer it (`friedrich`, `egobox-gp`) bring their own linear-algebra stacks (nalgebra,
//! ndarray and linfa).

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};
use serde::{Deserialize, Serialize};

use crate::model::Dataset;
use crate::{Error, Result};

/// Settings of the Gaussian-process Bayes factor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SameFunctionSettings {
    /// Adam steps of each hypothesis's hyperparameter fit (>= 1; default 150).
    pub iterations: usize,
    /// Rows per data set at most (>= 2; default 100): a longer candidate episode is thinned to
    /// evenly spaced rows, and a block contributes the rows nearest to the candidate's inputs,
    /// as many as the candidate has. A compute budget (the factor costs `(2 max_rows)^3` per
    /// step), not a statistic.
    pub max_rows: usize,
    /// What "one function" is weighed against (default: [`Alternative::EveryOutput`]).
    pub alternative: Alternative,
}

impl Default for SameFunctionSettings {
    fn default() -> Self {
        Self {
            iterations: 150,
            max_rows: 100,
            alternative: Alternative::EveryOutput,
        }
    }
}

/// The hypothesis the merge weighs "every output one function" against, at prior odds one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Alternative {
    /// Every output two functions: the log odds are the sum of the outputs' log Bayes factors
    /// (the default).
    #[default]
    EveryOutput,
    /// Some outputs two functions, each of the `2^p - 1` non-empty sets of outputs equally
    /// likely: `log(2^p - 1) - log(prod_j (1 + e^-b_j) - 1)` for the outputs' factors `b_j`,
    /// so one output that two functions explain far better decides. Measured, not the
    /// default: docs/EXPERIMENTS.md, "Which outputs differ".
    SomeOutputs,
}

impl SameFunctionSettings {
    /// Checks ranges; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.iterations == 0 {
            return Err(Error::config(
                "memory.same_function.iterations",
                "must be at least 1",
            ));
        }
        if self.max_rows < 2 {
            return Err(Error::config(
                "memory.same_function.max_rows",
                "must be at least 2",
            ));
        }
        Ok(())
    }
}

/// The outcome of [`log_bayes_factor`].
#[derive(Clone, Debug, PartialEq)]
pub struct SameFunction {
    /// log p(a, b | one function) - log p(a) - log p(b) (nats), summed over the outputs.
    pub log_bf: f64,
    /// The same per output, in the targets' order (they sum to `log_bf`).
    pub per_output: Vec<f64>,
    /// Rows of `a` and of `b` compared.
    pub rows: [usize; 2],
}

impl SameFunction {
    /// The log odds of one function for every output against `alternative` (nats; prior odds
    /// one; see [`Alternative`]).
    pub fn log_odds(&self, alternative: Alternative) -> f64 {
        match alternative {
            Alternative::EveryOutput => self.log_bf,
            Alternative::SomeOutputs => {
                // log(prod_j (1 + e^-b_j) - 1) = log(e^s - 1), s = sum_j softplus(-b_j),
                // through log s so that factors of thousands of nats (s below f64's range)
                // stay finite: log softplus(x) is x where e^x is below 1e-13 of 1.
                let log_softplus = |x: f64| {
                    if x < -30.0 {
                        x
                    } else {
                        (x.max(0.0) + (-x.abs()).exp().ln_1p()).ln()
                    }
                };
                let logs: Vec<f64> = self.per_output.iter().map(|&b| log_softplus(-b)).collect();
                let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let log_s = top + logs.iter().map(|l| (l - top).exp()).sum::<f64>().ln();
                let s = log_s.exp();
                let log_expm1 = if s > 30.0 {
                    s + (-(-s).exp()).ln_1p()
                } else if s > 0.0 {
                    log_s + (s.exp_m1() / s).ln()
                } else {
                    log_s
                };
                let p = self.per_output.len() as i32;
                (2f64.powi(p) - 1.0).ln() - log_expm1
            }
        }
    }
}

/// A data set's pairs of rows: for each pair i < j (in the order (0, 1), (0, 2), ..., (1, 2),
/// ...) the squared difference of each standardised input, `d` values in a row. The same for
/// every output and every step of a fit, so computed once per data set.
struct Pairs {
    n: usize,
    d: usize,
    diff2: Vec<f64>,
}

impl Pairs {
    /// The pairs of the rows of `x` (n x `d`, row-major).
    fn new(x: &[f64], d: usize) -> Self {
        let n = x.len() / d;
        let row = |i: usize| &x[i * d..(i + 1) * d];
        let mut diff2 = Vec::with_capacity(n * n.saturating_sub(1) / 2 * d);
        for i in 0..n {
            for j in i + 1..n {
                diff2.extend(row(i).iter().zip(row(j)).map(|(a, b)| (a - b).powi(2)));
            }
        }
        Self { n, d, diff2 }
    }
}

/// Log-hyperparameters of one output's process: the inputs' lengths, the signal and the noise
/// variance.
#[derive(Clone, Debug)]
struct Hyper {
    log_len: Vec<f64>,
    log_signal: f64,
    log_noise: f64,
}

/// The lower bounds of the log-hyperparameters: lengths and signal variance `e^-10`, noise
/// variance `e^-12` of the standardised target's (the kernel matrix stays invertible).
const LOG_FLOOR: f64 = -10.0;
const LOG_NOISE_FLOOR: f64 = -12.0;

/// The log evidence of the targets `y` at `set`'s rows under `h`, and its gradient by (log
/// lengths, log signal, log noise).
fn evidence(set: &Pairs, y: &[f64], h: &Hyper) -> Result<(f64, Vec<f64>)> {
    let (n, d) = (set.n, set.d);
    let inv_l2 = h.inverse_squared_lengths();
    let (s2, e2) = (h.log_signal.exp(), h.log_noise.exp());
    let Solved {
        se,
        alpha,
        kinv,
        llt,
    } = solved(set, y, h)?;
    let log_det: f64 = (0..n).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
    let fit: f64 = (0..n).map(|i| y[i] * alpha[(i, 0)]).sum();
    let value = -0.5 * (fit + log_det + n as f64 * (2.0 * std::f64::consts::PI).ln());
    // d log Z / d theta = 1/2 sum_ij W_ij dK_ij / d theta, W = alpha alpha^T - K^-1: each pair
    // i < j counts twice, the diagonal (no length term) once.
    let mut grad = vec![0.0; d + 2];
    let mut pair = 0;
    for i in 0..n {
        let wii = alpha[(i, 0)] * alpha[(i, 0)] - kinv[(i, i)];
        grad[d] += 0.5 * wii * s2;
        grad[d + 1] += 0.5 * wii * e2;
        for j in i + 1..n {
            let wk = (alpha[(i, 0)] * alpha[(j, 0)] - kinv[(i, j)]) * se[pair];
            let q = &set.diff2[pair * d..(pair + 1) * d];
            for ((g, a), l) in grad[..d].iter_mut().zip(q).zip(&inv_l2) {
                *g += wk * a * l;
            }
            grad[d] += wk;
            pair += 1;
        }
    }
    if !value.is_finite() || grad.iter().any(|g| !g.is_finite()) {
        return Err(Error::non_finite("Gaussian-process evidence"));
    }
    Ok((value, grad))
}

impl Hyper {
    /// `1 / length^2` of each input.
    fn inverse_squared_lengths(&self) -> Vec<f64> {
        self.log_len.iter().map(|l| (-2.0 * l).exp()).collect()
    }
}

/// The squared-exponential kernel (no noise), signal variance `s2`, of two standardised rows
/// whose inputs differ by the squares `diff2`, `1 / length^2` of each input in `inv_l2`.
fn squared_exponential(s2: f64, inv_l2: &[f64], diff2: impl Iterator<Item = f64>) -> f64 {
    let r2: f64 = diff2.zip(inv_l2).map(|(q, l)| q * l).sum();
    s2 * (-0.5 * r2).exp()
}

/// A data set's kernel matrix plus noise K under one set of hyperparameters, solved.
struct Solved {
    /// The kernel of each pair i < j (in [`Pairs`]' order).
    se: Vec<f64>,
    /// `K^-1 y` (n x 1).
    alpha: Mat<f64>,
    /// `K^-1`.
    kinv: Mat<f64>,
    /// K's Cholesky factor.
    llt: faer::linalg::solvers::Llt<f64>,
}

/// `set`'s K under `h` with targets `y`, solved; an error when K does not factor.
fn solved(set: &Pairs, y: &[f64], h: &Hyper) -> Result<Solved> {
    let (n, d) = (set.n, set.d);
    let inv_l2 = h.inverse_squared_lengths();
    let (s2, e2) = (h.log_signal.exp(), h.log_noise.exp());
    let se: Vec<f64> = set
        .diff2
        .chunks_exact(d)
        .map(|q| squared_exponential(s2, &inv_l2, q.iter().copied()))
        .collect();
    let mut k = Mat::<f64>::zeros(n, n);
    let mut pair = 0;
    for i in 0..n {
        k[(i, i)] = s2 + e2;
        for j in i + 1..n {
            k[(i, j)] = se[pair];
            k[(j, i)] = se[pair];
            pair += 1;
        }
    }
    let llt = k.llt(Side::Lower).map_err(|_| Error::NotPositiveDefinite {
        what: "the Gaussian-process kernel matrix".into(),
    })?;
    let alpha = llt.solve(Mat::from_fn(n, 1, |i, _| y[i]));
    let kinv = llt.inverse();
    Ok(Solved {
        se,
        alpha,
        kinv,
        llt,
    })
}

/// The largest total log evidence of `sets` (each a data set's pairs and one output's targets)
/// under one set of hyperparameters reached by `iterations` Adam steps, and those
/// hyperparameters.
fn max_evidence(sets: &[(&Pairs, &[f64])], iterations: usize) -> Result<(f64, Hyper)> {
    let d = sets[0].0.d;
    let mut h = Hyper {
        log_len: vec![0.0; d],
        log_signal: 0.0,
        log_noise: 0.1f64.ln(),
    };
    // Adam's defaults (Kingma and Ba 2015) with step 0.05 on the logarithms.
    let (rate, b1, b2, eps): (f64, f64, f64, f64) = (0.05, 0.9, 0.999, 1e-8);
    let (mut m, mut v) = (vec![0.0; d + 2], vec![0.0; d + 2]);
    let mut best = (f64::NEG_INFINITY, h.clone());
    for t in 1..=iterations {
        let mut total = 0.0;
        let mut grad = vec![0.0; d + 2];
        for (pairs, y) in sets {
            let (value, g) = evidence(pairs, y, &h)?;
            total += value;
            grad.iter_mut().zip(&g).for_each(|(a, b)| *a += b);
        }
        if total > best.0 {
            best = (total, h.clone());
        }
        let (c1, c2) = (1.0 - b1.powi(t as i32), 1.0 - b2.powi(t as i32));
        for (k, g) in grad.iter().enumerate() {
            m[k] = b1 * m[k] + (1.0 - b1) * g;
            v[k] = b2 * v[k] + (1.0 - b2) * g * g;
            let step = rate * (m[k] / c1) / ((v[k] / c2).sqrt() + eps);
            let (p, floor) = match k {
                k if k < d => (&mut h.log_len[k], LOG_FLOOR),
                k if k == d => (&mut h.log_signal, LOG_FLOOR),
                _ => (&mut h.log_noise, LOG_NOISE_FLOOR),
            };
            *p = (*p + step).max(floor);
        }
    }
    Ok(best)
}

/// Each column's mean and deviation (1 where it is 0) over the rows of `parts`.
fn column_moments(
    parts: &[&Dataset],
    column: impl Fn(&Dataset) -> (&[f64], usize),
) -> Vec<(f64, f64)> {
    let width = column(parts[0]).1;
    let rows: usize = parts.iter().map(|p| p.rows()).sum();
    (0..width)
        .map(|c| {
            let values = || {
                parts
                    .iter()
                    .flat_map(|p| column(p).0.chunks_exact(width).map(move |r| r[c]))
            };
            let mean = values().sum::<f64>() / rows as f64;
            let var = values().map(|v| (v - mean).powi(2)).sum::<f64>() / rows as f64;
            (mean, if var > 0.0 { var.sqrt() } else { 1.0 })
        })
        .collect()
}

/// `data`'s inputs at rows `picked`, each column standardised by `xs` (n x D, row-major).
fn standard_inputs(data: &Dataset, picked: &[usize], xs: &[(f64, f64)]) -> Vec<f64> {
    let d = data.input_dim();
    picked
        .iter()
        .flat_map(|&i| (0..d).map(move |k| (data.inputs()[i * d + k] - xs[k].0) / xs[k].1))
        .collect()
}

/// `data`'s output `j` at rows `picked`, standardised by `ys[j]`.
fn standard_target(data: &Dataset, picked: &[usize], ys: &[(f64, f64)], j: usize) -> Vec<f64> {
    let p = data.output_dim();
    picked
        .iter()
        .map(|&i| (data.targets()[i * p + j] - ys[j].0) / ys[j].1)
        .collect()
}

/// At most `n` evenly spaced row indices of `rows` rows (all of them if `rows <= n`).
fn thinned(rows: usize, n: usize) -> Vec<usize> {
    if rows <= n {
        return (0..rows).collect();
    }
    (0..n).map(|i| i * rows / n).collect()
}

/// The `n` rows of `block` (indices, ascending; standardised inputs, `d` a row) whose inputs lie
/// nearest to any row of `to`; all of them if it has at most `n`.
fn nearest(block: &[f64], to: &[f64], d: usize, n: usize) -> Vec<usize> {
    let rows = block.len() / d;
    if rows <= n {
        return (0..rows).collect();
    }
    let mut dist: Vec<(f64, usize)> = block
        .chunks_exact(d)
        .enumerate()
        .map(|(i, r)| {
            let near = to
                .chunks_exact(d)
                .map(|t| t.iter().zip(r).map(|(a, b)| (a - b).powi(2)).sum::<f64>())
                .fold(f64::INFINITY, f64::min);
            (near, i)
        })
        .collect();
    dist.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut picked: Vec<usize> = dist[..n].iter().map(|&(_, i)| i).collect();
    picked.sort_unstable();
    picked
}

/// The Gaussian-process Bayes factor of one function for `block`'s and `candidate`'s rows
/// against two (see the module docs): `candidate` thinned to at most `settings.max_rows`
/// rows, `block` the as many rows nearest to them. The outputs are spread over threads
/// (the result does not depend on how many).
pub fn log_bayes_factor(
    block: &Dataset,
    candidate: &Dataset,
    settings: &SameFunctionSettings,
) -> Result<SameFunction> {
    settings.validate()?;
    if block.input_dim() != candidate.input_dim() || block.output_dim() != candidate.output_dim() {
        return Err(Error::dims(
            "the block's and the candidate's columns",
            block.input_dim() + block.output_dim(),
            candidate.input_dim() + candidate.output_dim(),
        ));
    }
    if block.rows() < 2 || candidate.rows() < 2 {
        return Err(Error::config(
            "memory.merge_test",
            "gp_bayes_factor needs at least 2 transitions in the block and in the episode",
        ));
    }
    let both = [block, candidate];
    let xs = column_moments(&both, |p| (p.inputs(), p.input_dim()));
    let ys = column_moments(&both, |p| (p.targets(), p.output_dim()));
    let d = block.input_dim();
    let c_rows = thinned(candidate.rows(), settings.max_rows);
    let c_x = standard_inputs(candidate, &c_rows, &xs);
    let all: Vec<usize> = (0..block.rows()).collect();
    let block_x = standard_inputs(block, &all, &xs);
    let b_rows = nearest(&block_x, &c_x, d, c_rows.len());
    let b_x: Vec<f64> = b_rows
        .iter()
        .flat_map(|&i| &block_x[i * d..(i + 1) * d])
        .copied()
        .collect();
    let union = Pairs::new(&[b_x.as_slice(), c_x.as_slice()].concat(), d);
    let (b_pairs, c_pairs) = (Pairs::new(&b_x, d), Pairs::new(&c_x, d));
    let outputs: Vec<usize> = (0..block.output_dim()).collect();
    let per_output = |&j: &usize| -> Result<f64> {
        let b_y = standard_target(block, &b_rows, &ys, j);
        let c_y = standard_target(candidate, &c_rows, &ys, j);
        let both_y = [b_y.as_slice(), c_y.as_slice()].concat();
        let (one, _) = max_evidence(&[(&union, &both_y)], settings.iterations)?;
        let (two, _) = max_evidence(&[(&b_pairs, &b_y), (&c_pairs, &c_y)], settings.iterations)?;
        Ok(one - two)
    };
    let per_output =
        super::merge::parallel_map(&outputs, per_output, "the Gaussian-process factor")?
            .into_iter()
            .collect::<Result<Vec<f64>>>()?;
    Ok(SameFunction {
        log_bf: per_output.iter().sum(),
        per_output,
        rows: [b_rows.len(), c_rows.len()],
    })
}

/// One Gaussian process per output of a data set, each with the hyperparameters of its own
/// evidence, on inputs and targets standardised over the data set: the predictive of the
/// nonparametric model the Bayes factor compares with (used to measure calibration beside the
/// network's, docs/EXPERIMENTS.md).
pub struct GaussianProcesses {
    inputs: Vec<(f64, f64)>,
    targets: Vec<(f64, f64)>,
    x: Vec<f64>,
    outputs: Vec<Process>,
}

/// One output's fitted process: its hyperparameters, `1 / length^2` of each input, `K^-1 y`
/// and `K^-1`.
struct Process {
    hyper: Hyper,
    inv_l2: Vec<f64>,
    alpha: Vec<f64>,
    kinv: Mat<f64>,
}

impl GaussianProcesses {
    /// Fits every output of `data` (at least 2 rows; thinned to `settings.max_rows` evenly
    /// spaced rows) by `settings.iterations` Adam steps on its evidence.
    pub fn fit(data: &Dataset, settings: &SameFunctionSettings) -> Result<Self> {
        settings.validate()?;
        if data.rows() < 2 {
            return Err(Error::config(
                "memory.same_function",
                "a Gaussian process needs at least 2 transitions",
            ));
        }
        let inputs = column_moments(&[data], |p| (p.inputs(), p.input_dim()));
        let targets = column_moments(&[data], |p| (p.targets(), p.output_dim()));
        let rows = thinned(data.rows(), settings.max_rows);
        let x = standard_inputs(data, &rows, &inputs);
        let pairs = Pairs::new(&x, data.input_dim());
        let outputs: Vec<usize> = (0..data.output_dim()).collect();
        let fit = |&j: &usize| -> Result<Process> {
            let y = standard_target(data, &rows, &targets, j);
            let (_, hyper) = max_evidence(&[(&pairs, &y)], settings.iterations)?;
            let Solved { alpha, kinv, .. } = solved(&pairs, &y, &hyper)?;
            Ok(Process {
                inv_l2: hyper.inverse_squared_lengths(),
                hyper,
                alpha: (0..alpha.nrows()).map(|i| alpha[(i, 0)]).collect(),
                kinv,
            })
        };
        let outputs = super::merge::parallel_map(&outputs, fit, "the Gaussian processes")?
            .into_iter()
            .collect::<Result<_>>()?;
        Ok(Self {
            inputs,
            targets,
            x,
            outputs,
        })
    }

    /// The predictive mean and variance (noise included) of every output at `inputs` (row
    /// major, the data set's input width), in the targets' units: two n x p row-major arrays.
    pub fn predict(&self, inputs: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let d = self.inputs.len();
        if inputs.len() % d != 0 {
            return Err(Error::dims(
                "Gaussian-process inputs (a multiple of D)",
                d,
                inputs.len(),
            ));
        }
        let p = self.outputs.len();
        let rows = inputs.len() / d;
        let (mut mean, mut var) = (vec![0.0; rows * p], vec![0.0; rows * p]);
        let train = self.x.len() / d;
        for r in 0..rows {
            let z: Vec<f64> = (0..d)
                .map(|k| (inputs[r * d + k] - self.inputs[k].0) / self.inputs[k].1)
                .collect();
            for (j, out) in self.outputs.iter().enumerate() {
                let s2 = out.hyper.log_signal.exp();
                let ks: Vec<f64> = self
                    .x
                    .chunks_exact(d)
                    .map(|t| {
                        let diff2 = t.iter().zip(&z).map(|(a, b)| (a - b).powi(2));
                        squared_exponential(s2, &out.inv_l2, diff2)
                    })
                    .collect();
                let m: f64 = ks.iter().zip(&out.alpha).map(|(a, b)| a * b).sum();
                let mut quad = 0.0;
                for a in 0..train {
                    let row: f64 = (0..train).map(|b| out.kinv[(a, b)] * ks[b]).sum();
                    quad += ks[a] * row;
                }
                let v = (s2 - quad).max(0.0) + out.hyper.log_noise.exp();
                let (mu, sd) = self.targets[j];
                mean[r * p + j] = mu + sd * m;
                var[r * p + j] = sd * sd * v;
            }
        }
        Ok((mean, var))
    }
}
