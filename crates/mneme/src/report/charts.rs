//! The page's smaller charts: the episode timeline and the log-likelihood traces (inline SVG for
//! the HTML page, hence no XML namespace).

use std::fmt::Write as _;

use super::record::{EpisodeKind, EpisodeSummary, RunData};
use super::steps::StepRecord;
use super::style::{EnvColours, FONT_FAMILY, block_colour, escape, px};

const LABEL_W: f64 = 120.0;
const STRIP_W: f64 = 900.0;
const ROW_H: f64 = 26.0;
const STRIP_H: f64 = 9.0;

/// Runs of equal values: `(start, end_inclusive, value)`.
fn value_runs<T: PartialEq + Copy>(values: &[T]) -> Vec<(usize, usize, T)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < values.len() {
        let mut j = i;
        while j + 1 < values.len() && values[j + 1] == values[i] {
            j += 1;
        }
        out.push((i, j, values[i]));
        i = j + 1;
    }
    out
}

/// Two strips per episode: the true environment and the selected block at every step.
pub fn timeline_svg(run: &RunData, envs: &EnvColours) -> String {
    let episodes = &run.summary.episodes;
    let per_episode: Vec<Vec<&StepRecord>> = episodes
        .iter()
        .map(|e| run.episode_steps(e.index).collect())
        .collect();
    let max_steps = per_episode.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let unit = STRIP_W / max_steps as f64;
    let top = 34.0;
    let width = LABEL_W + STRIP_W + 20.0;
    let height = top + episodes.len() as f64 * ROW_H + 28.0;
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg class="timeline" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="{FONT_FAMILY}, sans-serif" font-size="11">"#,
        w = px(width),
        h = px(height)
    );
    // Legend.
    let mut x = 0.0;
    for name in envs.names() {
        let _ = write!(
            s,
            r##"<rect x="{}" y="8" width="12" height="10" fill="{}"/><text x="{}" y="17" fill="#333">env {}</text>"##,
            px(x),
            envs.colour(name),
            px(x + 16.0),
            escape(name)
        );
        x += 70.0;
    }
    x += 20.0;
    for b in 0..run.num_blocks() {
        let _ = write!(
            s,
            r##"<rect x="{}" y="8" width="12" height="10" fill="{}"/><text x="{}" y="17" fill="#333">block {b}</text>"##,
            px(x),
            block_colour(b),
            px(x + 16.0)
        );
        x += 70.0;
    }
    for (row, (e, steps)) in episodes.iter().zip(&per_episode).enumerate() {
        let y = top + row as f64 * ROW_H;
        let _ = write!(
            s,
            r##"<g class="timeline-row" data-episode="{}"><text x="0" y="{}" fill="#333">ep {} · {}</text>"##,
            e.index,
            px(y + 13.0),
            e.index,
            escape(&e.env)
        );
        let env_of: Vec<&str> = steps.iter().map(|st| st.env.as_str()).collect();
        for (a, b, name) in value_runs(&env_of) {
            let _ = write!(
                s,
                r#"<rect x="{}" y="{}" width="{}" height="{STRIP_H}" fill="{}"><title>steps {a}–{b}: env {}</title></rect>"#,
                px(LABEL_W + a as f64 * unit),
                px(y + 2.0),
                px((b - a + 1) as f64 * unit),
                envs.colour(name),
                escape(name)
            );
        }
        let block_of: Vec<usize> = steps.iter().map(|st| st.block).collect();
        for (a, b, block) in value_runs(&block_of) {
            let _ = write!(
                s,
                r#"<rect x="{}" y="{}" width="{}" height="{STRIP_H}" fill="{}"><title>steps {a}–{b}: block {block}</title></rect>"#,
                px(LABEL_W + a as f64 * unit),
                px(y + 3.0 + STRIP_H),
                px((b - a + 1) as f64 * unit),
                block_colour(block)
            );
        }
        if let (EpisodeKind::Mpc, true, Some(time)) = (e.kind, e.success, e.time_to_target_s) {
            let dt = run.summary.dt_s;
            if dt > 0.0 && time.is_finite() {
                let t = (time / dt).round().max(0.0);
                let xt = LABEL_W + (t + 0.5) * unit;
                let _ = write!(
                    s,
                    r##"<path d="M{x} {}V{}" stroke="#000" stroke-width="2"><title>target reached after {time:.2} s (step {t})</title></path>"##,
                    px(y),
                    px(y + 4.0 + 2.0 * STRIP_H),
                    x = px(xt)
                );
            }
        }
        s.push_str("</g>");
    }
    let axis_y = top + episodes.len() as f64 * ROW_H + 14.0;
    let _ = write!(
        s,
        r##"<text x="{}" y="{}" fill="#555">step 0</text><text x="{}" y="{}" text-anchor="end" fill="#555">step {}</text>"##,
        px(LABEL_W),
        px(axis_y),
        px(LABEL_W + STRIP_W),
        px(axis_y),
        max_steps - 1
    );
    s.push_str("</svg>");
    s
}

