//! The paper's Fig. 1 as SVG: one panel per chosen episode with the arm's postures over time,
//! the end-effector path coloured by the block that chose each step, and the target coloured by
//! the true environment. Other systems get the same panels without postures when their steered
//! point and target are planar, else the distance to the target per step, coloured by block.

use std::fmt::Write as _;

use super::record::{EpisodeKind, EpisodeSummary, RunData, Summary};
use super::steps::StepRecord;
use super::style::{EnvColours, FONT_FAMILY, block_colour, escape, px};
use crate::env::arm::kinematics::joint_positions;

/// Every episode is drawn when the run has at most this many.
pub const ALL_EPISODES_UP_TO: usize = 12;
/// The figure never has more panels than this.
pub const MAX_PANELS: usize = 24;

const COLS: usize = 4;
const PLOT: f64 = 240.0;
const TITLE_H: f64 = 22.0;
const GAP: f64 = 12.0;
const HEADER_H: f64 = 78.0;
const LEGEND_ITEM_W: f64 = 78.0;
const LEGEND_LABEL_W: f64 = 190.0;
/// At most this many postures per panel: long episodes draw one every `n / 15` steps instead.
const MAX_POSTURES: usize = 15;
const POSTURE_STRIDE: usize = 10;

/// The episodes the figure shows, in order.
///
/// All of them when the run has at most [`ALL_EPISODES_UP_TO`] episodes. Otherwise the run is
/// cut into *visits* (maximal runs of consecutive episodes in the same environment: the first
/// visit, then one after every switch, revisits of a remembered environment included), and the
/// first two MPC episodes of every visit are shown: they are where a new block is made and
/// starts to work, or where a remembered block is re-engaged. At most [`MAX_PANELS`] panels,
/// the earliest kept.
pub fn select_episodes(summary: &Summary) -> Vec<usize> {
    let episodes = &summary.episodes;
    if episodes.len() <= ALL_EPISODES_UP_TO {
        return (0..episodes.len()).collect();
    }
    let mut chosen = Vec::new();
    let mut taken_in_visit = 0;
    for (i, e) in episodes.iter().enumerate() {
        if i == 0 || episodes[i - 1].env != e.env {
            taken_in_visit = 0;
        }
        if e.kind == EpisodeKind::Mpc && taken_in_visit < 2 {
            chosen.push(i);
            taken_in_visit += 1;
        }
    }
    chosen.truncate(MAX_PANELS);
    chosen
}

/// The title of an episode's panel, e.g. `ep 3 · env e2 · reached in 0.42 s`.
pub fn panel_title(e: &EpisodeSummary) -> String {
    let outcome = match (e.kind, e.time_to_target_s) {
        (EpisodeKind::Explore, _) => "exploration".to_string(),
        (EpisodeKind::Mpc, Some(t)) if e.success => format!("reached in {t:.2} s"),
        (EpisodeKind::Mpc, _) => "missed".to_string(),
    };
    format!("ep {} · env {} · {outcome}", e.index, e.env)
}

/// The figure as a standalone SVG document.
pub fn figure_svg(run: &RunData) -> String {
    let summary = &run.summary;
    let chosen = select_episodes(summary);
    let envs = EnvColours::new(summary);
    let blocks = run.num_blocks().max(1);
    let cols = chosen.len().clamp(1, COLS);
    let rows = chosen.len().div_ceil(COLS).max(1);
    let panels_w = cols as f64 * (PLOT + GAP) + GAP;
    let legend_w =
        2.0 * GAP + LEGEND_LABEL_W + LEGEND_ITEM_W * blocks.max(envs.names().len()) as f64;
    let width = panels_w.max(legend_w).ceil();
    let height = (HEADER_H + rows as f64 * (PLOT + TITLE_H + GAP) + GAP).ceil();

    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" class="figure" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="{FONT_FAMILY}, sans-serif">"#,
        w = px(width),
        h = px(height),
    );
    let _ = write!(
        s,
        r##"<rect x="0" y="0" width="{w}" height="{h}" fill="#ffffff"/>"##,
        w = px(width),
        h = px(height)
    );
    let _ = write!(
        s,
        r##"<text x="{GAP}" y="20" font-size="14" font-weight="bold" fill="#222">{}</text>"##,
        escape(&format!(
            "Memory development (seed {}): {}",
            summary.seed,
            if summary.link_lengths.is_some() {
                "postures grey→black over time, path by block, target by true environment"
            } else {
                "path (or distance to the target) per step by block, target by true environment"
            }
        ))
    );
    legend(&mut s, blocks, &envs);
    for (n, &k) in chosen.iter().enumerate() {
        let x0 = GAP + (n % COLS) as f64 * (PLOT + GAP);
        let y0 = HEADER_H + (n / COLS) as f64 * (PLOT + TITLE_H + GAP);
        let steps: Vec<&StepRecord> = run.episode_steps(k).collect();
        panel(&mut s, summary, &summary.episodes[k], &steps, &envs, x0, y0);
    }
    s.push_str("</svg>\n");
    s
}

