//! Rendering a run: the figure (SVG and PNG) and the HTML report, written atomically.

use std::path::{Path, PathBuf};

use super::figure::figure_svg;
use super::html::report_html;
use super::png::svg_to_png;
use super::record::{RunData, load_run};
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
