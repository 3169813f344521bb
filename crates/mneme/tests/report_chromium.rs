//! report.html in a real headless Chromium: the page's own check script counts what the
//! browser rendered, and a screenshot shows the figure's colours.
//!
//! Needs a `chromium` binary (Debian package `chromium`, installed by `.ci/run`); set
//! `MNEME_CHROMIUM` to use another one. Without one the tests print `SKIPPED: chromium not
//! installed` and pass.
#![cfg(feature = "report")]
#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mneme::report::{block_colour, render_run, sample_run, save_run};
use resvg::tiny_skia::Pixmap;

fn find_chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MNEME_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for name in [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ] {
        for dir in std::env::split_paths(&path) {
            let candidate = dir.join(name);
            if candidate.is_file() {
                return Some(candidate);
            }
        }
    }
    None
}

/// Prints past the test harness's capture so the skip is visible in `cargo test` output.
fn skip() {
    let _ = writeln!(std::io::stderr(), "SKIPPED: chromium not installed");
}

/// Runs Chromium headless on `page` with `extra` arguments; returns stdout. Kills it after 90 s.
fn chromium(bin: &Path, page: &Path, extra: &[String]) -> String {
    let profile = tempfile::tempdir().unwrap();
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-extensions",
            "--no-first-run",
            "--no-default-browser-check",
            "--hide-scrollbars",
            "--window-size=1280,2000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(extra)
        .arg(format!("file://{}", page.display()))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("chromium starts");
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let mut stderr = child.stderr.take().unwrap();
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(90) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish within 90 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let out = reader.join().unwrap();
    let err = err_reader.join().unwrap();
    assert!(status.success(), "chromium failed ({status}): {err}");
    out
}

fn rendered_page() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    save_run(dir.path(), &sample_run()).unwrap();
    let files = render_run(dir.path()).unwrap();
    let page = files.report_html.canonicalize().unwrap();
    (dir, page)
}

/// The value of attribute `name` on the element with id `id` in serialised HTML.
fn attribute(dom: &str, id: &str, name: &str) -> Option<String> {
    let at = dom.find(&format!("id=\"{id}\""))?;
    let tag_start = dom[..at].rfind('<')?;
    let tag_end = at + dom[at..].find('>')?;
    let tag = &dom[tag_start..tag_end];
    let key = format!("{name}=\"");
    let v = tag.find(&key)? + key.len();
    Some(tag[v..v + tag[v..].find('"')?].to_string())
}

#[test]
fn report_renders_in_headless_chromium() {
    let Some(bin) = find_chromium() else {
        return skip();
    };
    let (_dir, page) = rendered_page();
    let html = std::fs::read_to_string(&page).unwrap();
    let dom = chromium(&bin, &page, &["--dump-dom".to_string()]);
    // The check script ran in the browser and saw every chart and panel laid out.
    let svgs = html.matches("<svg").count();
    assert_eq!(svgs, 9, "figure + timeline + 7 likelihood charts");
    assert_eq!(
        attribute(&dom, "render-check", "data-svg-count").as_deref(),
        Some(svgs.to_string().as_str()),
        "dumped DOM: {}",
        &dom[dom.len().saturating_sub(2000)..]
    );
    assert_eq!(
        attribute(&dom, "render-check", "data-panel-count").as_deref(),
        Some("8")
    );
    let width: f64 = attribute(&dom, "render-check", "data-figure-width")
        .unwrap()
        .parse()
        .unwrap();
    assert!(width > 900.0, "figure laid out {width} px wide");
    assert!(dom.contains("Rendered in this browser: 9 charts, 8 figure panels"));
    // The tables made it into the DOM as tables.
    assert!(dom.contains("MPC success rate"));
    assert!(dom.contains("both p-values above 0.05 for block 1: merged"));
}

#[test]
fn report_screenshot_shows_the_figure() {
    let Some(bin) = find_chromium() else {
        return skip();
    };
    let (dir, page) = rendered_page();
    let shot = dir.path().join("screenshot.png");
    chromium(&bin, &page, &[format!("--screenshot={}", shot.display())]);
    let pixmap = Pixmap::decode_png(&std::fs::read(&shot).expect("a screenshot")).unwrap();
    assert!(pixmap.width() >= 1000 && pixmap.height() >= 1000);
    let pixels = pixmap.pixels();
    let non_white = pixels
        .iter()
        .filter(|p| p.red() < 235 || p.green() < 235 || p.blue() < 235)
        .count() as f64
        / pixels.len() as f64;
    assert!(non_white > 0.02, "page is blank: {non_white} non-white");
    // The end-effector paths of block 0 (blue) and block 1 (orange) are on screen.
    for b in [0, 1] {
        let c = u32::from_str_radix(block_colour(b).trim_start_matches('#'), 16).unwrap();
        let (r, g, bl) = (
            (c >> 16) as i32,
            ((c >> 8) & 0xff) as i32,
            (c & 0xff) as i32,
        );
        let near = pixels
            .iter()
            .filter(|p| {
                (p.red() as i32 - r).abs() < 20
                    && (p.green() as i32 - g).abs() < 20
                    && (p.blue() as i32 - bl).abs() < 20
            })
            .count();
        assert!(near > 200, "block {b} colour: {near} pixels");
    }
}
