//! `mneme report RUN_DIR`: re-render the figure and the HTML page of a run folder.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

/// Arguments of `mneme report`.
#[derive(Args)]
pub struct ReportArgs {
    /// The run folder (holding summary.json and steps.csv).
    run_dir: PathBuf,
}

/// Loads the run folder and rewrites figure.svg, figure.png and report.html in it.
pub fn run(args: ReportArgs) -> Result<()> {
    let files = mneme::report::render_run(&args.run_dir)
        .with_context(|| format!("cannot render the run folder {}", args.run_dir.display()))?;
    for path in [&files.figure_svg, &files.figure_png, &files.report_html] {
        outln!("wrote {}", path.display())?;
    }
    Ok(())
}
