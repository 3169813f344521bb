//! What the measurement examples (`merge_probe`, `gap_probe`, `ensemble_calibration`, and the
//! calibration probes) read from a run folder: its config, and its memory's episodes grouped by
//! true environment; and the statistics they share.

// Each example compiles this module on its own and uses a part of it.
#![allow(dead_code)]

use std::path::Path;

use anyhow::{Context, Result, bail};
use faer::Mat;
use faer::linalg::solvers::Solve;
use mneme::experiment::ExperimentConfig;
use mneme::memory::Memory;
use mneme::model::{Dataset, WorldModel};

/// One episode of a run's memory: its index, the block holding it and its transitions.
pub type Episode = (usize, usize, Dataset);

/// A case of [`RunEpisodes::merge_cases`]: its name, the environment A, the memory's
/// environments and the candidate episodes.
pub type MergeCase<'a> = (&'static str, String, Vec<String>, Vec<&'a Episode>);

/// A run folder's resolved config (`config.toml`), the environment of every episode of its
/// schedule (`summary.json`) and its memory.
pub fn run_folder(dir: &Path) -> Result<(ExperimentConfig, Vec<String>, Memory)> {
    let path = dir.join(mneme::experiment::CONFIG_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let config = ExperimentConfig::from_toml(&text, &path.display().to_string())?;
    let summary = mneme::report::read_summary(&dir.join(mneme::report::SUMMARY_FILE))?;
    let memory = Memory::load(&dir.join(mneme::experiment::MEMORY_DIR))?;
    Ok((config, summary.schedule, memory))
}

/// A run folder's config and memory episodes, with each episode's true environment.
pub struct RunEpisodes {
    /// The run's resolved config (`config.toml`).
    pub config: ExperimentConfig,
    /// The environment of every episode of the schedule, by episode index (`summary.json`).
    pub schedule: Vec<String>,
    /// Every episode the memory holds, in episode order.
    pub episodes: Vec<Episode>,
}

impl RunEpisodes {
    /// Reads `dir`'s config, summary and memory.
    pub fn load(dir: &Path) -> Result<Self> {
        let (config, schedule, memory) = run_folder(dir)?;
        Ok(Self {
            config,
            schedule,
            episodes: memory.episodes()?,
        })
    }

    /// The true environment of episode `e`.
    pub fn env_of(&self, e: usize) -> &str {
        &self.schedule[e]
    }

    /// The environments of the memory's episodes, in order of first appearance.
    pub fn envs(&self) -> Vec<String> {
        let mut envs: Vec<String> = Vec::new();
        for (e, _, _) in &self.episodes {
            if !envs.iter().any(|v| v == self.env_of(*e)) {
                envs.push(self.env_of(*e).to_string());
            }
        }
        envs
    }

    /// The episodes of environment `env`, in episode order.
    pub fn of_env(&self, env: &str) -> Vec<&Episode> {
        self.episodes
            .iter()
            .filter(|(e, _, _)| self.env_of(*e) == env)
            .collect()
    }

    /// The rows of `env`'s first `n` episodes, one data set.
    pub fn first_rows(&self, env: &str, n: usize) -> Result<Dataset> {
        let parts: Vec<&Dataset> = self.of_env(env).iter().take(n).map(|e| &e.2).collect();
        Dataset::concat(&parts)?.context("no episodes")
    }

    /// The candidates a block of `env`'s first `k` episodes is probed with: up to `later` of
    /// its later episodes, then the first `others` of every other environment.
    pub fn candidates(&self, env: &str, k: usize, later: usize, others: usize) -> Vec<&Episode> {
        let mut out: Vec<&Episode> = self.of_env(env).into_iter().skip(k).take(later).collect();
        for other in self.envs().iter().filter(|o| *o != env) {
            out.extend(self.of_env(other).into_iter().take(others));
        }
        out
    }

    /// The two cases of the merge probes for each environment A with more than `k.max(others)`
    /// episodes: `known` (A's 3 episodes after its first `k`, against a memory of every such
    /// environment, A's first) and `new` (A's first 2, against a memory of the others): per
    /// case its name, A, the memory's environments and the candidates.
    pub fn merge_cases(&self, k: usize, others: usize) -> Vec<MergeCase<'_>> {
        let enough: Vec<String> = self
            .envs()
            .into_iter()
            .filter(|e| self.of_env(e).len() > k.max(others))
            .collect();
        let mut out = Vec::new();
        for a in &enough {
            let rest: Vec<String> = enough.iter().filter(|e| *e != a).cloned().collect();
            let mut known = vec![a.clone()];
            known.extend(rest.iter().cloned());
            let mine = self.of_env(a);
            out.push((
                "known",
                a.clone(),
                known,
                mine.iter().skip(k).take(3).copied().collect(),
            ));
            out.push(("new", a.clone(), rest, mine.into_iter().take(2).collect()));
        }
        out
    }

    /// `env`'s first `k` episodes as one block: their rows and the model the memory fits on
    /// them; `None` when the environment has no episode after them.
    pub fn block(&self, env: &str, k: usize) -> Result<Option<(Dataset, WorldModel)>> {
        let mine = self.of_env(env);
        if mine.len() < k + 1 {
            return Ok(None);
        }
        let parts: Vec<&Dataset> = mine[..k].iter().map(|e| &e.2).collect();
        let data = Dataset::concat(&parts)?.context("empty block")?;
        let lengths: Vec<usize> = parts.iter().map(|d| d.rows()).collect();
        let (model, _, _) = WorldModel::fit_calibrated(&self.config.memory.model, &data, &lengths)?;
        Ok(Some((data, model)))
    }
}

