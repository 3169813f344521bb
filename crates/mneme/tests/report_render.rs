//! The figure and the HTML report rendered from a synthetic run: panels, legend, page content,
//! self-containment, and the PNG.
#![cfg(feature = "report")]
#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use mneme::report::{
    EpisodeKind, FIGURE_PNG, REPORT_HTML, RunData, block_colour, figure_svg, render_run,
    report_html, sample_run, save_run, select_episodes, svg_to_png,
};
use resvg::tiny_skia::Pixmap;

/// A longer run: the sample's 8 episodes repeated three times (indices renumbered).
fn long_run() -> RunData {
    let base = sample_run();
    let mut run = base.clone();
    run.summary.episodes.clear();
    run.steps.clear();
    run.summary.schedule.clear();
    for rep in 0..3 {
        for e in &base.summary.episodes {
            let mut e = e.clone();
            e.index += rep * 8;
            if rep > 0 {
                e.kind = EpisodeKind::Mpc; // only the very first episode explores
            }
            run.summary.schedule.push(e.env.clone());
            let old = e.index - rep * 8;
            for s in base.steps.iter().filter(|s| s.episode == old) {
                let mut s = s.clone();
                s.episode = e.index;
                run.steps.push(s);
            }
            run.summary.episodes.push(e);
        }
    }
    run
}

