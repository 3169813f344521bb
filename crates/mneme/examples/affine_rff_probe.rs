//! Would a model whose structure is affine in the action, with generic smooth features of the
//! state, be accurate enough off its trajectories to tell the arm's environments apart? Per
//! environment A of each run folder, a Bayesian linear regression on A's first `K` episodes
//! with features `psi(s) (x) [1, u]`: psi = [1, s, random Fourier features of s] over the
//! z-scored state part of the input, u the action part (the input's last `a` columns, scaled by
//! its standard deviation only, so u = 0 stays zero torque); one regression per z-scored
//! output, its prior precision and noise by the evidence (MacKay's updates), the features'
//! length scale by the evidence over a grid. Scored on A's later episodes and on the other
//! environments' episodes against the method's model of the same rows
//! (`memory.model` of the run).
//!
//! `cargo run --release -p mneme --example affine_rff_probe -- K RUN_DIR...` prints per study
//! the RMSE of the later rows over the method's (per output), each model's joint 90% coverage of
//! later / other rows, and `need`: the factor on the covariance at which the later rows reach
//! 0.80 coverage over the one at which the other environments' rows reach 0.10 (below 1: one
//! scale meets both).

mod common;

use anyhow::{Context, Result};
use common::{Study, fit_of, predictive_row, probe_args, quantile};
use faer::Mat;
use mneme::model::{Dataset, WorldModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Per column of the row-major `values` (`dim` columns): the mean and the standard deviation
/// (at least `floor`).
fn moments(values: &[f64], dim: usize, floor: f64) -> (Vec<f64>, Vec<f64>) {
    let n = (values.len() / dim) as f64;
    let col = |j: usize| values.chunks_exact(dim).map(move |x| x[j]);
    let mean: Vec<f64> = (0..dim).map(|j| col(j).sum::<f64>() / n).collect();
    let std = (0..dim)
        .map(|j| {
            (col(j).map(|v| (v - mean[j]).powi(2)).sum::<f64>() / n)
                .sqrt()
                .max(floor)
        })
        .collect();
    (mean, std)
}

/// Random Fourier features of the state with an action-affine expansion.
struct Features {
    mean: Vec<f64>,
    std: Vec<f64>,
    u_std: Vec<f64>,
    w: Vec<f64>,
    b: Vec<f64>,
    m: usize,
    s_dim: usize,
}

impl Features {
    fn new(fit: &Dataset, a: usize, m: usize, length: f64, seed: u64) -> Self {
        let dim = fit.input_dim();
        let s_dim = dim - a;
        let n = fit.rows() as f64;
        let col = |j: usize| fit.inputs().chunks_exact(dim).map(move |x| x[j]);
        let (mean, std) = moments(fit.inputs(), dim, 1e-9);
        let u_std = (s_dim..dim)
            .map(|j| (col(j).map(|v| v * v).sum::<f64>() / n).sqrt().max(1e-9))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let w = (0..s_dim * m)
            .map(|_| rng.sample::<f64, _>(StandardNormal) / length)
            .collect();
        let b = (0..m)
            .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
            .collect();
        Self {
            mean,
            std,
            u_std,
            w,
            b,
            m,
            s_dim,
        }
    }

    fn dim(&self) -> usize {
        (1 + self.s_dim + self.m) * (1 + self.u_std.len())
    }

    fn row(&self, x: &[f64]) -> Vec<f64> {
        let s: Vec<f64> = (0..self.s_dim)
            .map(|j| (x[j] - self.mean[j]) / self.std[j])
            .collect();
        let mut psi = vec![1.0];
        psi.extend(&s);
        let scale = (2.0 / self.m as f64).sqrt();
        for k in 0..self.m {
            let z: f64 = (0..self.s_dim)
                .map(|j| self.w[k * self.s_dim + j] * s[j])
                .sum();
            psi.push(scale * (z + self.b[k]).cos());
        }
        let mut out = psi.clone();
        for (j, us) in self.u_std.iter().enumerate() {
            let u = x[self.s_dim + j] / us;
            out.extend(psi.iter().map(|p| p * u));
        }
        out
    }

    fn design(&self, d: &Dataset) -> Mat<f64> {
        let rows: Vec<Vec<f64>> = d
            .inputs()
            .chunks_exact(d.input_dim())
            .map(|x| self.row(x))
            .collect();
        Mat::from_fn(rows.len(), self.dim(), |i, k| rows[i][k])
    }
}

/// One output's Bayesian linear regression, prior precision alpha and noise precision beta by
/// the evidence.
struct Blr {
    mean: Vec<f64>,
    cov: Mat<f64>,
    beta: f64,
    log_evidence: f64,
}

fn fit_blr(phi: &Mat<f64>, y: &[f64]) -> Result<Blr> {
    let (n, d) = (phi.nrows(), phi.ncols());
    let gram = phi.transpose() * phi;
    let eig = gram
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| anyhow::anyhow!("eigen: {e:?}"))?;
    let lam: Vec<f64> = (0..d).map(|i| eig.S()[i].max(0.0)).collect();
    let u = eig.U();
    let py: Vec<f64> = (0..d)
        .map(|k| (0..n).map(|i| phi[(i, k)] * y[i]).sum())
        .collect();
    let upy: Vec<f64> = (0..d)
        .map(|i| (0..d).map(|k| u[(k, i)] * py[k]).sum())
        .collect();
    let yy: f64 = y.iter().map(|v| v * v).sum();
    let (mut alpha, mut beta) = (1.0, 1.0 / (yy / n as f64).max(1e-12));
    for _ in 0..200 {
        // Mean in the eigenbasis: beta U^T Phi^T y / (alpha + beta lam).
        let c: Vec<f64> = (0..d)
            .map(|i| beta * upy[i] / (alpha + beta * lam[i]))
            .collect();
        let gamma: f64 = lam.iter().map(|l| beta * l / (alpha + beta * l)).sum();
        let mm: f64 = c.iter().map(|v| v * v).sum();
        // |y - Phi m|^2 = y'y - 2 m'Phi'y + m'Gram m.
        let fit: f64 = yy - 2.0 * (0..d).map(|i| c[i] * upy[i]).sum::<f64>()
            + (0..d).map(|i| lam[i] * c[i] * c[i]).sum::<f64>();
        let (a2, b2) = (
            gamma / mm.max(1e-12),
            (n as f64 - gamma).max(1e-6) / fit.max(1e-12),
        );
        let done = (a2 / alpha).ln().abs() < 1e-6 && (b2 / beta).ln().abs() < 1e-6;
        (alpha, beta) = (a2.clamp(1e-8, 1e8), b2.clamp(1e-8, 1e12));
        if done {
            break;
        }
    }
    let c: Vec<f64> = (0..d)
        .map(|i| beta * upy[i] / (alpha + beta * lam[i]))
        .collect();
    let mean: Vec<f64> = (0..d)
        .map(|k| (0..d).map(|i| u[(k, i)] * c[i]).sum())
        .collect();
    let scaled = Mat::from_fn(d, d, |a, i| u[(a, i)] / (alpha + beta * lam[i]));
    let cov = &scaled * u.transpose();
    let fit: f64 = (0..n)
        .map(|i| (y[i] - (0..d).map(|k| phi[(i, k)] * mean[k]).sum::<f64>()).powi(2))
        .sum();
    let mm: f64 = mean.iter().map(|v| v * v).sum();
    let log_det: f64 = lam.iter().map(|l| (alpha + beta * l).ln()).sum();
    let log_evidence = 0.5
        * (d as f64 * alpha.ln() + n as f64 * beta.ln()
            - beta * fit
            - alpha * mm
            - log_det
            - n as f64 * std::f64::consts::TAU.ln());
    Ok(Blr {
        mean,
        cov,
        beta,
        log_evidence,
    })
}

