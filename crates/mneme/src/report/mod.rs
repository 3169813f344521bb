//! The run record and what is made from it: the paper's Fig. 1 (SVG and PNG) and a
//! self-contained HTML report.
//!
//! A run folder holds `summary.json` ([`Summary`]), `steps.csv` ([`StepRecord`] rows) and
//! `timing.json` ([`RunTiming`]); the experiment runner writes them with [`save_run`], and
//! `render_run` turns a folder into
//! `figure.svg`, `figure.png` and `report.html` (what `mneme report RUN_DIR` does). The
//! rendering (and its dependency, resvg) is the cargo feature `report`, on by default; without
//! it the run record is still written and read.
//!
//! ```no_run
//! # #[cfg(feature = "report")] {
//! // Re-render a run folder written by `mneme run` (or by `save_run`).
//! let files = mneme::report::render_run(std::path::Path::new("runs/my-run"))?;
//! println!("{}", files.report_html.display());
//! # }
//! # Ok::<(), mneme::Error>(())
//! ```

mod calibration;
#[cfg(feature = "report")]
mod charts;
mod comparison;
#[cfg(feature = "report")]
mod figure;
#[cfg(feature = "report")]
mod html;
#[cfg(feature = "report")]
mod png;
mod record;
#[cfg(feature = "report")]
mod render;
#[cfg(any(test, feature = "bench"))]
mod sample;
mod steps;
#[cfg(feature = "report")]
mod style;
mod table;

pub use calibration::{CALIBRATION_FILE, CalibrationStudy, EnvCalibration, MethodEvaluation};
pub use comparison::{AgentFigures, COMPARISON_JSON, Comparison, Quantiles};
#[cfg(feature = "report")]
pub use figure::{ALL_EPISODES_UP_TO, MAX_PANELS, figure_svg, panel_title, select_episodes};
#[cfg(feature = "report")]
pub use html::report_html;
#[cfg(feature = "report")]
pub use png::svg_to_png;
pub use record::{
    BlockEnv, ChiSquareTest, EpisodeKind, EpisodeSummary, EpisodeTiming, MemoryAction,
    MemoryDecision, MemorySummary, Metrics, RunData, RunTiming, STEPS_FILE, SUMMARY_FILE, Summary,
    SwitchDetection, SwitchEpisode, TIMING_FILE, load_run, read_summary, resident_mib, resolve,
    save_run, write_summary,
};
#[cfg(feature = "report")]
pub use render::{
    FIGURE_PNG, FIGURE_SVG, PNG_SCALE, REPORT_HTML, RenderedFiles, render, render_run,
};
#[cfg(any(test, feature = "bench"))]
pub use sample::sample_run;
pub use steps::{
    StepRecord, StepsCsv, block_columns, format_steps_csv, parse_steps_csv, read_steps_csv,
    steps_header, write_steps_csv,
};
#[cfg(feature = "report")]
pub use style::{BLOCK_PALETTE, ENV_PALETTE, block_colour};
pub use table::{Count, PURE, RunFigures, Spread, TableRow};
