//! `mneme table DIR...`: the memory's figures of many run folders as one Markdown table row
//! (or JSON): blocks, redundant blocks, merges across environments, false inserts, purity,
//! success, success after two visits, switch detection (see `mneme::report::TableRow`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use mneme::report::{RunFigures, SUMMARY_FILE, TableRow, read_summary};

/// Arguments of `mneme table`.
#[derive(Args)]
pub struct TableArgs {
    /// Run folders (holding summary.json), or folders whose subfolders are run folders (a
    /// sweep's output); each run counts once.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// The row's label (default: `runs`).
    #[arg(long, default_value = "runs")]
    label: String,
    /// Print the row and every run's figures as JSON instead of Markdown.
    #[arg(long)]
    json: bool,
    /// Print the Markdown row without the header.
    #[arg(long)]
    no_header: bool,
}

/// The run folders `dir` names: itself when it holds a summary, else its subfolders that do
/// (sorted by name). An error when there are none.
fn run_folders(dir: &Path) -> Result<Vec<PathBuf>> {
    if dir.join(SUMMARY_FILE).is_file() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {} (not a run folder)", dir.display()))?;
    let mut runs = Vec::new();
    for entry in entries {
        let path = entry
            .with_context(|| format!("cannot list {}", dir.display()))?
            .path();
        if path.join(SUMMARY_FILE).is_file() {
            runs.push(path);
        }
    }
    if runs.is_empty() {
        bail!(
            "{} holds no {SUMMARY_FILE} and no run folder (a subfolder with one)",
            dir.display()
        );
    }
    runs.sort();
    Ok(runs)
}

/// Gathers the runs and prints the row.
pub fn run(args: TableArgs) -> Result<()> {
    let mut figures = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for dir in &args.dirs {
        for run in run_folders(dir)? {
            if !seen.insert(run.canonicalize().unwrap_or_else(|_| run.clone())) {
                continue;
            }
            let path = run.join(SUMMARY_FILE);
            let summary = read_summary(&path)
                .with_context(|| format!("cannot read the run summary {}", path.display()))?;
            figures.push(RunFigures::of(run.display().to_string(), &summary));
        }
    }
    let row = TableRow::new(args.label, figures);
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&row)?)?;
    } else {
        if !args.no_header {
            outln!("{}", TableRow::markdown_header())?;
        }
        outln!("{}", row.markdown())?;
    }
    Ok(())
}