/// The affine model of `fit`: per output (z-scored) a regression, the grid's best length.
struct Affine {
    features: Features,
    outputs: Vec<Blr>,
    y_mean: Vec<f64>,
    y_std: Vec<f64>,
}

impl Affine {
    fn fit(fit: &Dataset, a: usize) -> Result<Self> {
        let p = fit.output_dim();
        let col = |j: usize| fit.targets().chunks_exact(p).map(move |y| y[j]);
        let (y_mean, y_std) = moments(fit.targets(), p, 1e-12);
        let mut best: Option<(f64, Affine)> = None;
        for length in [0.5, 1.0, 2.0, 4.0, 8.0] {
            let features = Features::new(fit, a, 150, length, 7);
            let phi = features.design(fit);
            let mut outputs = Vec::new();
            for j in 0..p {
                let y: Vec<f64> = col(j).map(|v| (v - y_mean[j]) / y_std[j]).collect();
                outputs.push(fit_blr(&phi, &y)?);
            }
            let ev: f64 = outputs.iter().map(|o| o.log_evidence).sum();
            if best.as_ref().is_none_or(|(b, _)| ev > *b) {
                best = Some((
                    ev,
                    Affine {
                        features,
                        outputs,
                        y_mean: y_mean.clone(),
                        y_std: y_std.clone(),
                    },
                ));
            }
        }
        Ok(best.context("no length")?.1)
    }

