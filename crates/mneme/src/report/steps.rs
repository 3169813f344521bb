//! `steps.csv`: one row per control step, with every block's window log-likelihood.
//!
//! Header: `episode,step,env,block,ll_0,...,ll_{K-1}`, the state's columns by name (the arm's
//! `q1,q2,q3,qd1,qd2,qd3`; `x1..xp` by default, see [`crate::env::Env::state_names`]), the
//! action `u1..ua`, the steered point `ee_*` and the target `target_*` (axes `_x,_y,_z` up to
//! three dimensions, `_1.._n` beyond; none where the task has no such point), then
//! `distance_m,plan_ms`. K is the number of block columns (the most log-likelihood entries of any
//! row); an empty `ll_j` means block j did not exist yet. A reader tells the groups apart by
//! these names, so any state and action width round-trips.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

#[cfg(test)]
use crate::env::default_state_names;
use crate::io::atomic_write;
use crate::{Error, Result};

/// One control step of one episode.
///
/// `state`, `ee` and `distance_m` describe the state the action was chosen in (before the step
/// is simulated). Every row of a file has the same widths.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Episode index (0 = random exploration).
    pub episode: usize,
    /// Control step within the episode, from 0.
    pub step: usize,
    /// The true environment, e.g. `e2` (for metrics and plots only; the agent never sees it).
    pub env: String,
    /// The block whose model chose this step's action (exploration: the block being created).
    pub block: usize,
    /// Window log-likelihood of every block id 0..K-1 at this step; `None` where the block did
    /// not exist yet (all `None` during exploration). Rows may be shorter than K: the missing
    /// trailing entries are written empty, and [`read_steps_csv`] pads every row to K.
    /// Non-finite values (`-inf`, `NaN`) are written and read back as such.
    pub log_likelihoods: Vec<Option<f64>>,
    /// The state in the system's units (the arm: joint angles q1..q3 in rad, rates qd1..qd3 in
    /// rad/s).
    pub state: Vec<f64>,
    /// The action applied (within the system's bounds; the arm's in [-1, 1]).
    pub action: Vec<f64>,
    /// Position of the point the task steers, in the target's space (the arm's end effector, in
    /// metres); empty where the task has none.
    pub ee: Vec<f64>,
    /// The target (goal) of the episode, in the task's units (the arm's in metres).
    pub target: Vec<f64>,
    /// Distance to the target in the task's units (metres for the arm).
    pub distance_m: f64,
    /// Wall-clock planning time of this step in milliseconds (0 for exploration).
    pub plan_ms: f64,
}

/// `steps.csv` in memory: the state's column names and the rows.
#[derive(Clone, Debug, PartialEq)]
pub struct StepsCsv {
    /// Names of the state's columns, in order (the arm's `q1..qd3`).
    pub state_names: Vec<String>,
    /// The rows, in file order.
    pub steps: Vec<StepRecord>,
}

const LEAD: [&str; 4] = ["episode", "step", "env", "block"];
const TAIL: [&str; 2] = ["distance_m", "plan_ms"];

/// Column names of an `n`-dimensional point: `prefix_x, _y, _z` up to three, `prefix_1.._n`.
fn axis_names(prefix: &str, n: usize) -> Vec<String> {
    if n <= 3 {
        ["x", "y", "z"][..n]
            .iter()
            .map(|a| format!("{prefix}_{a}"))
            .collect()
    } else {
        (1..=n).map(|i| format!("{prefix}_{i}")).collect()
    }
}

