//! Agents compared on the same seeds (`mneme compare`): per agent, the memory's figures of
//! [`TableRow`] and what the runs' steps add — switch detection pooled over every return (median
//! and p90), steps driven by a block of another environment when the episode's own had one,
//! final distances and the time per control step — as JSON, a Markdown table and a chart.

use std::fmt::Write as _;

use serde::Serialize;

use super::record::{EpisodeKind, MemoryAction, RunData};
use super::table::{Count, RunFigures, Spread, TableRow};

/// The file `mneme compare` writes the comparison to.
pub const COMPARISON_JSON: &str = "comparison.json";

/// Median and 90th percentile of some values (linear interpolation between order statistics).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quantiles {
    /// Values gathered.
    pub n: usize,
    /// The median.
    pub median: f64,
    /// The 90th percentile.
    pub p90: f64,
}

impl Quantiles {
    /// The quantiles of `values`, `None` when empty.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.into_iter().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let h = q * (v.len() - 1) as f64;
            let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
            v[lo] + (h - lo as f64) * (v[hi] - v[lo])
        };
        Some(Self {
            n: v.len(),
            median: at(0.5),
            p90: at(0.9),
        })
    }
}

/// One agent's figures over its runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AgentFigures {
    /// The agent (`agent = "..."`).
    pub agent: String,
    /// Blocks, redundant blocks, merges across environments, false inserts, purity, success and
    /// success after two visits, with every run's figures.
    pub table: TableRow,
    /// Steps until the block of the episode's environment is selected for good, over every
    /// return to a remembered environment of every run.
    pub detection_steps: Option<Quantiles>,
    /// Returns after which that block was never selected for good (not in `detection_steps`).
    pub undetected: usize,
    /// Of the MPC steps of episodes that began with a block of their environment in the
    /// memory (a block whose majority environment is the episode's, inserted in an earlier
    /// episode), those driven by a block of another environment (`ok` counts them), pooled over
    /// runs. First visits, where no block can be right, are left out.
    pub wrong_block_steps: Count,
    /// Final distance to the target of the MPC episodes, metres, pooled over runs.
    pub final_distance_m: Option<Quantiles>,
    /// Time per control step of the MPC episodes (planning and selection), ms, pooled.
    pub step_ms: Option<Quantiles>,
}

impl AgentFigures {
    /// The figures of `agent`'s `runs` (each labelled by its folder in `labels`).
    pub fn new(agent: impl Into<String>, runs: &[(String, RunData)]) -> Self {
        let table = TableRow::new(
            "",
            runs.iter()
                .map(|(label, r)| RunFigures::of(label.clone(), &r.summary))
                .collect(),
        );
        let (mut detection, mut undetected) = (Vec::new(), 0);
        let mut wrong = Count::default();
        let (mut distances, mut step_ms) = (Vec::new(), Vec::new());
        for (_, run) in runs {
            let s = &run.summary;
            for e in &s.metrics.switch_detection_steps.episodes {
                match e.step {
                    Some(step) => detection.push(step as f64),
                    None => undetected += 1,
                }
            }
            let mpc = |episode: usize| {
                s.episodes
                    .get(episode)
                    .is_some_and(|e| e.kind == EpisodeKind::Mpc)
            };
            distances.extend(
                s.episodes
                    .iter()
                    .filter(|e| e.kind == EpisodeKind::Mpc)
                    .map(|e| e.final_distance_m),
            );
            let env_of = |block: usize| s.memory.env_of(block);
            // The episodes that began with a block of their environment in the memory.
            let mut existing: Vec<usize> = Vec::new();
            let mut known = vec![false; s.episodes.len()];
            for (k, e) in s.episodes.iter().enumerate() {
                known[k] = existing.iter().any(|&b| env_of(b) == Some(e.env.as_str()));
                if e.memory_decision.action == MemoryAction::Inserted {
                    existing.push(e.memory_decision.block);
                }
            }
            for step in run.steps.iter().filter(|st| mpc(st.episode)) {
                if known.get(step.episode).copied().unwrap_or(false) {
                    wrong = wrong.add(Count {
                        ok: usize::from(env_of(step.block) != Some(step.env.as_str())),
                        n: 1,
                    });
                }
                step_ms.push(step.plan_ms);
            }
        }
        Self {
            agent: agent.into(),
            table,
            detection_steps: Quantiles::of(detection),
            undetected,
            wrong_block_steps: wrong,
            final_distance_m: Quantiles::of(distances),
            step_ms: Quantiles::of(step_ms),
        }
    }
}

