//! The run record on disk: summary.json and steps.csv round trips, and errors that name the
//! file and line of a bad run folder.

#![allow(clippy::expect_used, clippy::unwrap_used)] // tests fail by panicking

use std::fs;

use mneme::Error;
use mneme::report::{
    MemoryAction, RunData, STEPS_FILE, SUMMARY_FILE, block_columns, load_run, parse_steps_csv,
    sample_run, save_run,
};

/// The reader pads every row's log-likelihoods to the file's K columns.
fn padded(mut run: RunData) -> RunData {
    let k = block_columns(&run.steps);
    for s in &mut run.steps {
        s.log_likelihoods.resize(k, None);
    }
    run
}

#[test]
fn run_folder_round_trips_exactly() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let run = sample_run();
    assert_eq!(run.summary.episodes.len(), 8);
    assert_eq!(run.summary.memory.blocks, 3);
    save_run(dir.path(), &run)?;
    let back = load_run(dir.path())?;
    let run = padded(run);
    for (a, b) in back.summary.episodes.iter().zip(&run.summary.episodes) {
        assert_eq!(a, b);
    }
    assert!(back.summary == run.summary, "summary differs");
    assert_eq!(back.steps.len(), run.steps.len());
    for (a, b) in back.steps.iter().zip(&run.steps) {
        assert_eq!(a, b);
    }
    Ok(())
}

#[test]
fn summary_json_has_the_agreed_keys() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    save_run(dir.path(), &sample_run())?;
    let v: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(dir.path().join(SUMMARY_FILE))?)?;
    for key in [
        "seed",
        "schedule",
        "link_lengths",
        "dt_s",
        "episodes",
        "memory",
        "metrics",
    ] {
        assert!(v.get(key).is_some(), "summary.json lacks `{key}`");
    }
    let ep = &v["episodes"][3];
    for key in [
        "index",
        "env",
        "kind",
        "target",
        "success",
        "time_to_target_s",
        "final_distance_m",
        "blocks_used",
        "memory_decision",
    ] {
        assert!(ep.get(key).is_some(), "episode lacks `{key}`");
    }
    assert_eq!(ep["kind"], "mpc");
    assert_eq!(v["episodes"][0]["kind"], "explore");
    assert_eq!(
        ep["time_to_target_s"],
        serde_json::Value::Null,
        "ep 3 missed"
    );
    let d = &ep["memory_decision"];
    assert_eq!(d["action"], "inserted");
    for key in ["block", "p_forward", "p_backward", "tests", "reason"] {
        assert!(d.get(key).is_some(), "memory_decision lacks `{key}`");
    }
    let t = &d["tests"][0];
    for key in [
        "block",
        "stat_forward",
        "stat_backward",
        "dof_forward",
        "dof_backward",
        "p_forward",
        "p_backward",
    ] {
        assert!(t.get(key).is_some(), "test lacks `{key}`");
    }
    assert_eq!(
        v["episodes"][0]["memory_decision"]["p_forward"],
        serde_json::Value::Null
    );
    assert_eq!(v["memory"]["blocks"], 3);
    assert_eq!(v["memory"]["block_envs"][1]["env"], "e2");
    assert!(v["memory"]["block_envs"][1]["purity"].is_f64());
    let m = &v["metrics"];
    assert!(m["success_rate"].is_f64());
    assert_eq!(m["redundant_blocks"], 0);
    assert_eq!(m["switch_detection_steps"]["median"], 2.0);
    let sw = &m["switch_detection_steps"]["episodes"][0];
    for key in ["episode", "env", "block", "step", "first_selected"] {
        assert!(sw.get(key).is_some(), "switch episode lacks `{key}`");
    }
    Ok(())
}

#[test]
fn non_finite_statistics_survive_json_as_null() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let mut run = sample_run();
    run.summary.metrics.success_rate = f64::NAN;
    run.summary.episodes[2].memory_decision.tests[0].stat_forward = f64::INFINITY;
    save_run(dir.path(), &run)?;
    let back = load_run(dir.path())?;
    assert!(back.summary.metrics.success_rate.is_nan());
    assert!(
        back.summary.episodes[2].memory_decision.tests[0]
            .stat_forward
            .is_nan()
    );
    assert_eq!(
        back.summary.episodes[1].memory_decision.action,
        MemoryAction::Merged
    );
    Ok(())
}

#[test]
fn steps_csv_header_and_exploration_rows() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    save_run(dir.path(), &sample_run())?;
    let text = fs::read_to_string(dir.path().join(STEPS_FILE))?;
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            // Block 2 is inserted after the last episode: no step has its likelihood.
            "episode,step,env,block,ll_0,ll_1,q1,q2,q3,qd1,qd2,qd3,u1,u2,u3,ee_x,ee_y,\
             target_x,target_y,distance_m,plan_ms"
        )
    );
    let first = lines.next().unwrap();
    assert!(first.starts_with("0,0,e1,0,,,0.2,"), "{first}");
    Ok(())
}

