//! `report.html`: one self-contained page (inline CSS and SVG, no external resources).

use std::fmt::Write as _;

use super::charts::{likelihood_chart, timeline_svg};
use super::figure::{ALL_EPISODES_UP_TO, MAX_PANELS, select_episodes};
use super::record::{EpisodeKind, EpisodeSummary, RunData};
use super::style::{EnvColours, escape, num, prob};

/// The run's wall-clock time, when its folder recorded one.
fn runtime(run: &RunData) -> String {
    run.timing
        .as_ref()
        .map_or("n/a".into(), |t| format!("{} s", num(t.runtime_s, 1)))
}

const CSS: &str = r#"
body { font-family: "DejaVu Sans", "Helvetica Neue", Arial, sans-serif; color: #222; margin: 24px auto; max-width: 1180px; padding: 0 16px; line-height: 1.4; }
h1 { font-size: 24px; margin-bottom: 4px; }
h2 { font-size: 18px; margin-top: 32px; border-bottom: 1px solid #ddd; padding-bottom: 4px; }
.meta { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 8px 0; font-size: 13px; }
th, td { border: 1px solid #ddd; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
tr:nth-child(even) td { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.ok { color: #1a7f37; font-weight: bold; }
.bad { color: #b42318; font-weight: bold; }
.caption { color: #555; font-size: 13px; max-width: 900px; }
.scroll { overflow-x: auto; }
.charts { display: flex; flex-wrap: wrap; gap: 8px; }
details summary { cursor: pointer; color: #0b57d0; }
footer { margin-top: 40px; color: #888; font-size: 12px; }
"#;

/// The inline script's only job is a visible self-check: it counts what the browser rendered.
/// The page reads the same without it.
const SCRIPT: &str = r#"
(function () {
  var svgs = document.querySelectorAll('svg');
  var panels = document.querySelectorAll('svg.figure g.panel');
  var figure = document.querySelector('svg.figure');
  var width = figure ? Math.round(figure.getBoundingClientRect().width) : 0;
  var el = document.getElementById('render-check');
  el.setAttribute('data-svg-count', String(svgs.length));
  el.setAttribute('data-panel-count', String(panels.length));
  el.setAttribute('data-figure-width', String(width));
  el.textContent = 'Rendered in this browser: ' + svgs.length + ' charts, ' + panels.length +
    ' figure panels, figure ' + width + ' px wide.';
})();
"#;

/// The whole page; `figure_svg` is embedded as is (it must be markup mneme made).
pub fn report_html(run: &RunData, figure_svg: &str) -> String {
    let s = &run.summary;
    let envs = EnvColours::new(s);
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    h.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    let _ = writeln!(h, "<title>mneme run report · seed {}</title>", s.seed);
    let _ = writeln!(h, "<style>{CSS}</style>\n</head>\n<body>");
    h.push_str("<h1>mneme run report</h1>\n");
    let _ = writeln!(
        h,
        "<p class=\"meta\">seed {} · {} episodes · schedule {} · runtime {}</p>",
        s.seed,
        s.episodes.len(),
        escape(&s.schedule.join(" ")),
        runtime(run)
    );
    metrics(&mut h, run, &envs);
    figure(&mut h, run, figure_svg);
    h.push_str(
        "<section id=\"timeline\">\n<h2>Timeline: true environment vs selected block</h2>\n",
    );
    h.push_str(
        "<p class=\"caption\">Per episode, the upper strip is the true environment (hidden \
         from the agent), the lower one the block whose model chose each step's action; a black \
         tick marks the step the target was reached.</p>\n<div class=\"scroll\">",
    );
    h.push_str(&timeline_svg(run, &envs));
    h.push_str("</div>\n</section>\n");
    likelihoods(&mut h, run, &envs);
    calibration(&mut h, run);
    decisions(&mut h, run);
    episodes(&mut h, run);
    faults(&mut h, run);
    h.push_str(
        "<footer><p id=\"render-check\" data-svg-count=\"0\" data-panel-count=\"0\" \
         data-figure-width=\"0\">Static page (scripts off).</p>\
         <p>Written by <code>mneme report</code>.</p></footer>\n",
    );
    let _ = writeln!(h, "<script>{SCRIPT}</script>\n</body>\n</html>");
    h
}

fn metrics(h: &mut String, run: &RunData, envs: &EnvColours) {
    let s = &run.summary;
    let m = &s.metrics;
    let mpc = s
        .episodes
        .iter()
        .filter(|e| e.kind == EpisodeKind::Mpc)
        .count();
    h.push_str("<section id=\"metrics\">\n<h2>Metrics</h2>\n<table class=\"metrics\">\n");
    let rows = [
        (
            "MPC success rate",
            if m.success_rate.is_finite() {
                format!("{:.1} % of {mpc} episodes", 100.0 * m.success_rate)
            } else {
                "n/a (no MPC episodes)".into()
            },
        ),
        ("memory blocks", s.memory.blocks.to_string()),
        ("distinct environments", envs.names().len().to_string()),
        ("redundant blocks", m.redundant_blocks.to_string()),
        (
            "switch detection, median steps",
            m.switch_detection_steps
                .median
                .map_or("n/a".into(), |v| num(v, 1)),
        ),
        ("runtime", runtime(run)),
    ];
    for (name, value) in rows {
        let _ = writeln!(
            h,
            "<tr><th>{}</th><td class=\"num\">{}</td></tr>",
            escape(name),
            escape(&value)
        );
    }
    h.push_str("</table>\n<h3>Blocks</h3>\n<table class=\"blocks\"><tr><th>block</th><th>majority env</th><th>purity</th></tr>\n");
    for b in &s.memory.block_envs {
        let _ = writeln!(
            h,
            "<tr><td class=\"num\">{}</td><td>{}</td><td class=\"num\">{}</td></tr>",
            b.block,
            escape(&b.env),
            if b.purity.is_finite() {
                format!("{:.1} %", 100.0 * b.purity)
            } else {
                "n/a".into()
            }
        );
    }
    h.push_str("</table>\n<h3>Switch detection</h3>\n");
    let sw = &m.switch_detection_steps.episodes;
    if sw.is_empty() {
        h.push_str("<p>No episode followed a change into a remembered environment.</p>\n");
    } else {
        h.push_str("<table class=\"switches\"><tr><th>episode</th><th>env</th><th>its block</th><th>first selected at step</th><th>selected for good from step</th></tr>\n");
        for e in sw {
            let _ = writeln!(
                h,
                "<tr><td class=\"num\">{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                e.episode,
                escape(&e.env),
                e.block.map_or("none".into(), |b| b.to_string()),
                e.first_selected.map_or("never".into(), |t| t.to_string()),
                e.step.map_or("never".into(), |t| t.to_string()),
            );
        }
        h.push_str("</table>\n");
    }
    h.push_str("</section>\n");
}

fn figure(h: &mut String, run: &RunData, figure_svg: &str) {
    let chosen = select_episodes(&run.summary);
    h.push_str("<section id=\"figure\">\n<h2>Fig. 1: memory development on the arm</h2>\n<div class=\"scroll\">");
    // Inline SVG in HTML needs no namespace; dropping it keeps the page free of any URL.
    h.push_str(&figure_svg.replacen(r#" xmlns="http://www.w3.org/2000/svg""#, "", 1));
    h.push_str("</div>\n");
    let _ = writeln!(
        h,
        "<p class=\"caption\">Showing {} of {} episodes. A run of at most {ALL_EPISODES_UP_TO} \
         episodes shows them all; a longer one shows the first two MPC episodes of every visit \
         to an environment (the first visit, and every one after a switch, revisits included), \
         at most {MAX_PANELS}. Grey lines: the arm every 10 steps (at most 15 per episode), \
         lighter early, darker late; white dot: the end effector's start; square: the base.</p>",
        chosen.len(),
        run.summary.episodes.len()
    );
    h.push_str("</section>\n");
}

fn likelihoods(h: &mut String, run: &RunData, envs: &EnvColours) {
    h.push_str("<section id=\"likelihoods\">\n<h2>Window log-likelihood per block</h2>\n");
    h.push_str(
        "<p class=\"caption\">One chart per MPC episode, a line per block; the strip below is \
         the block selected at each step. The y axis is symmetric-log \
         (sign(y)·log10(1+|y|)) so a wrong model's very negative values do not flatten the \
         others; tick labels are in nats.</p>\n<div class=\"charts\">\n",
    );
    let mut any = false;
    for e in &run.summary.episodes {
        let steps: Vec<_> = run.episode_steps(e.index).collect();
        if let Some(svg) = likelihood_chart(e, &steps, envs) {
            h.push_str(&svg);
            any = true;
        }
    }
    if !any {
        h.push_str("<p>No step has a log-likelihood (exploration only).</p>");
    }
    h.push_str("</div>\n</section>\n");
}

fn calibration(h: &mut String, run: &RunData) {
    let Some(study) = &run.calibration else {
        return;
    };
    h.push_str("<section id=\"calibration\">\n<h2>Calibration on unseen episodes</h2>\n");
    let _ = writeln!(
        h,
        "<p class=\"caption\">Per environment, a model fitted as the memory fits its blocks on \
         the environment's first {} episodes, evaluated on its later episodes (same dynamics, \
         unseen data) and on the other environments' episodes (written by <code>mneme \
         calibrate</code>). Reliability diagrams: observed against nominal coverage of the joint \
         ellipsoid (solid) and of the per-output intervals (dashed), uncalibrated (grey) and with \
         calibration <code>{}</code> (blue); calibrated is the diagonal. The run's models use \
         <code>{}</code>.</p>",
        study.fit_episodes,
        study.configured.shown().name(),
        study.configured.name()
    );
    h.push_str("<div class=\"charts\">\n");
    for env in &study.envs {
        if let Some(svg) = super::charts::reliability_svg(env, study.configured.shown(), "#0b57d0")
        {
            h.push_str(&svg);
        }
    }
    h.push_str(
        "</div>\n<table>\n<tr><th>env</th><th>calibration</th><th>kappa</th>\
                <th>later: NLL per row</th><th>later: 90% per output</th>\
                <th>later: 90% ellipsoid</th><th>other envs: NLL</th>\
                <th>other envs: 90% ellipsoid</th></tr>\n",
    );
    let range = |e: &crate::model::Evaluation| {
        let c = &e.coverage["90"];
        let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        format!("{}–{}", num(lo, 2), num(hi, 2))
    };
    for env in &study.envs {
        for m in &env.methods {
            let cells = |e: Option<&crate::model::Evaluation>,
                         f: &dyn Fn(&crate::model::Evaluation) -> String| {
                e.map_or("–".to_string(), f)
            };
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
                 <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
                 <td class=\"num\">{}</td></tr>",
                escape(&env.env),
                m.method.name(),
                num(m.scale, 3),
                cells(m.later.as_ref(), &|e| num(e.nll, 2)),
                cells(m.later.as_ref(), &range),
                cells(m.later.as_ref(), &|e| num(e.mahalanobis_coverage_90, 2)),
                cells(m.other.as_ref(), &|e| num(e.nll, 2)),
                cells(m.other.as_ref(), &|e| num(e.mahalanobis_coverage_90, 2)),
            );
        }
    }
    h.push_str("</table>\n</section>\n");
}

fn decisions(h: &mut String, run: &RunData) {
    h.push_str("<section id=\"decisions\">\n<h2>Memory decisions</h2>\n");
    h.push_str(
        "<p class=\"caption\">After every episode a candidate model is trained on its data and \
         tested against every block with the run's <code>memory.merge_test</code> (see \
         config.toml): for <code>gp_bayes_factor</code> (the default) both statistics are \
         the log Bayes factor of one Gaussian-process function for the block's and the \
         episode's transitions against two, both p-values one function's posterior \
         probability at prior odds one (it merges above 0.5), dof the rows of the block and \
         of the episode compared, and the effect the factor per transition; \
         for <code>held_out</code> the statistics are Vuong's z of the two folds \
         (the block against its reference on the episode's held-out half: by default a model \
         of the other half, with <code>memory.held_out_reference = \"block_features\"</code> \
         the block's network with a last layer fitted on the other half; dof: the held-out \
         rows; shifted by <code>memory.held_out_tolerance</code> nats per transition), \
         for the chi² tests T = r<sup>T</sup>C<sup>-1</sup>r of both directions; both p-values \
         must exceed the threshold to merge. p-values are against the chosen block. The effect \
         ranks passing blocks: for <code>held_out</code> the mean log-density difference per \
         transition (with <code>memory.choose_block = \"likelihood\"</code> the block's own mean \
         log-density of the held-out rows ranks them instead), for the chi² tests minus the \
         larger T / dof; start: the same over the episode's first transitions, which must not \
         fall short by more than the tolerance.</p>\n",
    );
    h.push_str("<table class=\"decisions\"><tr><th>episode</th><th>env</th><th>decision</th><th>block</th><th>p forward</th><th>p backward</th><th>reason</th><th>all tests</th></tr>\n");
    for e in &run.summary.episodes {
        let d = &e.memory_decision;
        let _ = write!(
            h,
            "<tr><td class=\"num\">{}</td><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td>{}</td><td>",
            e.index,
            escape(&e.env),
            d.action.name(),
            d.block,
            prob(d.p_forward),
            prob(d.p_backward),
            escape(
                &std::iter::once(d.reason.as_str())
                    .chain(d.absorbed.iter().map(|a| a.reason.as_str()))
                    .collect::<Vec<_>>()
                    .join("; then ")
            )
        );
        if d.tests.is_empty() {
            h.push_str("none");
        } else {
            let _ = write!(
                h,
                "<details><summary>{} test{}</summary><table><tr><th>block</th><th>stat fwd</th><th>dof</th><th>p fwd</th><th>stat bwd</th><th>dof</th><th>p bwd</th><th>effect</th><th>start</th></tr>",
                d.tests.len(),
                if d.tests.len() == 1 { "" } else { "s" }
            );
            for t in &d.tests {
                let _ = write!(
                    h,
                    "<tr><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
                    t.block,
                    num(t.stat_forward, 1),
                    t.dof_forward,
                    prob(Some(t.p_forward)),
                    num(t.stat_backward, 1),
                    t.dof_backward,
                    prob(Some(t.p_backward)),
                    num(t.effect, 1),
                    t.start_effect.map_or("–".into(), |e| num(e, 1)),
                );
            }
            h.push_str("</table></details>");
        }
        h.push_str("</td></tr>\n");
    }
    h.push_str("</table>\n</section>\n");
}

/// `0×3, 1×57`: block ids in runs.
fn runs(blocks: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < blocks.len() {
        let mut j = i;
        while j + 1 < blocks.len() && blocks[j + 1] == blocks[i] {
            j += 1;
        }
        parts.push(format!("{}×{}", blocks[i], j - i + 1));
        i = j + 1;
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

/// Fixed decimals (a distance of 3e-15 cm reads 0.0).
fn fixed(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "n/a".into()
    }
}

fn outcome(e: &EpisodeSummary) -> String {
    match (e.kind, e.success, e.time_to_target_s) {
        (EpisodeKind::Explore, _, _) => "<td>exploration</td>".into(),
        (_, true, Some(t)) => format!("<td class=\"ok\">reached in {t:.2} s</td>"),
        (_, true, None) => "<td class=\"ok\">reached</td>".into(),
        (_, false, _) => "<td class=\"bad\">missed</td>".into(),
    }
}

fn episodes(h: &mut String, run: &RunData) {
    // The arm's targets are in metres and its distances read best in centimetres; another
    // system's are in its own units.
    let arm = run.summary.link_lengths.is_some();
    let (target_unit, distance_unit, distance_scale, digits) = if arm {
        (" (m)", " (cm)", 100.0, 1)
    } else {
        ("", "", 1.0, 3)
    };
    h.push_str("<section id=\"episodes\">\n<h2>Episodes</h2>\n");
    let _ = writeln!(
        h,
        "<table class=\"episodes\"><tr><th>episode</th><th>env</th><th>kind</th><th>target{target_unit}</th><th>outcome</th><th>final distance{distance_unit}</th><th>blocks used (block×steps)</th><th>memory</th></tr>"
    );
    for e in &run.summary.episodes {
        let d = &e.memory_decision;
        let target: Vec<String> = e.target.iter().map(|&v| num(v, 3)).collect();
        let _ = writeln!(
            h,
            "<tr><td class=\"num\">{}</td><td>{}</td><td>{}</td><td class=\"num\">({})</td>{}<td class=\"num\">{}</td><td>{}</td><td>{} {}</td></tr>",
            e.index,
            escape(&e.env),
            e.kind.name(),
            target.join(", "),
            outcome(e),
            fixed(distance_scale * e.final_distance_m, digits),
            escape(&runs(&e.blocks_used)),
            d.action.name(),
            d.block
        );
    }
    h.push_str("</table>\n</section>\n");
}

/// The numerical faults the run met, per episode (nothing when there were none).
fn faults(h: &mut String, run: &RunData) {
    let with: Vec<&EpisodeSummary> = run
        .summary
        .episodes
        .iter()
        .filter(|e| !e.faults.is_empty())
        .collect();
    if with.is_empty() {
        return;
    }
    h.push_str("<section id=\"faults\">\n<h2>Numerical faults</h2>\n");
    h.push_str(
        "<p class=\"caption\">Steps where a block's model gave non-finite values or a \
         covariance that did not factor: the block skipped the step's selection, or the centre \
         of the action bounds was sent instead of a plan.</p>\n<ul>\n",
    );
    for e in with {
        for f in &e.faults {
            let _ = writeln!(h, "<li>episode {}: {}</li>", e.index, escape(f));
        }
    }
    h.push_str("</ul>\n</section>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_runs_are_counted() {
        assert_eq!(runs(&[1, 1, 0, 0, 0, 2]), "1×2, 0×3, 2×1");
        assert_eq!(runs(&[]), "none");
    }

    /// The faults section lists each recorded fault under its episode, and is absent when the
    /// run met none; a summary without faults writes no `faults` field.
    #[test]
    fn faults_are_listed_only_when_there_are_some() {
        let mut run = crate::report::sample_run();
        assert!(!report_html(&run, "").contains("id=\"faults\""));
        let json = serde_json::to_string(&run.summary).expect("serialises");
        assert!(!json.contains("faults"));
        run.summary.episodes[3].faults = vec!["step 2: block 1 skipped the step: <NaN>".into()];
        let html = report_html(&run, "");
        assert!(html.contains("<li>episode 3: step 2: block 1 skipped the step: &lt;NaN&gt;</li>"));
        let back: crate::report::Summary =
            serde_json::from_str(&serde_json::to_string(&run.summary).expect("serialises"))
                .expect("parses");
        assert_eq!(back.episodes[3].faults, run.summary.episodes[3].faults);
    }
}
