//! `steps.csv`: one row per control step, with every block's window log-likelihood.
//!
//! Header: `episode,step,env,block,ll_0,...,ll_{K-1},q1,q2,q3,qd1,qd2,qd3,u1,u2,u3,ee_x,ee_y,
//! target_x,target_y,distance_m,plan_ms`, where K is the number of block columns (the most
//! log-likelihood entries of any row). An empty `ll_j` means block j did not exist yet.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::io::atomic_write;
use crate::{Error, Result};

/// One control step of one episode.
///
/// `state`, `ee` and `distance_m` describe the state the action was chosen in (before the step
/// is simulated).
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
    /// State (q1, q2, q3, qd1, qd2, qd3): joint angles in rad and rates in rad/s.
    pub state: [f64; 6],
    /// Action (u1, u2, u3) in [-1, 1].
    pub action: [f64; 3],
    /// End-effector position in metres.
    pub ee: [f64; 2],
    /// Target position in metres.
    pub target: [f64; 2],
    /// Distance from end effector to target in metres.
    pub distance_m: f64,
    /// Wall-clock planning time of this step in milliseconds (0 for exploration).
    pub plan_ms: f64,
}

const LEAD: [&str; 4] = ["episode", "step", "env", "block"];
const TAIL: [&str; TAIL_LEN] = [
    "q1",
    "q2",
    "q3",
    "qd1",
    "qd2",
    "qd3",
    "u1",
    "u2",
    "u3",
    "ee_x",
    "ee_y",
    "target_x",
    "target_y",
    "distance_m",
    "plan_ms",
];
const TAIL_LEN: usize = 15;

/// The number of block columns `steps` needs.
pub fn block_columns(steps: &[StepRecord]) -> usize {
    steps
        .iter()
        .map(|s| s.log_likelihoods.len())
        .max()
        .unwrap_or(0)
}

/// The header row for `k` block columns.
pub fn steps_header(k: usize) -> Vec<String> {
    let mut names: Vec<String> = LEAD.iter().map(|s| s.to_string()).collect();
    names.extend((0..k).map(|j| format!("ll_{j}")));
    names.extend(TAIL.iter().map(|s| s.to_string()));
    names
}

/// Formats `steps` as CSV text. Fails when an environment name cannot be a CSV field (empty, or
/// with a comma, quote or line break) or a value other than a log-likelihood is not finite.
pub fn format_steps_csv(steps: &[StepRecord]) -> Result<String> {
    let k = block_columns(steps);
    let mut out = steps_header(k).join(",");
    out.push('\n');
    for s in steps {
        let at = || format!("steps.csv row for episode {} step {}", s.episode, s.step);
        check_env_name(&s.env).map_err(|reason| Error::config(at(), reason))?;
        let numbers = s
            .state
            .iter()
            .chain(&s.action)
            .chain(&s.ee)
            .chain(&s.target)
            .chain([&s.distance_m, &s.plan_ms]);
        let numbers: Vec<f64> = numbers.copied().collect();
        if let Some(i) = numbers.iter().position(|v| !v.is_finite()) {
            return Err(Error::non_finite(format!("{}, column {}", at(), TAIL[i])));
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
pub fn write_steps_csv(path: &Path, steps: &[StepRecord]) -> Result<()> {
    let text = format_steps_csv(steps)?;
    atomic_write(path, text.as_bytes())
}

/// Reads `steps.csv`; every error names the file and the 1-based line.
pub fn read_steps_csv(path: &Path) -> Result<Vec<StepRecord>> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_steps_csv(&text, &path.display().to_string())
}

/// [`read_steps_csv`] on text in memory; `source_name` labels errors.
pub fn parse_steps_csv(text: &str, source_name: &str) -> Result<Vec<StepRecord>> {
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
    let k = parse_header(&names).map_err(|reason| err(header_line, reason))?;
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
        steps.push(parse_row(&fields, &names, k).map_err(|reason| err(line, reason))?);
    }
    Ok(steps)
}

/// Checks the header and returns K, the number of `ll_j` columns.
fn parse_header(names: &[&str]) -> std::result::Result<usize, String> {
    let fixed = LEAD.len() + TAIL_LEN;
    if names.len() < fixed {
        return Err(format!(
            "header has {} columns, a steps.csv header has at least {fixed} (episode,step,env,block,...)",
            names.len()
        ));
    }
    let k = names.len() - fixed;
    let expected = steps_header(k);
    for (i, (got, want)) in names.iter().zip(&expected).enumerate() {
        if got != want {
            return Err(format!(
                "header column {} is `{got}`, expected `{want}`",
                i + 1
            ));
        }
    }
    Ok(k)
}

fn parse_row(fields: &[&str], names: &[&str], k: usize) -> std::result::Result<StepRecord, String> {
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
    let mut log_likelihoods = Vec::with_capacity(k);
    for j in 0..k {
        let i = LEAD.len() + j;
        log_likelihoods.push(if fields[i].is_empty() {
            None
        } else {
            Some(num(i, false)?)
        });
    }
    let base = LEAD.len() + k;
    let mut tail = [0.0; TAIL_LEN];
    for (t, v) in tail.iter_mut().enumerate() {
        *v = num(base + t, true)?;
    }
    Ok(StepRecord {
        episode: int(0)?,
        step: int(1)?,
        env,
        block: int(3)?,
        log_likelihoods,
        state: [tail[0], tail[1], tail[2], tail[3], tail[4], tail[5]],
        action: [tail[6], tail[7], tail[8]],
        ee: [tail[9], tail[10]],
        target: [tail[11], tail[12]],
        distance_m: tail[13],
        plan_ms: tail[14],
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
            state: [0.1, -0.2, 0.3, 1e-9, -4.5, 6.0],
            action: [1.0, -1.0, 0.25],
            ee: [0.5, 0.25],
            target: [-0.3, 0.4],
            distance_m: 0.123456789,
            plan_ms: 7.5,
        }
    }

    #[test]
    fn header_lists_block_columns_in_order() {
        let h = steps_header(2).join(",");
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
        let back = parse_steps_csv(&format_steps_csv(&steps)?, "t")?;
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
        assert!(format_steps_csv(&[bad]).is_err());
        let mut bad = row(0, 3, vec![]);
        bad.plan_ms = f64::NAN;
        let e = format_steps_csv(&[bad]).map_or_else(|e| e.to_string(), |_| String::new());
        assert!(e.contains("plan_ms") && e.contains("step 3"), "{e}");
    }
}
