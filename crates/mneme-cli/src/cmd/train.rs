//! `mneme train`: fit the world model (probabilistic network + Bayesian last layer) to a user's
//! transitions CSV.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use mneme::io::{Header, atomic_write, read_numeric_csv};
use mneme::model::{Calibration, CrossFit, Dataset, ModelConfig, WorldModel, train};

/// `mneme train --data transitions.csv --out model_dir [--config model.toml]`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// CSV with a header `x1..xD,y1..yp` (any column order), one transition per row, and
    /// optionally an `episode` column (a change of value starts an episode; calibration holds out
    /// alternate episodes, or the halves of the data without it).
    #[arg(long)]
    pub data: PathBuf,
    /// Directory to write the model into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// TOML with `[network]`, `[train]` and `[blr]` tables (defaults otherwise).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Overrides `train.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// The CSV columns of one transitions file: inputs 1..=D and targets 1..=p in order, and the
/// optional episode column.
struct Columns {
    x: Vec<usize>,
    y: Vec<usize>,
    episode: Option<usize>,
}

/// Name of the optional column that marks episodes (any number per episode; a change of value
/// starts a new episode).
pub const EPISODE_COLUMN: &str = "episode";

/// Parses `x<k>`/`y<k>` column names and the optional `episode` column.
fn split_columns(header: &[String], path: &Path) -> anyhow::Result<Columns> {
    let mut xs: Vec<(usize, usize)> = Vec::new();
    let mut ys: Vec<(usize, usize)> = Vec::new();
    let mut episode = None;
    for (col, name) in header.iter().enumerate() {
        if name == EPISODE_COLUMN {
            if episode.replace(col).is_some() {
                bail!(
                    "{}: the `{EPISODE_COLUMN}` column appears twice",
                    path.display()
                );
            }
            continue;
        }
        let (kind, rest) = name.split_at(name.chars().next().map_or(0, char::len_utf8));
        let index: Option<usize> = rest.parse().ok().filter(|k| *k >= 1);
        match (kind, index) {
            ("x", Some(k)) => xs.push((k, col)),
            ("y", Some(k)) => ys.push((k, col)),
            _ => bail!(
                "{}: header column {} is `{name}`; expected names x1..xD, y1..yp and optionally `{EPISODE_COLUMN}`",
                path.display(),
                col + 1
            ),
        }
    }
    let ordered = |mut v: Vec<(usize, usize)>, prefix: &str| -> anyhow::Result<Vec<usize>> {
        v.sort();
        if v.is_empty() {
            bail!("{}: no `{prefix}` columns in the header", path.display());
        }
        for (want, (k, _)) in (1..).zip(&v) {
            if *k != want {
                bail!(
                    "{}: `{prefix}` columns must be {prefix}1..{prefix}{} without gaps or duplicates (found {prefix}{k} where {prefix}{want} was expected)",
                    path.display(),
                    v.len()
                );
            }
        }
        Ok(v.into_iter().map(|(_, c)| c).collect())
    };
    Ok(Columns {
        x: ordered(xs, "x")?,
        y: ordered(ys, "y")?,
        episode,
    })
}

/// Reads a transitions CSV (`x1..xD,y1..yp`, optionally `episode`; header required) into a data
/// set and its episodes' lengths in rows (one episode of all rows without the column).
pub fn load_transitions(path: &Path) -> anyhow::Result<(Dataset, Vec<usize>)> {
    let table = read_numeric_csv(path, Header::Required)?;
    let header = table.header.unwrap_or_default();
    let cols = split_columns(&header, path)?;
    let mut inputs = Vec::with_capacity(table.rows.len() * cols.x.len());
    let mut targets = Vec::with_capacity(table.rows.len() * cols.y.len());
    let mut episodes: Vec<usize> = Vec::new();
    let mut last = None;
    for row in &table.rows {
        inputs.extend(cols.x.iter().map(|c| row[*c]));
        targets.extend(cols.y.iter().map(|c| row[*c]));
        let id = cols.episode.map(|c| row[c]);
        match episodes.last_mut() {
            Some(n) if id == last => *n += 1,
            _ => episodes.push(1),
        }
        last = id;
    }
    let data = Dataset::new(inputs, targets, cols.x.len(), cols.y.len())
        .with_context(|| format!("reading {}", path.display()))?;
    Ok((data, episodes))
}

/// Runs `mneme train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            ModelConfig::from_toml(&text, &p.display().to_string())?
        }
        None => ModelConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.train.seed = seed;
    }
    config.validate()?;
    let (data, episodes) = load_transitions(&args.data)?;
    let bar = ProgressBar::new(config.train.max_epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} epoch {pos}/{len} [{elapsed}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let (net, report) = train(&data, &config, |s| {
        bar.inc(1);
        if let Some(h) = s.holdout_nll {
            bar.set_message(format!("hold-out NLL {h:.4} (z-scored)"));
        }
    })?;
    bar.finish_and_clear();
    // The same steps as `WorldModel::fit`, with the training loop reporting progress.
    let mut model = WorldModel::from_network(net, &data, &config.blr)?;
    if config.calibration != Calibration::None {
        let cross = CrossFit::new(&config, &data, &episodes)
            .with_context(|| format!("calibrating on {}", args.data.display()))?;
        model.set_calibration_scale(cross.scale(config.calibration, data.output_dim())?)?;
        outln!(
            "calibration {:?} over {} episode(s): kappa = {:.4} from {} held-out rows",
            config.calibration,
            episodes.len(),
            model.calibration_scale(),
            cross.scores.len()
        )?;
    }
    model.save(&args.out)?;
    let toml = toml::to_string(&config).context("serialising the resolved config")?;
    atomic_write(&args.out.join("config.toml"), toml.as_bytes())?;
    let report_json =
        serde_json::to_vec_pretty(&report).context("serialising the training report")?;
    atomic_write(&args.out.join("train_report.json"), &report_json)?;
    let post = model.posterior();
    outln!(
        "trained on {} rows ({} held out): {} inputs, {} outputs; {} epochs, kept epoch {}{}; Bayesian last layer: d = {}, alpha = {:.3e}, log evidence {:.2}; wrote {}",
        report.train_rows,
        report.holdout_rows,
        data.input_dim(),
        data.output_dim(),
        report.epochs,
        report.best_epoch,
        report
            .best_holdout_nll
            .map(|h| format!(", hold-out NLL {h:.4} (z-scored)"))
            .unwrap_or_default(),
        post.feature_dim(),
        post.alpha(),
        post.log_evidence(),
        args.out.display()
    )?;
    Ok(())
}