fn legend(s: &mut String, blocks: usize, envs: &EnvColours) {
    s.push_str(r#"<g class="legend" font-size="12">"#);
    let y1 = 44.0;
    let _ = write!(
        s,
        r##"<text x="{GAP}" y="{}" fill="#333">Block used (end-effector path):</text>"##,
        px(y1 + 4.0)
    );
    for b in 0..blocks {
        let x = GAP + LEGEND_LABEL_W + b as f64 * LEGEND_ITEM_W;
        let _ = write!(
            s,
            r##"<g class="legend-entry"><line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{c}" stroke-width="3"/><text x="{}" y="{}" fill="#333">block {b}</text></g>"##,
            px(x),
            px(x + 18.0),
            px(x + 23.0),
            px(y1 + 4.0),
            y = px(y1),
            c = block_colour(b),
        );
    }
    let y2 = 64.0;
    let _ = write!(
        s,
        r##"<text x="{GAP}" y="{}" fill="#333">True environment (target):</text>"##,
        px(y2 + 4.0)
    );
    for (i, name) in envs.names().iter().enumerate() {
        let x = GAP + LEGEND_LABEL_W + i as f64 * LEGEND_ITEM_W;
        let _ = write!(
            s,
            r##"<g class="legend-entry">{}<text x="{}" y="{}" fill="#333">env {}</text></g>"##,
            target_marker(x + 9.0, y2, envs.colour(name)),
            px(x + 23.0),
            px(y2 + 4.0),
            escape(name),
        );
    }
    s.push_str("</g>");
}

fn target_marker(x: f64, y: f64, colour: &str) -> String {
    format!(
        r##"<circle cx="{cx}" cy="{cy}" r="6" fill="{colour}" stroke="#111" stroke-width="1"/><path d="M{a} {cy}H{b}M{cx} {c}V{d}" stroke="#fff" stroke-width="1.2"/>"##,
        cx = px(x),
        cy = px(y),
        a = px(x - 3.5),
        b = px(x + 3.5),
        c = px(y - 3.5),
        d = px(y + 3.5),
    )
}

fn grey(t: f64) -> String {
    let level = (215.0 - 175.0 * t.clamp(0.0, 1.0)).round() as u8;
    format!("#{level:02x}{level:02x}{level:02x}")
}

/// What an episode's panel draws: the arm's postures and end-effector path, any other planar
/// steered point's path, or (for every other system) the distance to the target per step.
enum View {
    /// The arm: its link lengths.
    Arm([f64; 3]),
    /// A planar point and target without an arm: half the side of the square shown.
    Plane(f64),
    /// Distance per step: the largest distance shown.
    Distance(f64),
}

impl View {
    fn of(summary: &Summary, episode: &EpisodeSummary, steps: &[&StepRecord]) -> Self {
        let planar = episode.target.len() == 2 && steps.iter().all(|s| s.ee.len() == 2);
        let arm = summary
            .link_lengths
            .as_deref()
            .and_then(|l| <[f64; 3]>::try_from(l).ok())
            .filter(|_| planar && steps.iter().all(|s| s.state.len() >= 3));
        if let Some(lengths) = arm {
            return View::Arm(lengths);
        }
        let finite_max = |values: &mut dyn Iterator<Item = f64>| {
            values
                .filter(|v| v.is_finite())
                .map(f64::abs)
                .fold(0.0, f64::max)
        };
        if planar {
            let points = steps.iter().flat_map(|s| s.ee.iter().copied());
            let half = finite_max(&mut points.chain(episode.target.iter().copied()));
            View::Plane((half * 1.1).max(1e-3))
        } else {
            let d = finite_max(&mut steps.iter().map(|s| s.distance_m));
            View::Distance((d * 1.05).max(1e-9))
        }
    }
}

fn panel(
    s: &mut String,
    summary: &Summary,
    episode: &EpisodeSummary,
    steps: &[&StepRecord],
    envs: &EnvColours,
    x0: f64,
    y0: f64,
) {
    let view = View::of(summary, episode, steps);
    let cx = x0 + PLOT / 2.0;
    let cy = y0 + TITLE_H + PLOT / 2.0;
    let half = match view {
        View::Arm(lengths) => lengths.iter().map(|l| l.abs()).sum::<f64>().max(1e-3) * 1.1,
        View::Plane(half) => half,
        View::Distance(_) => 1.0,
    };
    let scale = PLOT / (2.0 * half);
    let to_px = |p: &[f64]| (cx + p[0] * scale, cy - p[1] * scale);
    let _ = write!(s, r#"<g class="panel" data-episode="{}">"#, episode.index);
    let _ = write!(
        s,
        r##"<text x="{}" y="{}" font-size="12" text-anchor="middle" fill="#222">{}</text>"##,
        px(cx),
        px(y0 + 15.0),
        escape(&panel_title(episode))
    );
    let _ = write!(
        s,
        r##"<rect x="{}" y="{}" width="{PLOT}" height="{PLOT}" fill="#fbfbfb" stroke="#cccccc"/>"##,
        px(x0),
        px(y0 + TITLE_H)
    );
    if steps.is_empty() {
        let _ = write!(
            s,
            r##"<text x="{}" y="{}" font-size="12" text-anchor="middle" fill="#999">no steps recorded</text>"##,
            px(cx),
            px(cy - 20.0)
        );
    }
    match view {
        View::Arm(lengths) => {
            let reach = half / 1.1;
            let _ = write!(
                s,
                r##"<circle cx="{}" cy="{}" r="{}" fill="none" stroke="#e2e2e2" stroke-dasharray="3 3"/>"##,
                px(cx),
                px(cy),
                px(reach * scale)
            );
            // Scale bar: 10 cm.
            let (bx, by) = (x0 + 10.0, y0 + TITLE_H + PLOT - 10.0);
            let _ = write!(
                s,
                r##"<path d="M{} {}H{}" stroke="#666" stroke-width="2"/><text x="{}" y="{}" font-size="10" fill="#666">10 cm</text>"##,
                px(bx),
                px(by),
                px(bx + 0.1 * scale),
                px(bx),
                px(by - 4.0)
            );
            if !steps.is_empty() {
                postures(s, steps, &lengths, &to_px);
            }
        }
        View::Plane(_) => {}
        View::Distance(top) => {
            distance_axes(s, top, x0, y0);
        }
    }
    let points: Vec<(f64, f64)> = match view {
        View::Distance(top) => {
            let n = steps.len().max(2) - 1;
            let bottom = y0 + TITLE_H + PLOT - 8.0;
            let span = PLOT - 16.0;
            steps
                .iter()
                .enumerate()
                .map(|(t, st)| {
                    let x = x0 + 8.0 + (PLOT - 16.0) * t as f64 / n as f64;
                    (x, bottom - span * (st.distance_m / top).clamp(0.0, 1.0))
                })
                .collect()
        }
        _ => steps.iter().map(|st| to_px(&st.ee)).collect(),
    };
    if let Some(&(sx, sy)) = points.first() {
        path_by_block(s, steps, &points);
        let _ = write!(
            s,
            r##"<circle cx="{}" cy="{}" r="2.5" fill="#ffffff" stroke="#333" stroke-width="1"/>"##,
            px(sx),
            px(sy)
        );
    }
    if !matches!(view, View::Distance(_)) {
        let _ = write!(
            s,
            r##"<rect x="{}" y="{}" width="6" height="6" fill="#333"/>"##,
            px(cx - 3.0),
            px(cy - 3.0)
        );
        if episode.target.iter().all(|v| v.is_finite()) {
            let (tx, ty) = to_px(&episode.target);
            s.push_str(&target_marker(tx, ty, envs.colour(&episode.env)));
        }
    }
    s.push_str("</g>");
}

/// The distance panel's axis: the target at the bottom (distance 0), the largest distance
/// shown at the top.
fn distance_axes(s: &mut String, top: f64, x0: f64, y0: f64) {
    let bottom = y0 + TITLE_H + PLOT - 8.0;
    let _ = write!(
        s,
        r##"<path d="M{} {}H{}" stroke="#bbbbbb" stroke-dasharray="3 3"/><text x="{}" y="{}" font-size="10" fill="#666">distance to target per step, 0 to {}</text>"##,
        px(x0 + 8.0),
        px(bottom),
        px(x0 + PLOT - 8.0),
        px(x0 + 10.0),
        px(y0 + TITLE_H + 14.0),
        escape(&format!("{top:.3}"))
    );
}

fn postures(
    s: &mut String,
    steps: &[&StepRecord],
    lengths: &[f64; 3],
    to_px: &impl Fn(&[f64]) -> (f64, f64),
) {
    let n = steps.len();
    let stride = POSTURE_STRIDE.max(n.div_ceil(MAX_POSTURES));
    let mut picks: Vec<usize> = (0..n).step_by(stride).collect();
    if picks.last() != Some(&(n - 1)) {
        picks.push(n - 1);
    }
    s.push_str(r#"<g class="postures" fill="none" stroke-width="1.3" stroke-linecap="round" stroke-linejoin="round">"#);
    for &i in &picks {
        let q = [steps[i].state[0], steps[i].state[1], steps[i].state[2]];
        let joints = joint_positions(lengths, &q);
        let t = if n > 1 {
            i as f64 / (n - 1) as f64
        } else {
            1.0
        };
        let points: Vec<String> = joints
            .iter()
            .map(|p| {
                let (x, y) = to_px(p);
                format!("{},{}", px(x), px(y))
            })
            .collect();
        let _ = write!(
            s,
            r#"<polyline points="{}" stroke="{}"/>"#,
            points.join(" "),
            grey(t)
        );
    }
    s.push_str("</g>");
}

/// The path through `points` (one per step, in pixels), each run of steps in the colour of the
/// block that drove it.
fn path_by_block(s: &mut String, steps: &[&StepRecord], points: &[(f64, f64)]) {
    s.push_str(r#"<g class="ee-path" fill="none" stroke-width="2.2" stroke-linecap="round" stroke-linejoin="round">"#);
    let mut start = 0;
    while start < steps.len() {
        let block = steps[start].block;
        let mut end = start;
        while end + 1 < steps.len() && steps[end + 1].block == block {
            end += 1;
        }
        // Each run begins at the previous run's last point so the path has no gaps.
        let from = start.saturating_sub(1);
        let points: Vec<String> = points[from..=end]
            .iter()
            .map(|&(x, y)| format!("{},{}", px(x), px(y)))
            .collect();
        let points = if points.len() == 1 {
            format!("{p} {p}", p = points[0])
        } else {
            points.join(" ")
        };
        let _ = write!(
            s,
            r#"<polyline data-block="{block}" points="{points}" stroke="{}"/>"#,
            block_colour(block)
        );
        start = end + 1;
    }
    s.push_str("</g>");
}

#[cfg(test)]
mod tests {
    use super::super::sample::sample_run;
    use super::*;

    #[test]
    fn long_episodes_draw_at_most_sixteen_postures() {
        let mut run = sample_run();
        // Stretch episode 1 to 300 steps.
        let proto = run.steps.iter().find(|s| s.episode == 1).cloned();
        run.steps.retain(|s| s.episode != 1);
        if let Some(proto) = proto {
            for t in 0..300 {
                let mut s = proto.clone();
                s.step = t;
                run.steps.push(s);
            }
        }
        let svg = figure_svg(&run);
        let panel = svg
            .split(r#"data-episode="1""#)
            .nth(1)
            .and_then(|p| p.split(r#"class="ee-path""#).next())
            .unwrap_or_default();
        let postures = panel.matches("<polyline points=").count();
        // Every 20th step (300 / 15) plus the last one.
        assert_eq!(postures, 16);
    }

    /// Without link lengths a planar run draws the same paths and targets, no postures.
    #[test]
    fn a_planar_system_without_an_arm_draws_paths_only() {
        let mut run = sample_run();
        let arm = figure_svg(&run);
        run.summary.link_lengths = None;
        let plane = figure_svg(&run);
        assert!(arm.contains(r#"class="postures""#) && !plane.contains(r#"class="postures""#));
        assert_eq!(
            arm.matches("<polyline data-block=").count(),
            plane.matches("<polyline data-block=").count()
        );
        assert_eq!(
            arm.matches("r=\"6\"").count(),
            plane.matches("r=\"6\"").count()
        );
    }

    #[test]
    fn a_missing_target_draws_no_marker() {
        let mut run = sample_run();
        let with = figure_svg(&run).matches("r=\"6\"").count();
        run.summary.episodes[0].target = vec![f64::NAN, f64::NAN];
        let without = figure_svg(&run).matches("r=\"6\"").count();
        assert_eq!(without + 1, with);
    }
}