/// A calibration study of one environment: its first episodes (a block), its later ones, and
/// every other environment's.
pub struct Study {
    /// The rows of the environment's first `k` episodes.
    pub fit: Dataset,
    /// Their episodes' lengths in rows, in order.
    pub lengths: Vec<usize>,
    /// The rows of its later episodes.
    pub later: Dataset,
    /// The rows of every other environment's episodes.
    pub other: Dataset,
}

impl RunEpisodes {
    /// `env`'s study with a block of its first `k` episodes; `None` when it has no later
    /// episode or there is no other environment.
    pub fn study(&self, env: &str, k: usize) -> Result<Option<Study>> {
        let mine = self.of_env(env);
        if mine.len() < k + 1 {
            return Ok(None);
        }
        let parts: Vec<&Dataset> = mine[..k].iter().map(|e| &e.2).collect();
        let later: Vec<&Dataset> = mine[k..].iter().map(|e| &e.2).collect();
        let other: Vec<&Dataset> = self
            .episodes
            .iter()
            .filter(|(e, _, _)| self.env_of(*e) != env)
            .map(|e| &e.2)
            .collect();
        let (Some(fit), Some(later), Some(other)) = (
            Dataset::concat(&parts)?,
            Dataset::concat(&later)?,
            Dataset::concat(&other)?,
        ) else {
            return Ok(None);
        };
        Ok(Some(Study {
            lengths: parts.iter().map(|d| d.rows()).collect(),
            fit,
            later,
            other,
        }))
    }
}

/// One network trained on every block's rows, each row's input extended by its block's one-hot
/// code (as `memory.shared_features` trains it), and per block that network with its code held
/// fixed and a Bayesian last layer fitted on its rows.
pub fn shared_blocks(
    cfg: &mneme::model::ModelConfig,
    blocks: &[Dataset],
) -> Result<Vec<WorldModel>> {
    let n = blocks.len();
    let coded: Vec<Dataset> = blocks
        .iter()
        .enumerate()
        .map(|(j, r)| r.with_one_hot(j, n))
        .collect::<mneme::Result<_>>()?;
    let all = Dataset::concat(&coded.iter().collect::<Vec<_>>())?.context("no rows")?;
    let (net, _) = WorldModel::fit(cfg, &all)?;
    let dim = net.input_dim() - n;
    blocks
        .iter()
        .enumerate()
        .map(|(j, r)| {
            let code: Vec<(usize, f64)> = (0..n)
                .map(|i| (dim + i, f64::from(u8::from(i == j))))
                .collect();
            let own = net.network().with_inputs_fixed(&code)?;
            Ok(WorldModel::from_network(own, r, &cfg.blr)?)
        })
        .collect()
}

/// Mean per-row log-density of `d` under `m` (Gaussian rows).
pub fn mean_ll(m: &WorldModel, d: &Dataset) -> Result<f64> {
    let v = m.row_log_likelihoods(d.inputs(), d.targets(), None)?;
    Ok(v.iter().sum::<f64>() / v.len() as f64)
}

/// Per output, the mean square of `held`'s residuals from `m`'s predictive mean.
pub fn mse(m: &WorldModel, held: &Dataset) -> Result<Vec<f64>> {
    let pred = m.predict(held.inputs())?;
    let p = held.output_dim();
    let mut sq = vec![0.0; p];
    for (i, y) in held.targets().iter().enumerate() {
        sq[i % p] += (y - pred.mean[i]).powi(2);
    }
    Ok(sq.iter().map(|s| s / held.rows() as f64).collect())
}

/// An episode's two halves (`mneme::memory::halves`) and a model fitted on each with `cfg`:
/// the held-out merge test's reference.
pub struct Halves {
    /// The first and the second half.
    pub data: [Dataset; 2],
    /// The model of each half, in the same order.
    pub models: [WorldModel; 2],
}

impl Halves {
    /// Cuts `episode` in two and fits a model on each half.
    pub fn fit(cfg: &mneme::model::ModelConfig, episode: &Dataset) -> Result<Self> {
        let [first, second] = mneme::memory::halves(episode)?;
        let (m_first, _) = WorldModel::fit(cfg, &first)?;
        let (m_second, _) = WorldModel::fit(cfg, &second)?;
        Ok(Self {
            data: [first, second],
            models: [m_first, m_second],
        })
    }
}