/// Agents compared on the same seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// The seeds every agent ran.
    pub seeds: Vec<u64>,
    /// Runs at once when the runs were made (the time per step is measured under that load).
    pub jobs: usize,
    /// Each agent's figures, in the order asked for.
    pub agents: Vec<AgentFigures>,
}

impl Comparison {
    /// The comparison as a Markdown table (a header, one line per agent, a trailing newline).
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| agent | runs | success of MPC episodes | after two visits | switch detection, \
             steps: median, p90 (never) | steps driven by another environment's block (first \
             visits left out) | blocks | redundant \
             | merges across envs | every block >= 95% pure | final distance, m: median, p90 \
             | control step, ms: median, p90 |\n\
             | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        );
        let pooled = |c: Count| {
            c.rate().map_or("-".to_string(), |r| {
                format!("{:.1}% ({} of {})", 100.0 * r, c.ok, c.n)
            })
        };
        let spread = |s: Option<Spread>| {
            s.map_or("-".to_string(), |s| {
                format!("{} ({}-{})", s.median, s.min, s.max)
            })
        };
        let quantiles = |q: Option<Quantiles>, digits: usize| {
            q.map_or("-".to_string(), |q| {
                format!("{:.digits$}, {:.digits$}", q.median, q.p90)
            })
        };
        for a in &self.agents {
            let t = &a.table;
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} | {} ({}) | {} | {} | {} total | {} | {} of {} | {} | {} |",
                a.agent,
                t.runs,
                pooled(t.mpc_success),
                pooled(t.late_success),
                quantiles(a.detection_steps, 1),
                a.undetected,
                pooled(a.wrong_block_steps),
                spread(t.blocks),
                t.redundant_total,
                t.cross_merges,
                t.pure_runs,
                t.runs,
                quantiles(a.final_distance_m, 3),
                quantiles(a.step_ms, 1),
            );
        }
        s
    }

    /// A chart (SVG): per agent, bars of the success of MPC episodes, the success after two
    /// visits and the share of steps driven by another environment's block (as
    /// [`AgentFigures::wrong_block_steps`]), in percent.
    #[cfg(feature = "report")]
    pub fn chart_svg(&self) -> String {
        use super::style::{FONT_FAMILY, escape, px};
        const BARS: [(&str, &str); 3] = [
            ("success of MPC episodes", "#0072B2"),
            ("after two visits", "#009E73"),
            ("steps driven by another env's block", "#D55E00"),
        ];
        let (left, row, bar, width) = (170.0, 46.0, 12.0, 360.0);
        let top = 34.0;
        let height = top + row * self.agents.len() as f64 + 30.0;
        let total = left + width + 70.0;
        let mut s = String::new();
        let _ = write!(
            s,
            r##"<svg xmlns="http://www.w3.org/2000/svg" width="{total}" height="{}" viewBox="0 0 {total} {}" font-family="{FONT_FAMILY}, sans-serif" font-size="11"><rect width="100%" height="100%" fill="#fff"/>"##,
            px(height),
            px(height)
        );
        for (i, (name, colour)) in BARS.iter().enumerate() {
            let x = 10.0 + 190.0 * i as f64;
            let _ = write!(
                s,
                r#"<rect x="{}" y="8" width="10" height="10" fill="{colour}"/><text x="{}" y="17">{name}</text>"#,
                px(x),
                px(x + 14.0)
            );
        }
        for pct in [0.0, 50.0, 100.0] {
            let x = left + width * pct / 100.0;
            let _ = write!(
                s,
                r##"<line x1="{}" y1="{top}" x2="{}" y2="{}" stroke="#ddd"/><text x="{}" y="{}" text-anchor="middle" fill="#555">{pct}%</text>"##,
                px(x),
                px(x),
                px(height - 24.0),
                px(x),
                px(height - 10.0)
            );
        }
        for (k, a) in self.agents.iter().enumerate() {
            let y0 = top + row * k as f64;
            let _ = write!(
                s,
                r#"<text x="{}" y="{}" text-anchor="end">{}</text>"#,
                px(left - 8.0),
                px(y0 + row / 2.0),
                escape(&a.agent)
            );
            let values = [
                a.table.mpc_success.rate(),
                a.table.late_success.rate(),
                a.wrong_block_steps.rate(),
            ];
            for (i, (v, (_, colour))) in values.iter().zip(BARS).enumerate() {
                let y = y0 + 4.0 + bar * i as f64;
                let Some(v) = v else { continue };
                // A bar of zero width is not drawn (SVG renderers skip and warn about it).
                if *v > 0.0 {
                    let _ = write!(
                        s,
                        r#"<rect x="{left}" y="{}" width="{}" height="{}" fill="{colour}"/>"#,
                        px(y),
                        px(width * v),
                        px(bar - 2.0),
                    );
                }
                let _ = write!(
                    s,
                    r#"<text x="{}" y="{}" font-size="9">{:.0}%</text>"#,
                    px(left + width * v + 4.0),
                    px(y + bar - 3.0),
                    100.0 * v
                );
            }
        }
        s.push_str("</svg>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        assert_eq!(Quantiles::of(Vec::<f64>::new()), None);
        let q = Quantiles::of([3.0, 1.0, 2.0, 10.0, 4.0]).expect("values");
        // Sorted 1 2 3 4 10: the median is the 3rd; p90 sits at 3.6 of 0..4, 4 + 0.6 * 6.
        assert_eq!((q.n, q.median), (5, 3.0));
        assert!((q.p90 - 7.6).abs() < 1e-12, "{}", q.p90);
        let one = Quantiles::of([2.5]).expect("one value");
        assert_eq!((one.median, one.p90), (2.5, 2.5));
    }

    /// The sample run (`report::sample_run`), counted by hand: 7 MPC episodes of 60 steps;
    /// episodes 3 (e2) and 7 (e3) are first visits (their blocks are inserted at their end)
    /// and are left out; of the 5 x 60 steps of the others, block 0 (e1's) drives the first 3
    /// of episode 4 and the first of 5 (both e2), block 1 (e2's) the first 2 of 6 (e1): 6
    /// wrong steps of 300 per run.
    #[test]
    fn agent_figures_count_the_sample_run_by_hand() {
        let run = super::super::sample::sample_run();
        let runs = vec![("a".to_string(), run.clone()), ("b".to_string(), run)];
        let f = AgentFigures::new("memory", &runs);
        assert_eq!(f.wrong_block_steps, Count { ok: 12, n: 600 });
        let d = f.detection_steps.expect("one return per run");
        assert_eq!((d.n, d.median, d.p90, f.undetected), (2, 2.0, 2.0, 0));
        assert_eq!(f.final_distance_m.map(|q| q.n), Some(14));
        assert_eq!(f.step_ms.map(|q| q.n), Some(840));
        assert_eq!(f.table.runs, 2);
        let c = Comparison {
            seeds: vec![7],
            jobs: 1,
            agents: vec![f],
        };
        let md = c.markdown();
        assert_eq!(md.lines().count(), 3);
        assert!(md.contains("| 2.0% (12 of 600) |"), "{md}");
    }
}