/// Whether `name` is an action column, `u` and a number.
fn is_action(name: &str) -> bool {
    name.strip_prefix('u')
        .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

/// Whether `name` is a block column, `ll_` and a number.
fn is_block(name: &str) -> bool {
    name.strip_prefix("ll_")
        .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

/// Why `name` cannot name a state column, if it cannot: empty, a CSV delimiter in it, or a name
/// the reader would take for another group.
fn bad_state_name(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        Some("is empty")
    } else if name
        .chars()
        .any(|c| c == ',' || c == '"' || c.is_whitespace())
    {
        Some("contains a comma, quote or whitespace")
    } else if is_action(name) || is_block(name) {
        Some("looks like an action (u1, u2, ...) or block (ll_0, ...) column")
    } else if name.starts_with("ee_") || name.starts_with("target_") {
        Some("starts with ee_ or target_, the position columns' prefixes")
    } else if LEAD.contains(&name) || TAIL.contains(&name) {
        Some("is the name of another steps.csv column")
    } else {
        None
    }
}

/// The number of block columns `steps` needs.
pub fn block_columns(steps: &[StepRecord]) -> usize {
    steps
        .iter()
        .map(|s| s.log_likelihoods.len())
        .max()
        .unwrap_or(0)
}

/// The header row for `k` block columns, the state's names and the widths of the action, the
/// steered point and the target.
pub fn steps_header(
    state_names: &[String],
    k: usize,
    action: usize,
    ee: usize,
    target: usize,
) -> Vec<String> {
    let mut names: Vec<String> = LEAD.iter().map(|s| s.to_string()).collect();
    names.extend((0..k).map(|j| format!("ll_{j}")));
    names.extend(state_names.iter().cloned());
    names.extend((1..=action).map(|i| format!("u{i}")));
    names.extend(axis_names("ee", ee));
    names.extend(axis_names("target", target));
    names.extend(TAIL.iter().map(|s| s.to_string()));
    names
}

/// Formats `steps` as CSV text with the state's columns named `state_names`. Fails when a name
/// could not be read back as a state column, when a row's widths differ from the first row's
/// (or its state from the names), when an environment name cannot be a CSV field (empty, or
/// with a comma, quote or line break) or a value other than a log-likelihood is not finite.
pub fn format_steps_csv(state_names: &[String], steps: &[StepRecord]) -> Result<String> {
    for (i, name) in state_names.iter().enumerate() {
        if let Some(reason) = bad_state_name(name) {
            return Err(Error::config(
                "steps.csv state column names",
                format!("name {} `{name}` {reason}", i + 1),
            ));
        }
        if state_names[..i].contains(name) {
            return Err(Error::config(
                "steps.csv state column names",
                format!("`{name}` appears twice"),
            ));
        }
    }
    let widths = |s: &StepRecord| (s.state.len(), s.action.len(), s.ee.len(), s.target.len());
    let (_, action, ee, target) = steps.first().map_or((0, 0, 0, 0), widths);
    let k = block_columns(steps);
    let header = steps_header(state_names, k, action, ee, target);
    let tail_names = &header[LEAD.len() + k..];
    let mut out = header.join(",");
    out.push('\n');
    let want = (state_names.len(), action, ee, target);
    for s in steps {
        let at = || format!("steps.csv row for episode {} step {}", s.episode, s.step);
        check_env_name(&s.env).map_err(|reason| Error::config(at(), reason))?;
        if widths(s) != want {
            return Err(Error::config(
                at(),
                format!(
                    "(state, action, ee, target) widths {:?}, the file's are {want:?}",
                    widths(s)
                ),
            ));
        }
        let numbers = s
            .state
            .iter()
            .chain(&s.action)
            .chain(&s.ee)
            .chain(&s.target)
            .chain([&s.distance_m, &s.plan_ms]);
        let numbers: Vec<f64> = numbers.copied().collect();
        if let Some(i) = numbers.iter().position(|v| !v.is_finite()) {
            return Err(Error::non_finite(format!(
                "{}, column {}",
                at(),
                tail_names[i]
            )));
        }
        // `{:?}` is the shortest text that parses back to the same f64.
        let _ = write!(out, "{},{},{},{}", s.episode, s.step, s.env, s.block);
        for j in 0..k {
            match s.log_likelihoods.get(j).copied().flatten() {
                Some(v) => {
                    let _ = write!(out, ",{v:?}");
                }
                None => out.push(','),
            }
        }
        for v in numbers {
            let _ = write!(out, ",{v:?}");
        }
        out.push('\n');
    }
    Ok(out)
}

/// Writes `steps.csv` atomically (see [`format_steps_csv`]).
pub fn write_steps_csv(path: &Path, state_names: &[String], steps: &[StepRecord]) -> Result<()> {
    let text = format_steps_csv(state_names, steps)?;
    atomic_write(path, text.as_bytes())
}

/// Reads `steps.csv`; every error names the file and the 1-based line.
pub fn read_steps_csv(path: &Path) -> Result<StepsCsv> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_steps_csv(&text, &path.display().to_string())
}

