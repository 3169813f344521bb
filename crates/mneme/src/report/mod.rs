//! The run record and what is made from it: the paper's Fig. 1 (SVG and PNG) and a
//! self-contained HTML report.
//!
//! A run folder holds `summary.json` ([`Summary`]), `steps.csv` ([`StepRecord`] rows) and
//! `timing.json` ([`RunTiming`]); the experiment runner writes them with [`save_run`], and
//! [`render_run`] turns a folder into
//! `figure.svg`, `figure.png` and `report.html` (what `mneme report RUN_DIR` does).
//!
//! ```
//! use mneme::report::{render_run, sample_run, save_run};
//!
//! let dir = tempfile::tempdir().map_err(|e| mneme::Error::io("tempdir", e))?;
//! save_run(dir.path(), &sample_run())?;
//! let files = render_run(dir.path())?;
//! assert!(files.report_html.exists() && files.figure_png.exists());
//! # Ok::<(), mneme::Error>(())
//! ```

mod calibration;
mod charts;
mod figure;
mod html;
mod png;
mod record;
mod sample;
mod steps;
mod style;

use std::path::{Path, PathBuf};

pub use calibration::{CALIBRATION_FILE, CalibrationStudy, EnvCalibration, MethodEvaluation};
pub use figure::{ALL_EPISODES_UP_TO, MAX_PANELS, figure_svg, panel_title, select_episodes};
pub use html::report_html;
pub use png::svg_to_png;
pub use record::{
    BlockEnv, ChiSquareTest, EpisodeKind, EpisodeSummary, MemoryAction, MemoryDecision,
    MemorySummary, Metrics, RunData, RunTiming, STEPS_FILE, SUMMARY_FILE, Summary, SwitchDetection,
    SwitchEpisode, TIMING_FILE, load_run, read_summary, save_run, write_summary,
};
pub use sample::sample_run;
pub use steps::{
    StepRecord, block_columns, format_steps_csv, parse_steps_csv, read_steps_csv, steps_header,
    write_steps_csv,
};
pub use style::{BLOCK_PALETTE, ENV_PALETTE, block_colour};

use crate::Result;
use crate::io::atomic_write;

/// File name of the figure as SVG.
pub const FIGURE_SVG: &str = "figure.svg";
/// File name of the figure as PNG.
pub const FIGURE_PNG: &str = "figure.png";
/// File name of the HTML report.
pub const REPORT_HTML: &str = "report.html";

/// Device pixels per SVG unit in `figure.png`.
pub const PNG_SCALE: f32 = 2.0;

/// The files a render wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RenderedFiles {
    /// `figure.svg`.
    pub figure_svg: PathBuf,
    /// `figure.png`.
    pub figure_png: PathBuf,
    /// `report.html`.
    pub report_html: PathBuf,
}

/// Loads the run folder `dir` and (re)writes its figure and report (see [`render`]).
pub fn render_run(dir: &Path) -> Result<RenderedFiles> {
    let run = load_run(dir)?;
    render(&run, dir)
}

/// Writes `figure.svg`, `figure.png` and `report.html` for `run` into `dir`, each atomically;
/// everything is rendered before the first file is written.
pub fn render(run: &RunData, dir: &Path) -> Result<RenderedFiles> {
    let svg = figure_svg(run);
    let png = svg_to_png(&svg, PNG_SCALE)?;
    let html = report_html(run, &svg);
    let files = RenderedFiles {
        figure_svg: dir.join(FIGURE_SVG),
        figure_png: dir.join(FIGURE_PNG),
        report_html: dir.join(REPORT_HTML),
    };
    atomic_write(&files.figure_svg, svg.as_bytes())?;
    atomic_write(&files.figure_png, &png)?;
    atomic_write(&files.report_html, html.as_bytes())?;
    Ok(files)
}
