//! Shared drawing vocabulary: text escaping, number formatting and the two palettes.

use super::record::Summary;

/// The font every figure names; the PNG renderer has it bundled.
pub const FONT_FAMILY: &str = "DejaVu Sans";

/// Colours of memory blocks by block id (Okabe–Ito, colour-blind safe), cycled past 7.
pub const BLOCK_PALETTE: [&str; 7] = [
    "#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#000000",
];

/// Colours of true environments, by order of first appearance in the run (a second palette,
/// disjoint from the blocks' so a block is never mistaken for an environment).
pub const ENV_PALETTE: [&str; 6] = [
    "#6A3D9A", "#B15928", "#E31A1C", "#808000", "#FB9A99", "#7F7F7F",
];

/// Colour of block `id`.
pub fn block_colour(id: usize) -> &'static str {
    BLOCK_PALETTE[id % BLOCK_PALETTE.len()]
}

/// Environment names in order of first appearance (schedule, then episodes), each with its
/// colour.
#[derive(Clone, Debug)]
pub struct EnvColours {
    names: Vec<String>,
}

impl EnvColours {
    /// Collects the environments of `summary`.
    pub fn new(summary: &Summary) -> Self {
        let mut names: Vec<String> = Vec::new();
        let all = summary
            .schedule
            .iter()
            .chain(summary.episodes.iter().map(|e| &e.env));
        for name in all {
            if !names.contains(name) {
                names.push(name.clone());
            }
        }
        Self { names }
    }

    /// The environment names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Colour of environment `name` (grey for a name not in the run).
    pub fn colour(&self, name: &str) -> &'static str {
        match self.names.iter().position(|n| n == name) {
            Some(i) => ENV_PALETTE[i % ENV_PALETTE.len()],
            None => "#BBBBBB",
        }
    }
}

/// Escapes text for XML/HTML element content and quoted attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A coordinate with two decimals (pixels), keeping the SVG small.
pub fn px(v: f64) -> String {
    if v.is_finite() {
        let s = format!("{v:.2}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.into() }
    } else {
        "0".into()
    }
}

/// A p-value or other probability: three decimals, scientific below 0.001, `n/a` for none.
pub fn prob(v: Option<f64>) -> String {
    match v {
        None => "n/a".into(),
        Some(v) if !v.is_finite() => format!("{v}"),
        Some(v) if v == 0.0 || v >= 1e-3 => format!("{v:.3}"),
        Some(v) => format!("{v:.2e}"),
    }
}

/// A general number with `digits` decimals, switching to scientific when large or tiny.
pub fn num(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        format!("{v}")
    } else if v != 0.0 && (v.abs() >= 1e6 || v.abs() < 1e-3) {
        format!("{v:.2e}")
    } else {
        format!("{v:.digits$}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escape_covers_markup_characters() {
        assert_eq!(
            escape(r#"<a href="x">&'</a>"#),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;"
        );
    }

    #[test]
    fn numbers_are_compact() {
        assert_eq!(px(1.0), "1");
        assert_eq!(px(-0.001), "0");
        assert_eq!(px(2.345), "2.35");
        assert_eq!(prob(Some(0.5)), "0.500");
        assert_eq!(prob(Some(1.5e-7)), "1.50e-7");
        assert_eq!(prob(None), "n/a");
        assert_eq!(num(-12345.678, 1), "-12345.7");
        assert_eq!(num(2.5e7, 1), "2.50e7");
    }
}