/// [`read_steps_csv`] on text in memory; `source_name` labels errors.
pub fn parse_steps_csv(text: &str, source_name: &str) -> Result<StepsCsv> {
    let err = |line: usize, reason: String| Error::Parse {
        source_name: source_name.to_string(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((header_line, header)) = lines.next() else {
        return Err(err(1, "empty file: expected the steps.csv header".into()));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let layout = parse_header(&names).map_err(|reason| err(header_line, reason))?;
    let width = names.len();
    let mut steps = Vec::new();
    for (line, raw) in lines {
        let fields: Vec<&str> = raw.split(',').map(str::trim).collect();
        if fields.len() != width {
            return Err(err(
                line,
                format!("expected {width} columns, found {}", fields.len()),
            ));
        }
        steps.push(parse_row(&fields, &names, &layout).map_err(|reason| err(line, reason))?);
    }
    Ok(StepsCsv {
        state_names: layout.state_names,
        steps,
    })
}

/// The column groups of a header.
struct Layout {
    k: usize,
    state_names: Vec<String>,
    action: usize,
    ee: usize,
    target: usize,
}

/// Splits the header into its groups by name, and checks it is exactly the header those groups
/// give.
fn parse_header(names: &[&str]) -> std::result::Result<Layout, String> {
    let min = LEAD.len() + TAIL.len();
    if names.len() < min {
        return Err(format!(
            "header has {} columns, a steps.csv header has at least {min} (episode,step,env,block,...,distance_m,plan_ms)",
            names.len()
        ));
    }
    let body = &names[LEAD.len()..names.len() - TAIL.len()];
    let k = body.iter().take_while(|n| is_block(n)).count();
    let rest = &body[k..];
    let p = rest
        .iter()
        .take_while(|n| bad_state_name(n).is_none())
        .count();
    let rest = &rest[p..];
    let action = rest.iter().take_while(|n| is_action(n)).count();
    let rest = &rest[action..];
    let ee = rest.iter().take_while(|n| n.starts_with("ee_")).count();
    let target = rest[ee..]
        .iter()
        .take_while(|n| n.starts_with("target_"))
        .count();
    let state_names: Vec<String> = body[k..k + p].iter().map(|s| s.to_string()).collect();
    let expected = steps_header(&state_names, k, action, ee, target);
    if let Some(i) = (0..names.len().max(expected.len()))
        .find(|&i| names.get(i).copied() != expected.get(i).map(String::as_str))
    {
        return Err(format!(
            "header column {} is `{}`, expected `{}`",
            i + 1,
            names.get(i).copied().unwrap_or(""),
            expected.get(i).map_or("", String::as_str)
        ));
    }
    Ok(Layout {
        k,
        state_names,
        action,
        ee,
        target,
    })
}

fn parse_row(
    fields: &[&str],
    names: &[&str],
    layout: &Layout,
) -> std::result::Result<StepRecord, String> {
    let int = |i: usize| -> std::result::Result<usize, String> {
        fields[i].parse().map_err(|_| {
            format!(
                "column {} ({}): `{}` is not a non-negative integer",
                i + 1,
                names[i],
                fields[i]
            )
        })
    };
    let num = |i: usize, finite: bool| -> std::result::Result<f64, String> {
        let v: f64 = fields[i].parse().map_err(|_| {
            format!(
                "column {} ({}): `{}` is not a number",
                i + 1,
                names[i],
                fields[i]
            )
        })?;
        if finite && !v.is_finite() {
            return Err(format!(
                "column {} ({}): `{}` is not finite",
                i + 1,
                names[i],
                fields[i]
            ));
        }
        Ok(v)
    };
    let env = fields[2].to_string();
    check_env_name(&env).map_err(|reason| format!("column 3 (env): {reason}"))?;
    let mut log_likelihoods = Vec::with_capacity(layout.k);
    for j in 0..layout.k {
        let i = LEAD.len() + j;
        log_likelihoods.push(if fields[i].is_empty() {
            None
        } else {
            Some(num(i, false)?)
        });
    }
    let mut at = LEAD.len() + layout.k;
    let mut group = |n: usize| -> std::result::Result<Vec<f64>, String> {
        let v = (at..at + n).map(|i| num(i, true)).collect();
        at += n;
        v
    };
    let state = group(layout.state_names.len())?;
    let action = group(layout.action)?;
    let ee = group(layout.ee)?;
    let target = group(layout.target)?;
    let tail = group(TAIL.len())?;
    Ok(StepRecord {
        episode: int(0)?,
        step: int(1)?,
        env,
        block: int(3)?,
        log_likelihoods,
        state,
        action,
        ee,
        target,
        distance_m: tail[0],
        plan_ms: tail[1],
    })
}

fn check_env_name(env: &str) -> std::result::Result<(), String> {
    if env.is_empty() {
        Err("environment name is empty".into())
    } else if env
        .chars()
        .any(|c| c == ',' || c == '"' || c.is_whitespace())
    {
        Err(format!(
            "environment name `{env}` contains a comma, quote or whitespace"
        ))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(episode: usize, step: usize, ll: Vec<Option<f64>>) -> StepRecord {
        StepRecord {
            episode,
            step,
            env: "e2".into(),
            block: 1,
            log_likelihoods: ll,
            state: vec![0.1, -0.2, 0.3, 1e-9, -4.5, 6.0],
            action: vec![1.0, -1.0, 0.25],
            ee: vec![0.5, 0.25],
            target: vec![-0.3, 0.4],
            distance_m: 0.123456789,
            plan_ms: 7.5,
        }
    }

    fn arm_names() -> Vec<String> {
        ["q1", "q2", "q3", "qd1", "qd2", "qd3"]
            .map(String::from)
            .to_vec()
    }

    #[test]
    fn header_lists_block_columns_in_order() {
        let h = steps_header(&arm_names(), 2, 3, 2, 2).join(",");
        assert_eq!(
            h,
            "episode,step,env,block,ll_0,ll_1,q1,q2,q3,qd1,qd2,qd3,u1,u2,u3,ee_x,ee_y,\
             target_x,target_y,distance_m,plan_ms"
        );
    }

    #[test]
    fn short_rows_are_padded_and_non_finite_likelihoods_survive() -> Result<()> {
        let steps = vec![
            row(0, 0, vec![]),
            row(1, 0, vec![Some(-1.5), Some(f64::NEG_INFINITY), None]),
        ];
        let back = parse_steps_csv(&format_steps_csv(&arm_names(), &steps)?, "t")?.steps;
        assert_eq!(back[0].log_likelihoods, vec![None, None, None]);
        assert_eq!(back[1].log_likelihoods[0], Some(-1.5));
        assert_eq!(back[1].log_likelihoods[1], Some(f64::NEG_INFINITY));
        assert_eq!(back[1].state, steps[1].state);
        Ok(())
    }

    #[test]
    fn writer_refuses_what_it_could_not_read_back() {
        let mut bad = row(0, 3, vec![]);
        bad.env = "e 1".into();
        assert!(format_steps_csv(&arm_names(), &[bad]).is_err());
        let mut bad = row(0, 3, vec![]);
        bad.plan_ms = f64::NAN;
        let e = format_steps_csv(&arm_names(), &[bad])
            .map_or_else(|e| e.to_string(), |_| String::new());
        assert!(e.contains("plan_ms") && e.contains("step 3"), "{e}");
        let mut bad = row(0, 3, vec![]);
        bad.action[1] = f64::INFINITY;
        let e = format_steps_csv(&arm_names(), &[bad])
            .map_or_else(|e| e.to_string(), |_| String::new());
        assert!(e.contains("column u2"), "{e}");
    }

    /// Any widths round-trip, the groups told apart by their names: a 2-state, 1-action system
    /// without a steered point, a 7-dimensional target, and an empty file of the arm.
    #[test]
    fn any_widths_round_trip() -> Result<()> {
        let names = default_state_names(2);
        let mut a = row(1, 0, vec![Some(-2.0)]);
        (a.state, a.action, a.ee, a.target) = (vec![0.5, -1.5], vec![0.75], vec![], vec![3.0]);
        let text = format_steps_csv(&names, std::slice::from_ref(&a))?;
        assert_eq!(
            text.lines().next(),
            Some("episode,step,env,block,ll_0,x1,x2,u1,target_x,distance_m,plan_ms")
        );
        let back = parse_steps_csv(&text, "t")?;
        assert_eq!(back.state_names, names);
        assert_eq!(back.steps, vec![a.clone()]);

        a.ee = (0..7).map(f64::from).collect();
        a.target = a.ee.iter().map(|v| -v).collect();
        let text = format_steps_csv(&names, std::slice::from_ref(&a))?;
        assert!(text.contains(",ee_7,target_1,"), "{text}");
        assert_eq!(parse_steps_csv(&text, "t")?.steps, vec![a]);

        let empty = parse_steps_csv(&format_steps_csv(&arm_names(), &[])?, "t")?;
        assert_eq!((empty.state_names, empty.steps), (arm_names(), vec![]));
        Ok(())
    }

    #[test]
    fn names_and_widths_the_reader_could_not_tell_apart_are_refused() {
        let err = |names: &[&str], steps: &[StepRecord]| {
            let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
            format_steps_csv(&names, steps).map_or_else(|e| e.to_string(), |_| String::new())
        };
        for bad in ["u2", "ee_x", "target_q", "ll_0", "plan_ms", "a b", ""] {
            let e = err(&["q1", bad], &[]);
            assert!(e.contains("state column names"), "{bad}: {e}");
        }
        assert!(err(&["q", "q"], &[]).contains("twice"));
        // A row whose state is not as wide as the names, and one whose action differs from the
        // first row's.
        let mut r = row(0, 0, vec![]);
        r.state.truncate(2);
        assert!(err(&["q1", "q2", "q3"], &[r.clone()]).contains("widths"));
        let mut r2 = r.clone();
        r2.action.push(0.0);
        assert!(err(&["q1", "q2"], &[r, r2]).contains("widths"));
    }
}