#[test]
fn figure_has_one_panel_per_episode_and_the_legend() {
    let run = sample_run();
    let svg = figure_svg(&run);
    assert_eq!(svg.matches(r#"class="panel""#).count(), 8);
    for k in 0..8 {
        assert!(svg.contains(&format!(r#"data-episode="{k}""#)), "panel {k}");
    }
    for entry in [
        "block 0", "block 1", "block 2", "env e1", "env e2", "env e3",
    ] {
        assert!(
            svg.contains(&format!(">{entry}<")),
            "legend entry `{entry}`"
        );
    }
    assert!(
        svg.contains("ep 2 · env e1 · reached in 0.27 s"),
        "title of ep 2"
    );
    assert!(svg.contains("ep 3 · env e2 · missed"), "title of ep 3");
    assert!(svg.contains("ep 0 · env e1 · exploration"));
    // Episode 6 starts on block 1 and re-engages block 0: its path has both colours.
    let ep6 = svg.split(r#"data-episode="6""#).nth(1).unwrap();
    let ep6 = ep6.split(r#"<g class="panel""#).next().unwrap();
    assert!(ep6.contains(block_colour(1)) && ep6.contains(block_colour(0)));
}

#[test]
fn long_runs_show_the_first_two_mpc_episodes_of_every_visit() {
    let run = long_run();
    assert_eq!(run.summary.episodes.len(), 24);
    let chosen = select_episodes(&run.summary);
    // Visits: [0 e1 explore,1,2] [3,4,5 e2] [6 e1] [7 e3] then, from 8 on, the same pattern
    // (8..10 e1 follow 7 e3, so a new visit starts at 8).
    let expected = vec![
        1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 14, 15, 16, 17, 19, 20, 22, 23,
    ];
    assert_eq!(chosen, expected);
    assert!(
        chosen
            .iter()
            .all(|&k| run.summary.episodes[k].kind == EpisodeKind::Mpc)
    );
    let svg = figure_svg(&run);
    assert_eq!(svg.matches(r#"class="panel""#).count(), expected.len());
}

#[test]
fn html_has_metrics_decisions_and_no_external_resource() {
    let run = sample_run();
    let html = report_html(&run, &figure_svg(&run));
    for needle in [
        "id=\"metrics\"",
        "MPC success rate",
        "71.4 % of 7 episodes", // 5 of 7 MPC episodes reached
        "redundant blocks",
        "switch detection, median steps",
        "id=\"decisions\"",
        "no block passed the test both ways (p &lt;= 0.05): new block",
        "both p-values above 0.05 for block 1: merged",
        "3.00e-12",
        "id=\"timeline\"",
        "id=\"likelihoods\"",
        "id=\"episodes\"",
        "1×2, 0×58", // episode 6's blocks
        "id=\"render-check\"",
    ] {
        assert!(html.contains(needle), "report.html lacks `{needle}`");
    }
    // One log-likelihood chart per MPC episode, one figure, one timeline.
    assert_eq!(html.matches("class=\"ll-chart\"").count(), 7);
    assert_eq!(html.matches("<svg").count(), 9);
    let lower = html.to_lowercase();
    for external in [
        "http:", "https:", "src=", "href=", "url(", "@import", "//cdn",
    ] {
        assert!(
            !lower.contains(external),
            "report.html refers to `{external}`"
        );
    }
}

#[test]
fn html_escapes_run_text() {
    let mut run = sample_run();
    run.summary.episodes[1].memory_decision.reason = "<script>alert('x')</script> & co".into();
    let html = report_html(&run, &figure_svg(&run));
    assert!(!html.contains("<script>alert"));
    assert!(html.contains("&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt; &amp; co"));
    assert_eq!(
        html.matches("<script>").count(),
        1,
        "only the page's own check script"
    );
}

/// Share of pixels close to `hex` colour.
fn share_near(pixmap: &Pixmap, hex: &str) -> f64 {
    let c = u32::from_str_radix(hex.trim_start_matches('#'), 16).unwrap();
    let (r, g, b) = (
        (c >> 16) as i32,
        ((c >> 8) & 0xff) as i32,
        (c & 0xff) as i32,
    );
    let near = pixmap
        .pixels()
        .iter()
        .filter(|p| {
            (p.red() as i32 - r).abs() < 24
                && (p.green() as i32 - g).abs() < 24
                && (p.blue() as i32 - b).abs() < 24
        })
        .count();
    near as f64 / pixmap.pixels().len() as f64
}

#[test]
fn render_run_writes_a_png_with_paths_and_text() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    save_run(dir.path(), &sample_run())?;
    let files = render_run(dir.path())?;
    assert!(files.figure_svg.exists() && files.report_html.exists());
    assert_eq!(files.figure_png, dir.path().join(FIGURE_PNG));
    assert_eq!(files.report_html, dir.path().join(REPORT_HTML));
    let png = Pixmap::decode_png(&std::fs::read(&files.figure_png)?)?;
    let svg = std::fs::read_to_string(&files.figure_svg)?;
    let width: f64 = svg
        .split("width=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .parse()?;
    assert_eq!(
        png.width() as f64,
        (2.0 * width).round(),
        "rendered at scale 2"
    );
    // The used blocks' paths are drawn (block 2 is made after the last episode: legend only),
    // and text (dark pixels) is there.
    for b in 0..2 {
        let share = share_near(&png, block_colour(b));
        assert!(share > 1e-4, "block {b} colour covers {share}");
    }
    let dark = png
        .pixels()
        .iter()
        .filter(|p| p.red() < 60 && p.green() < 60 && p.blue() < 60)
        .count();
    assert!(dark > 2000, "text and base markers: {dark} dark pixels");
    Ok(())
}

#[test]
fn text_is_set_with_the_bundled_font() -> anyhow::Result<()> {
    // Without a font, resvg drops text: the two PNGs would be identical.
    let with_text = r#"<svg xmlns="http://www.w3.org/2000/svg" width="60" height="20"><text x="2" y="15" font-size="14" font-family="No Such Font">Ag</text></svg>"#;
    let without = r#"<svg xmlns="http://www.w3.org/2000/svg" width="60" height="20"></svg>"#;
    let a = Pixmap::decode_png(&svg_to_png(with_text, 1.0)?)?;
    let b = Pixmap::decode_png(&svg_to_png(without, 1.0)?)?;
    let differ = a
        .pixels()
        .iter()
        .zip(b.pixels())
        .filter(|(p, q)| p != q)
        .count();
    assert!(differ > 20, "text drew {differ} pixels");
    Ok(())
}