fn symlog(y: f64) -> f64 {
    y.signum() * (1.0 + y.abs()).log10()
}

fn symlog_inv(v: f64) -> f64 {
    v.signum() * (10f64.powf(v.abs()) - 1.0)
}

const CHART_W: f64 = 280.0;
const CHART_H: f64 = 170.0;

/// A chart of every block's window log-likelihood over an episode's steps, or `None` when the
/// episode has no finite log-likelihood (exploration).
pub fn likelihood_chart(
    e: &EpisodeSummary,
    steps: &[&StepRecord],
    envs: &EnvColours,
) -> Option<String> {
    let k = steps
        .iter()
        .map(|s| s.log_likelihoods.len())
        .max()
        .unwrap_or(0);
    let values: Vec<f64> = steps
        .iter()
        .flat_map(|s| s.log_likelihoods.iter().flatten().copied())
        .filter(|v| v.is_finite())
        .map(symlog)
        .collect();
    if values.is_empty() {
        return None;
    }
    let mut lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let mut hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if hi - lo < 1e-9 {
        lo -= 0.5;
        hi += 0.5;
    }
    let (left, right, top, bottom) = (52.0, 8.0, 22.0, 30.0);
    let plot_w = CHART_W - left - right;
    let plot_h = CHART_H - top - bottom;
    let n = steps.len().max(2);
    let x_of = |t: usize| left + plot_w * t as f64 / (n - 1) as f64;
    let y_of = |v: f64| top + plot_h * (hi - v) / (hi - lo);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg class="ll-chart" data-episode="{}" width="{CHART_W}" height="{CHART_H}" viewBox="0 0 {CHART_W} {CHART_H}" font-family="{FONT_FAMILY}, sans-serif" font-size="10">"#,
        e.index
    );
    let _ = write!(
        s,
        r##"<rect x="0" y="0" width="{CHART_W}" height="{CHART_H}" fill="#fff" stroke="#ddd"/><rect x="{left}" y="{top}" width="{}" height="{}" fill="none" stroke="#ccc"/>"##,
        px(plot_w),
        px(plot_h)
    );
    let _ = write!(
        s,
        r##"<circle cx="10" cy="11" r="4" fill="{}"/><text x="18" y="14" font-size="11" fill="#222">ep {} · env {}</text>"##,
        envs.colour(&e.env),
        e.index,
        escape(&e.env)
    );
    for v in [lo, hi] {
        let _ = write!(
            s,
            r##"<text x="{}" y="{}" text-anchor="end" fill="#555">{}</text>"##,
            px(left - 4.0),
            px(y_of(v) + 3.0),
            escape(&format!("{:.0}", symlog_inv(v)))
        );
    }
    if lo < 0.0 && hi > 0.0 {
        let _ = write!(
            s,
            r##"<path d="M{left} {y}H{}" stroke="#bbb" stroke-dasharray="2 2"/><text x="{}" y="{}" text-anchor="end" fill="#555">0</text>"##,
            px(left + plot_w),
            px(left - 4.0),
            px(y_of(0.0) + 3.0),
            y = px(y_of(0.0))
        );
    }
    for j in 0..k {
        // Break the line wherever the block did not exist or the value is not finite.
        let mut segment: Vec<String> = Vec::new();
        let flush = |segment: &mut Vec<String>, s: &mut String| {
            if segment.len() == 1 {
                let p = segment[0].clone();
                segment.push(p);
            }
            if !segment.is_empty() {
                let _ = write!(
                    s,
                    r#"<polyline data-block="{j}" fill="none" stroke="{}" stroke-width="1.5" points="{}"/>"#,
                    block_colour(j),
                    segment.join(" ")
                );
            }
            segment.clear();
        };
        for (t, st) in steps.iter().enumerate() {
            match st.log_likelihoods.get(j).copied().flatten() {
                Some(v) if v.is_finite() => {
                    segment.push(format!("{},{}", px(x_of(t)), px(y_of(symlog(v)))));
                }
                _ => flush(&mut segment, &mut s),
            }
        }
        flush(&mut segment, &mut s);
    }
    // The selected block under the plot.
    let unit = plot_w / steps.len().max(1) as f64;
    let blocks: Vec<usize> = steps.iter().map(|st| st.block).collect();
    for (a, b, block) in value_runs(&blocks) {
        let _ = write!(
            s,
            r#"<rect x="{}" y="{}" width="{}" height="5" fill="{}"/>"#,
            px(left + a as f64 * unit),
            px(top + plot_h + 4.0),
            px((b - a + 1) as f64 * unit),
            block_colour(block)
        );
    }
    let _ = write!(
        s,
        r##"<text x="{left}" y="{}" fill="#555">step 0</text><text x="{}" y="{}" text-anchor="end" fill="#555">step {}</text>"##,
        px(CHART_H - 6.0),
        px(left + plot_w),
        px(CHART_H - 6.0),
        steps.len().saturating_sub(1)
    );
    s.push_str("</svg>\n");
    Some(s)
}