    /// Per row: mean and diagonal covariance (original units).
    fn predict(&self, d: &Dataset) -> Vec<(Vec<f64>, Mat<f64>)> {
        let p = self.outputs.len();
        let phi = self.features.design(d);
        let quad: Vec<Mat<f64>> = self.outputs.iter().map(|o| &phi * &o.cov).collect();
        (0..d.rows())
            .map(|i| {
                let mut mean = Vec::with_capacity(p);
                let mut var = Vec::with_capacity(p);
                for (j, o) in self.outputs.iter().enumerate() {
                    let m: f64 = (0..phi.ncols()).map(|k| phi[(i, k)] * o.mean[k]).sum();
                    let q: f64 = (0..phi.ncols())
                        .map(|k| phi[(i, k)] * quad[j][(i, k)])
                        .sum();
                    mean.push(self.y_mean[j] + self.y_std[j] * m);
                    var.push(self.y_std[j].powi(2) * (1.0 / o.beta + q));
                }
                (
                    mean,
                    Mat::from_fn(p, p, |a, b| if a == b { var[a] } else { 0.0 }),
                )
            })
            .collect()
    }
}

fn need(later: &mut [f64], other: &mut [f64], q90: f64) -> f64 {
    (quantile(later, 0.8) / q90) / (quantile(other, 0.1) / q90)
}

fn main() -> Result<()> {
    let (k, runs) = probe_args("affine_rff_probe")?;
    println!(
        "dir env k | rmse later / method's (per output) | method cov later other need | affine cov later other need"
    );
    for (dir, run) in &runs {
        for env in &run.envs() {
            let Some(Study {
                fit,
                lengths,
                later,
                other,
            }) = run.study(env, k)?
            else {
                continue;
            };
            let p = fit.output_dim();
            let q90 = ChiSquared::new(p as f64)?.inverse_cdf(0.9);
            let (method, _, _) =
                WorldModel::fit_calibrated(&run.config.memory.model, &fit, &lengths)?;
            let affine = Affine::fit(&fit, 3)?;
            let (pm_l, pm_o) = (
                method.predict(later.inputs())?,
                method.predict(other.inputs())?,
            );
            let mut m_l = fit_of(later.targets(), p, |i| predictive_row(&pm_l, i))?;
            let mut m_o = fit_of(other.targets(), p, |i| predictive_row(&pm_o, i))?;
            let (pa_l, pa_o) = (affine.predict(&later), affine.predict(&other));
            let mut a_l = fit_of(later.targets(), p, |i| pa_l[i].clone())?;
            let mut a_o = fit_of(other.targets(), p, |i| pa_o[i].clone())?;
            let ratio: Vec<String> = a_l
                .rmse
                .iter()
                .zip(&m_l.rmse)
                .map(|(a, m)| format!("{:.2}", a / m))
                .collect();
            println!(
                "{dir} {env} {k} | {} | {:.2} {:.2} {:.2} | {:.2} {:.2} {:.2}",
                ratio.join(" "),
                m_l.coverage,
                m_o.coverage,
                need(&mut m_l.m2, &mut m_o.m2, q90),
                a_l.coverage,
                a_o.coverage,
                need(&mut a_l.m2, &mut a_o.m2, q90),
            );
        }
    }
    Ok(())
}