fn parse_error(text: &str) -> (usize, String) {
    match parse_steps_csv(text, "steps.csv") {
        Err(Error::Parse {
            line,
            reason,
            source_name,
        }) => {
            assert_eq!(source_name, "steps.csv");
            (line, reason)
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn bad_steps_csv_names_the_line() -> anyhow::Result<()> {
    let run = sample_run();
    let good = mneme::report::format_steps_csv(&run.state_names, &run.steps)?;
    let lines: Vec<&str> = good.lines().collect();
    // A row with a field missing, on line 3 (after a blank line the numbering still counts it).
    let mut text = format!("{}\n\n{}\n", lines[0], lines[1]);
    let cut = lines[2].rsplit_once(',').unwrap().0;
    text.push_str(cut);
    text.push('\n');
    let (line, reason) = parse_error(&text);
    assert_eq!(line, 4);
    assert!(reason.contains("columns"), "{reason}");

    let bad_number = format!(
        "{}\n{}\n",
        lines[0],
        lines[1].replacen(",e1,0,", ",e1,x,", 1)
    );
    let (line, reason) = parse_error(&bad_number);
    assert_eq!(line, 2);
    assert!(
        reason.contains("block") && reason.contains("`x`"),
        "{reason}"
    );

    let nan_state = {
        let fields: Vec<&str> = lines[2].split(',').collect();
        let mut fields: Vec<String> = fields.iter().map(|s| s.to_string()).collect();
        fields[7] = "NaN".into(); // q2 (after episode,step,env,block,ll_0,ll_1,q1)
        format!("{}\n{}\n{}\n", lines[0], lines[1], fields.join(","))
    };
    let (line, reason) = parse_error(&nan_state);
    assert_eq!(line, 3);
    assert!(
        reason.contains("q2") && reason.contains("not finite"),
        "{reason}"
    );

    let (line, reason) = parse_error("episode,step,env,blok\n");
    assert_eq!(line, 1);
    assert!(reason.contains("header"), "{reason}");
    let (line, reason) = parse_error(&lines[0].replace("ll_1", "ll_7"));
    assert_eq!(line, 1);
    assert!(
        reason.contains("`ll_7`") && reason.contains("`ll_1`"),
        "{reason}"
    );
    Ok(())
}

#[test]
fn missing_or_corrupt_run_folders_are_named() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let missing = dir.path().join("nope");
    let e = load_run(&missing).unwrap_err().to_string();
    assert!(e.contains("nope"), "{e}");

    save_run(dir.path(), &sample_run())?;
    fs::remove_file(dir.path().join(STEPS_FILE))?;
    let e = load_run(dir.path()).unwrap_err().to_string();
    assert!(e.contains("steps.csv"), "{e}");

    save_run(dir.path(), &sample_run())?;
    fs::write(dir.path().join(SUMMARY_FILE), "{\"seed\": 1,")?;
    let e = load_run(dir.path()).unwrap_err();
    assert!(matches!(e, Error::Corrupt { .. }), "{e:?}");
    assert!(e.to_string().contains("summary.json"), "{e}");

    // Steps of an episode the summary does not have.
    let mut run = sample_run();
    run.summary.episodes.truncate(5);
    save_run(dir.path(), &run)?;
    let e = load_run(dir.path()).unwrap_err().to_string();
    assert!(e.contains("steps.csv") && e.contains("episode 5"), "{e}");
    Ok(())
}

/// A record of a system that is not the arm (a pendulum: angle and rate, one torque, the goal an
/// angle, no steered point): steps.csv names its columns, the folder round-trips, and the
/// figure draws each episode's distance to the target per step, coloured by block, with no arm
/// postures; the report's timeline and likelihood charts are there.
#[test]
fn a_record_of_any_system_round_trips_and_renders() -> anyhow::Result<()> {
    let mut run = padded(sample_run());
    run.summary.link_lengths = None;
    run.state_names = vec!["theta".into(), "omega".into()];
    for s in &mut run.steps {
        s.state.truncate(2);
        s.action.truncate(1);
        s.ee.clear();
        s.target.truncate(1);
    }
    for e in &mut run.summary.episodes {
        e.target.truncate(1);
    }
    let dir = tempfile::tempdir()?;
    save_run(dir.path(), &run)?;
    let text = fs::read_to_string(dir.path().join(STEPS_FILE))?;
    assert_eq!(
        text.lines().next(),
        Some("episode,step,env,block,ll_0,ll_1,theta,omega,u1,target_x,distance_m,plan_ms")
    );
    let summary = fs::read_to_string(dir.path().join(SUMMARY_FILE))?;
    assert!(!summary.contains("link_lengths"), "no arm, no link lengths");
    let back = load_run(dir.path())?;
    assert_eq!(back.state_names, run.state_names);
    assert!(back.steps == run.steps && back.summary == run.summary);

    #[cfg(feature = "report")]
    {
        let svg = mneme::report::figure_svg(&back);
        assert!(
            !svg.contains(r#"class="postures""#),
            "postures drawn for a pendulum"
        );
        assert!(svg.contains("distance to target per step"));
        // Episode 4 switches from block 0 to block 1 mid-episode: two runs of its path.
        let panel = svg.split(r#"data-episode="4""#).nth(1).unwrap_or_default();
        let panel = panel.split("</g></g>").next().unwrap_or_default();
        assert!(panel.contains(r#"data-block="0""#) && panel.contains(r#"data-block="1""#));
        let files = mneme::report::render(&back, dir.path())?;
        let html = fs::read_to_string(&files.report_html)?;
        assert!(html.contains("<th>target</th>") && !html.contains("target (m)"));
        assert!(fs::metadata(&files.figure_png)?.len() > 0);
    }
    Ok(())
}