/// Side of a reliability diagram, SVG units.
const DIAGRAM: f64 = 220.0;

/// A reliability diagram of one environment (inline SVG): observed against nominal coverage on
/// its later episodes, the joint ellipsoid (solid) and the marginal intervals (dashed), for the
/// uncalibrated predictive (grey) and the configured calibration (`colour`); the diagonal is a
/// calibrated predictive. `None` without later episodes.
pub fn reliability_svg(
    env: &super::calibration::EnvCalibration,
    configured: crate::model::Calibration,
    colour: &str,
) -> Option<String> {
    let pick = |m: crate::model::Calibration| env.methods.iter().find(|e| e.method == m);
    let raw = pick(crate::model::Calibration::None)?.later.as_ref()?;
    let cal = pick(configured).and_then(|m| m.later.as_ref());
    let (left, top, side) = (34.0, 22.0, DIAGRAM - 46.0);
    let at = |level: f64, observed: f64| {
        format!(
            "{},{}",
            px(left + side * level),
            px(top + side * (1.0 - observed))
        )
    };
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg class="reliability" data-env="{}" width="{DIAGRAM}" height="{DIAGRAM}" viewBox="0 0 {DIAGRAM} {DIAGRAM}" font-family="{FONT_FAMILY}, sans-serif" font-size="10"><rect x="0" y="0" width="{DIAGRAM}" height="{DIAGRAM}" fill="#fff" stroke="#ddd"/><rect x="{left}" y="{top}" width="{side}" height="{side}" fill="none" stroke="#ccc"/><path d="M{} L{}" stroke="#999" stroke-dasharray="2 2"/><text x="8" y="14" font-size="11" fill="#222">{} · later episodes</text>"##,
        escape(&env.env),
        at(0.0, 0.0),
        at(1.0, 1.0),
        escape(&env.env)
    );
    let mut line = |e: &crate::model::Evaluation, stroke: &str| {
        for (joint, dash) in [(true, ""), (false, r#" stroke-dasharray="4 3""#)] {
            let points: Vec<String> = e
                .calibration_curve
                .iter()
                .map(|c| at(c.level, if joint { c.joint } else { c.marginal }))
                .collect();
            let _ = write!(
                s,
                r#"<polyline fill="none" stroke="{stroke}" stroke-width="1.5"{dash} points="{}"/>"#,
                points.join(" ")
            );
        }
    };
    line(raw, "#aaa");
    if let Some(cal) = cal {
        line(cal, colour);
    }
    let _ = write!(
        s,
        r##"<text x="{left}" y="{}" fill="#555">0</text><text x="{}" y="{}" text-anchor="end" fill="#555">nominal 1</text><text x="{}" y="{}" text-anchor="end" fill="#555">1</text></svg>"##,
        px(DIAGRAM - 8.0),
        px(left + side),
        px(DIAGRAM - 8.0),
        px(left - 4.0),
        px(top + 8.0),
    );
    s.push('\n');
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symlog_inverts() {
        for y in [-1e6, -3.5, 0.0, 0.2, 42.0] {
            assert!((symlog_inv(symlog(y)) - y).abs() <= 1e-9 * (1.0 + y.abs()));
        }
    }

    #[test]
    fn runs_cover_every_index_once() {
        let r = value_runs(&[3, 3, 1, 3]);
        assert_eq!(r, vec![(0, 1, 3), (2, 2, 1), (3, 3, 3)]);
    }
}