/// The squared Mahalanobis distance of `r` under the covariance `cov` (p x p); an error when
/// `cov` is not positive definite.
pub fn mahalanobis2(cov: &Mat<f64>, r: &[f64]) -> Result<f64> {
    let llt = cov
        .llt(faer::Side::Lower)
        .map_err(|e| anyhow::anyhow!("covariance not positive definite: {e:?}"))?;
    let s = llt.solve(Mat::from_fn(r.len(), 1, |j, _| r[j]));
    Ok((0..r.len()).map(|j| r[j] * s[(j, 0)]).sum())
}

/// How a Gaussian predictive fits rows: the joint 90% ellipsoid's coverage, each output's root
/// mean square error, and every row's squared Mahalanobis distance.
pub struct Fit {
    /// Share of rows inside the joint 90% ellipsoid.
    pub coverage: f64,
    /// Per output, the root mean square of the residuals.
    pub rmse: Vec<f64>,
    /// Per row, r^T C^-1 r.
    pub m2: Vec<f64>,
}

/// The [`Fit`] of `targets` (n x p) to the predictive whose row i is `row(i)` = (mean, p x p
/// covariance).
pub fn fit_of(
    targets: &[f64],
    p: usize,
    row: impl Fn(usize) -> (Vec<f64>, Mat<f64>),
) -> Result<Fit> {
    let n = targets.len() / p;
    let q90 = statrs::distribution::ContinuousCDF::inverse_cdf(
        &statrs::distribution::ChiSquared::new(p as f64)?,
        0.9,
    );
    let (mut inside, mut sq, mut m2) = (0usize, vec![0.0; p], Vec::with_capacity(n));
    for i in 0..n {
        let (mean, cov) = row(i);
        let r: Vec<f64> = (0..p).map(|j| targets[i * p + j] - mean[j]).collect();
        let d = mahalanobis2(&cov, &r)?;
        inside += usize::from(d <= q90);
        m2.push(d);
        for j in 0..p {
            sq[j] += r[j] * r[j];
        }
    }
    Ok(Fit {
        coverage: inside as f64 / n as f64,
        rmse: sq.iter().map(|s| (s / n as f64).sqrt()).collect(),
        m2,
    })
}

/// Row `i` of a world model's predictions: its mean and its total (aleatoric plus epistemic)
/// covariance, as [`fit_of`] takes them.
pub fn predictive_row(pred: &mneme::model::WorldPredictions, i: usize) -> (Vec<f64>, Mat<f64>) {
    let p = pred.output_dim;
    let cov = Mat::from_fn(p, p, |a, b| {
        let t = i * p * p + a * p + b;
        pred.aleatoric[t] + pred.epistemic[t]
    });
    (pred.mean[i * p..(i + 1) * p].to_vec(), cov)
}

/// How `model`'s predictive (mean and total covariance) fits `data`'s targets.
pub fn model_fit(model: &WorldModel, data: &Dataset) -> Result<Fit> {
    let pred = model.predict(data.inputs())?;
    fit_of(data.targets(), data.output_dim(), |i| {
        predictive_row(&pred, i)
    })
}

/// The `q`-quantile of `v` (sorted in place; the nearest rank); `v` must not be empty.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * q) as usize).min(v.len() - 1)]
}

/// The episodes of the other environments' blocks in the merge probes: `OTHERS` from the
/// environment, else `k`.
pub fn others(k: usize) -> Result<usize> {
    match std::env::var("OTHERS") {
        Ok(v) => v.parse().context("OTHERS must be a count of episodes"),
        Err(_) => Ok(k),
    }
}

/// A probe's arguments `K RUN_DIR...`: the block size and the run folders, each loaded.
pub fn probe_args(name: &str) -> Result<(usize, Vec<(String, RunEpisodes)>)> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(k) = args.first().and_then(|a| a.parse::<usize>().ok()) else {
        bail!("usage: {name} K RUN_DIR...");
    };
    let runs = args[1..]
        .iter()
        .map(|dir| Ok((dir.clone(), RunEpisodes::load(Path::new(dir))?)))
        .collect::<Result<_>>()?;
    Ok((k, runs))
}

/// A Gaussian-process factor's columns in `gp_probe`'s lines, space-separated: the rows of
/// both data sets, per candidate row the factor, each output's (comma-separated) and the log
/// odds against "some outputs two" (`Alternative::SomeOutputs`).
pub fn factor_columns(same: &mneme::memory::SameFunction) -> String {
    let n = same.rows[1] as f64;
    let per_output: Vec<String> = same
        .per_output
        .iter()
        .map(|b| format!("{:.3}", b / n))
        .collect();
    let some = same.log_odds(mneme::memory::Alternative::SomeOutputs);
    format!(
        "{} {} {:.3} {} {:.3}",
        same.rows[0],
        same.rows[1],
        same.log_bf / n,
        per_output.join(","),
        some / n
    )
}
