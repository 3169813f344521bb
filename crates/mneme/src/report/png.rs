//! SVG to PNG with resvg and a bundled font, so no system font is needed.

use std::path::PathBuf;

use resvg::{tiny_skia, usvg};

use super::style::FONT_FAMILY;
use crate::{Error, Result};

/// DejaVu Sans (Bitstream Vera licence, see `assets/fonts/LICENSE_DEJAVU`).
static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Rasterises `svg` at `scale` device pixels per SVG unit on a white background.
///
/// Text is set in the bundled DejaVu Sans whatever font the SVG asks for, so the PNG looks the
/// same on every machine.
///
/// ```
/// let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20">
///   <text x="2" y="15" font-size="12">ok</text></svg>"#;
/// let png = mneme::report::svg_to_png(svg, 2.0)?;
/// assert_eq!(&png[1..4], b"PNG");
/// # Ok::<(), mneme::Error>(())
/// ```
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>> {
    let corrupt = |reason: String| Error::Corrupt {
        path: PathBuf::from("figure.svg"),
        reason,
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::config("scale", "must be positive and finite"));
    }
    let mut options = usvg::Options {
        font_family: FONT_FAMILY.to_string(),
        ..usvg::Options::default()
    };
    let fonts = options.fontdb_mut();
    fonts.load_font_data(DEJAVU_SANS.to_vec());
    fonts.set_sans_serif_family(FONT_FAMILY);
    fonts.set_serif_family(FONT_FAMILY);
    fonts.set_monospace_family(FONT_FAMILY);
    let tree = usvg::Tree::from_str(svg, &options)
        .map_err(|e| corrupt(format!("cannot parse the SVG: {e}")))?;
    let size = tree
        .size()
        .to_int_size()
        .scale_by(scale)
        .ok_or_else(|| corrupt("the scaled image has zero size".into()))?;
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height()).ok_or_else(|| {
        corrupt(format!(
            "cannot allocate {}x{} pixels",
            size.width(),
            size.height()
        ))
    })?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .map_err(|e| corrupt(format!("cannot encode the PNG: {e}")))
}
